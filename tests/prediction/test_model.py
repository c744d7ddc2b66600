import dataclasses
import math

import numpy as np
import pytest
import torch

from perception.prediction.config import CODA, ETH_UCY, MOTION_MODES, SIM
from perception.prediction.data import TrajectorySamples, class_balanced_indices
from perception.prediction.model import RTMCT, ClassLinear, rtmct_loss, winner_modes
from perception.prediction.preprocess import build_agent_batch, to_local
from perception.prediction.train import train_step


def _random_inputs(cfg, B, K, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, cfg.obs_len, 2, generator=g)
    cls = torch.randint(0, cfg.num_classes, (B,), generator=g)
    nbr = torch.randn(B, K, cfg.obs_len, 2, generator=g) * 3
    nbr_cls = torch.randint(0, cfg.num_classes + 1, (B, K), generator=g)
    mask = torch.rand(B, K, generator=g) > 0.5
    mask[0] = False  # an agent without neighbours
    return obs, cls, nbr, nbr_cls, mask


def test_class_linear_equals_per_class_loop():
    torch.manual_seed(0)
    lin = ClassLinear(4, 6, 5)
    x = torch.randn(7, 3, 6)
    cls = torch.randint(0, 4, (7,))
    torch.testing.assert_close(lin(x, cls), lin.forward_reference(x, cls))
    x2 = torch.randn(7, 5, 1, 6)
    cls2 = torch.randint(0, 4, (7, 5))
    torch.testing.assert_close(lin(x2, cls2), lin.forward_reference(x2, cls2))


def test_forward_shapes_and_scores_sum_to_one():
    torch.manual_seed(0)
    model = RTMCT(CODA).eval()
    trajs, scores = model(*_random_inputs(CODA, 9, 5))
    assert trajs.shape == (9, 49, CODA.pred_len, 2)
    assert torch.isfinite(trajs).all() and torch.isfinite(scores).all()  # the agent with no neighbour too
    torch.testing.assert_close(scores.sum(-1), torch.ones(9))


def test_masked_neighbours_have_no_effect():
    torch.manual_seed(0)
    model = RTMCT(CODA).eval()
    obs, cls, nbr, nbr_cls, mask = _random_inputs(CODA, 6, 4)
    t1, s1 = model(obs, cls, nbr, nbr_cls, mask)
    nbr2 = torch.where(mask[..., None, None], nbr, torch.full_like(nbr, 123.0))
    t2, s2 = model(obs, cls, nbr2, nbr_cls, mask)
    torch.testing.assert_close(t1, t2)
    torch.testing.assert_close(s1, s2)


def _perturbed(cfg, seed=0):
    """An eval-mode RTMCT whose parameters are all non-trivial (random biases, null token, references moved)."""
    torch.manual_seed(seed)
    model = RTMCT(cfg).eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.1)
    return model


def _double(inputs):
    return [a.double() if a.is_floating_point() else a for a in inputs]


def test_fast_forward_equals_reference():
    """In float64, so that the float32 rounding of two summation orders does not hide a real difference (the float32
    comparison on the shipped weights is in test_shipped_weights.py)."""
    for cfg in (CODA, SIM, ETH_UCY):
        model = _perturbed(cfg).double()
        for K in (0, 1, 6, 16):  # 16: every slot filled
            inputs = _double(_random_inputs(cfg, 11, K, seed=K))
            with torch.inference_mode():
                t_ref, s_ref = model.forward_reference(*inputs)
                t_fast, s_fast = model.forward_fast(*inputs)
            torch.testing.assert_close(t_fast, t_ref, atol=1e-5, rtol=1e-5, msg=f"{cfg.name}, K={K}")
            torch.testing.assert_close(s_fast, s_ref, atol=1e-5, rtol=1e-5, msg=f"{cfg.name}, K={K}")
    # eval mode dispatches to the fast path, training mode to the reference (with its dropout)
    model = _perturbed(SIM)
    inputs = _random_inputs(SIM, 5, 3)
    torch.testing.assert_close(model(*inputs)[0], model.forward_fast(*inputs)[0])
    model.train()
    torch.manual_seed(3)
    a = model(*inputs)[0]
    torch.manual_seed(3)
    torch.testing.assert_close(a, model.forward_reference(*inputs)[0])
    assert not torch.allclose(a, model.eval().forward_reference(*inputs)[0])  # dropout was active


def test_compacted_neighbour_slots_give_the_same_outputs():
    """build_agent_batch(compact=True) cuts the slots to the frame's largest neighbour count: same predictions."""
    rng = np.random.default_rng(0)
    vel = rng.normal(0, 0.1, (40, 1, 2))
    hist = rng.uniform(-20, 20, size=(40, 1, 2)) + np.arange(SIM.obs_len)[None, :, None] * vel
    hist[::5, :3] = np.nan  # young tracks
    cls = rng.integers(0, SIM.num_classes, 40)
    robot, robot_cls = hist[:1] + 0.5, np.array([SIM.robot_slot])
    full = build_agent_batch(SIM, hist, cls, robot, robot_cls)
    cut = build_agent_batch(SIM, hist, cls, robot, robot_cls, compact=True)
    count = full.nbr_mask.sum(1)
    assert 0 < count.max() < SIM.max_neighbors and cut.nbr.shape[1] == count.max()
    np.testing.assert_array_equal(cut.nbr_mask, full.nbr_mask[:, : count.max()])
    np.testing.assert_array_equal(cut.nbr, full.nbr[:, : count.max()])
    model = _perturbed(SIM).double()
    t = lambda b: _double([torch.as_tensor(a) for a in (b.obs, b.cls, b.nbr, b.nbr_cls, b.nbr_mask)])  # noqa: E731
    with torch.inference_mode():
        t_ref, s_ref = model.forward_reference(*t(full))
        t_fast, s_fast = model.forward_fast(*t(cut))
    torch.testing.assert_close(t_fast, t_ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(s_fast, s_ref, atol=1e-5, rtol=1e-5)
    alone = build_agent_batch(SIM, hist[:1], cls[:1], compact=True)  # nobody around: no slot at all
    assert alone.nbr.shape == (1, 0, SIM.obs_len, 2)


def test_winner_is_reference_with_lowest_ade():
    model = RTMCT(CODA)
    cls = torch.tensor([0, 1, 2])
    fut = model.references.detach()[cls, torch.tensor([10, 20, 30])] + 0.01
    assert winner_modes(model.references, cls, fut).tolist() == [10, 20, 30]


def _straight_line_samples(cfg, n, rng):
    """Agents walking straight at random speeds, in the normalised frame, with a random neighbour."""
    T = cfg.obs_len + cfg.pred_len
    speed = rng.uniform(0.1, 0.8, size=(n, 1, 1)) * np.array(cfg.speed_scale)[0] / 0.4
    t = np.arange(T)[None, :, None]
    heading = rng.uniform(-np.pi, np.pi, size=(n, 1))
    d = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # (n, 1, 2)
    world = t * speed * d + rng.uniform(-5, 5, size=(n, 1, 2))
    parts = []
    for i in range(n):
        win = np.stack([world[i], world[i] + [1.0, 0.0]])  # a companion 1 m away
        b = build_agent_batch(cfg, win[:1, : cfg.obs_len], np.zeros(1, dtype=np.int64), win[1:, : cfg.obs_len], [0])
        fut = to_local(win[:1, cfg.obs_len :], b.origin, b.angle).astype(np.float32)
        parts.append(TrajectorySamples(b.obs, fut, b.cls, b.nbr, b.nbr_cls, b.nbr_mask, b.origin, b.angle, b.cls * 0))
    return TrajectorySamples.concat(parts)


def test_a_few_training_steps_lower_the_loss():
    rng = np.random.default_rng(0)
    cfg = dataclasses.replace(ETH_UCY, d_model=32, ffn_dim=64)  # a narrow model: the test is about the loss going down
    samples = _straight_line_samples(cfg, 64, rng)
    torch.manual_seed(0)
    model = RTMCT(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    batch = samples.tensors()

    def eval_loss():
        model.eval()
        with torch.no_grad():
            trajs, scores = model(*batch[:5])
            return float(rtmct_loss(model, trajs, scores, batch[1], batch[5])[0])

    before = eval_loss()
    for _ in range(40):
        train_step(model, opt, batch, augment=True, gen=gen)
    after = eval_loss()
    assert after < 0.7 * before, (before, after)


def test_class_balanced_sampling():
    rng = np.random.default_rng(0)
    cls = np.array([0] * 100 + [1] * 7 + [2] * 30)
    idx = class_balanced_indices(cls, rng)
    counts = np.bincount(cls[idx])
    np.testing.assert_array_equal(counts, [100, 100, 100])
    assert set(idx[cls[idx] == 0]) == set(range(100))  # the largest class: each sample once
    assert set(idx[cls[idx] == 1]) == set(range(100, 107))  # every minority sample appears


def test_split_self_encoding_equals_concatenation():
    torch.manual_seed(0)
    for cfg in (CODA, ETH_UCY, SIM):
        model = RTMCT(cfg)
        obs, cls, *_ = _random_inputs(cfg, 7, 5)
        torch.testing.assert_close(model.encode_self(obs, cls), model.encode_self_reference(obs, cls))


def test_truncation_augmentation_equals_preprocessing_a_short_history():
    """Cutting a normalised sample to its last L positions gives what the pre-processing gives for that short track."""
    from perception.prediction.data import truncate_histories

    cfg = CODA
    rng = np.random.default_rng(0)
    T = cfg.obs_len
    world = np.cumsum(rng.normal(0.0, 0.3, size=(2, T + cfg.pred_len, 2)), axis=1)  # target + neighbour
    world[1, :3] = np.nan  # the neighbour appears late
    full = build_agent_batch(cfg, world[:1, :T], np.zeros(1, dtype=np.int64), world[1:, :T], [0])
    fut = to_local(world[:1, T:], full.origin, full.angle)
    L = 4
    short_hist = world[:1, :T].copy()
    short_hist[:, : T - L] = np.nan
    short = build_agent_batch(cfg, short_hist, np.zeros(1, dtype=np.int64), world[1:, :T], [0])
    obs, nbr, fut_t = truncate_histories(
        torch.as_tensor(full.obs),
        torch.as_tensor(full.nbr),
        torch.as_tensor(fut, dtype=torch.float32),
        torch.tensor([L]),
        cfg.sentinel,
    )
    torch.testing.assert_close(obs, torch.as_tensor(short.obs), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(nbr, torch.as_tensor(short.nbr), atol=1e-4, rtol=1e-5)
    expected = torch.as_tensor(to_local(world[:1, T:], short.origin, short.angle), dtype=torch.float32)
    torch.testing.assert_close(fut_t, expected, atol=1e-4, rtol=1e-5)


def test_winner_by_reference_or_by_prediction():
    cfg = dataclasses.replace(ETH_UCY, d_model=32, ffn_dim=64)
    model = RTMCT(cfg)
    cls = torch.zeros(2, dtype=torch.long)
    fut = model.references.detach()[cls, torch.tensor([3, 7])]  # each future equals one reference exactly
    trajs = torch.randn(2, 49, cfg.pred_len, 2) * 5
    trajs[0, 11], trajs[1, 20] = fut[0], fut[1]  # ... and one (other) predicted mode equals it too
    scores = torch.full((2, 49), 1 / 49)
    _, by_ref = rtmct_loss(model, trajs, scores, cls, fut)
    assert by_ref["reg"] > 0.1  # supervised on the modes of references 3 and 7, whose predictions are off
    model.cfg = dataclasses.replace(cfg, winner_by_prediction=True)
    _, by_pred = rtmct_loss(model, trajs, scores, cls, fut)
    assert by_pred["reg"] == 0.0  # supervised on the modes that already predict the truth


def test_score_target_by_prediction_keeps_the_reference_regression():
    """score_by_prediction: the score is trained on the mode whose prediction is closest (its -log p), the regression
    still on the reference winner."""
    cfg = dataclasses.replace(ETH_UCY, d_model=32, ffn_dim=64)
    model = RTMCT(cfg)
    cls = torch.zeros(1, dtype=torch.long)
    fut = model.references.detach()[cls, torch.tensor([3])]  # the future equals reference 3
    trajs = fut[:, None].repeat(1, 49, 1, 1) + 5.0  # every prediction 5 m off ...
    trajs[0, 11] = fut[0]  # ... but mode 11's, which is exact
    scores = torch.full((1, 49), 0.5 / 48)
    scores[0, 11] = 0.5
    _, by_ref = rtmct_loss(model, trajs, scores, cls, fut)
    assert by_ref["score"] == pytest.approx(-math.log(0.5 / 48), rel=1e-5)  # the score of reference 3's mode
    model.cfg = dataclasses.replace(cfg, score_by_prediction=True)
    _, by_pred = rtmct_loss(model, trajs, scores, cls, fut)
    assert by_pred["score"] == pytest.approx(-math.log(0.5), rel=1e-5)  # the score of mode 11
    assert by_pred["reg"] == pytest.approx(by_ref["reg"]) and by_ref["reg"] > 4.0  # regression on mode 3 both times


def test_fast_forward_top_k_equals_the_top_modes_of_the_reference():
    """forward_fast(top_k=k) runs the trajectory head on the k best modes only: the same as topk of the full output."""
    for cfg in (SIM, ETH_UCY):
        model = _perturbed(cfg).double()
        inputs = _double(_random_inputs(cfg, 13, 4, seed=1))
        with torch.inference_mode():
            t_ref, s_ref = model.forward_reference(*inputs)
            t_top, s_top = model.forward_fast(*inputs, top_k=5)
        s_best, order = s_ref.topk(5, dim=1)
        torch.testing.assert_close(s_top, s_best, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(t_top, t_ref[torch.arange(13)[:, None], order], atol=1e-5, rtol=1e-5)


def test_anchored_straight_reference_is_constant_velocity():
    """With cfg.anchor, reference (1, 0)-(1, 0) of every agent is its constant-velocity extrapolation (before training
    moves the references), also for a turning history; agents slower than the floor get references at the floor."""
    assert SIM.anchor
    model = RTMCT(SIM)
    g = torch.Generator().manual_seed(0)
    obs = torch.cumsum(torch.randn(6, SIM.obs_len, 2, generator=g) * 0.1, dim=1)
    obs = obs - obs[:, -1:]  # the current position at the origin, as normalised
    obs[0, -2] = torch.tensor([0.001, 0.0])  # nearly standing: speed below half the pedestrian floor
    cls = torch.tensor([0, 0, 1, 2, 0, 1])
    refs = model.agent_references(obs, cls)  # (6, 49, T, 2)
    straight = 1 * len(MOTION_MODES) + 1  # first stage mode 1 (speed 1, no turn), second stage mode 1
    v = obs[:, -1] - obs[:, -2]  # (6, 2)
    speed = v.norm(dim=-1)
    floor = torch.tensor(SIM.speed_floor)[cls]
    steps = torch.arange(1, SIM.pred_len + 1)[None, :, None]
    fast = speed >= floor  # constant velocity exactly
    assert fast.sum() >= 3
    torch.testing.assert_close(refs[fast, straight], (v[:, None] * steps)[fast], atol=1e-6, rtol=1e-5)
    slow = (speed < floor) & (speed >= 0.5 * floor)  # its heading, at the floor speed
    direction = v / speed[:, None]
    expected = direction[:, None] * floor[:, None, None] * steps
    torch.testing.assert_close(refs[slow, straight], expected[slow], atol=1e-6, rtol=1e-5)
    # the standing agent keeps the paper's heading (-x) at the pedestrian floor speed
    expected = torch.stack([-SIM.speed_floor[0] * steps[0, :, 0], torch.zeros(SIM.pred_len)], -1)
    torch.testing.assert_close(refs[0, straight], expected, atol=1e-6, rtol=1e-5)


def test_zero_initialised_anchored_model_predicts_constant_velocity_as_one_mode():
    """zero_init_offsets: before training every mode predicts its reference, so an anchored model's straight mode is
    the constant-velocity extrapolation of every (moving) agent, on both forward paths; without it, a random offset."""
    cfg = dataclasses.replace(ETH_UCY, d_model=32, ffn_dim=64, anchor=True, speed_floor=(0.12,))
    obs, cls, nbr, nbr_cls, mask = _random_inputs(cfg, 8, 3)
    obs = torch.cumsum(obs * 0.3, dim=1)
    obs = obs - obs[:, -1:]  # the current position at the origin
    v = obs[:, -1] - obs[:, -2]
    assert (v.norm(dim=-1) >= cfg.speed_floor[0]).all()
    cv = v[:, None] * torch.arange(1, cfg.pred_len + 1)[None, :, None]  # (8, T, 2)
    straight = 1 * len(MOTION_MODES) + 1
    torch.manual_seed(0)
    model = RTMCT(dataclasses.replace(cfg, zero_init_offsets=True))
    for fast in (False, True):
        model.train(not fast)
        with torch.no_grad():
            trajs, _ = model(obs, cls, nbr, nbr_cls, mask)
        torch.testing.assert_close(trajs[:, straight], cv, atol=1e-5, rtol=1e-5)
    torch.manual_seed(0)
    with torch.no_grad():
        trajs, _ = RTMCT(cfg).eval()(obs, cls, nbr, nbr_cls, mask)
    assert (trajs[:, straight] - cv).norm(dim=-1).mean() > 0.01


def test_anchor_config_is_checked():
    import pytest

    with pytest.raises(ValueError, match="speed_floor"):
        dataclasses.replace(SIM, speed_floor=(0.03,))
    with pytest.raises(ValueError, match="speed_floor"):
        dataclasses.replace(SIM, speed_floor=(0.03, 0.0, 0.1))
    with pytest.raises(ValueError, match="scale_inputs"):
        dataclasses.replace(SIM, scale_inputs=True)
    model = RTMCT(SIM)
    obs, cls, nbr, nbr_cls, mask = _random_inputs(SIM, 3, 2)
    trajs, scores = model(obs, cls, nbr, nbr_cls, mask)
    with pytest.raises(ValueError, match="obs is required"):
        rtmct_loss(model, trajs, scores, cls, trajs[:, 0].detach())
