import numpy as np
import pytest
import torch

from perception.core.classes import ObjectClass
from perception.prediction.config import CODA, ETH_UCY
from perception.prediction.model import RTMCT
from perception.prediction.predictor import Predictor, stack_histories
from perception.prediction.preprocess import build_agent_batch


@pytest.fixture(scope="module")
def predictor():
    torch.manual_seed(0)
    return Predictor(RTMCT(CODA), top_k=5)


def _scene(rng, m=6, T=16):
    start = rng.uniform(-10, 10, size=(m, 1, 2))
    vel = rng.uniform(-1, 1, size=(m, 1, 2))
    return start + np.arange(T)[None, :, None] * vel * 0.1


def test_predictions_shapes_scores_and_ids(predictor):
    rng = np.random.default_rng(0)
    hist = _scene(rng)
    labels = [ObjectClass.PEDESTRIAN, ObjectClass.CAR, ObjectClass.CYCLIST] * 2
    p = predictor.predict(hist, labels, track_ids=np.arange(10, 16), robot_history=hist[0] + 1.0)
    assert p.trajs.shape == (6, 5, CODA.pred_len, 2)
    np.testing.assert_allclose(p.scores.sum(1), 1.0)
    assert np.all(np.diff(p.scores, axis=1) <= 0)  # most confident first
    assert p.track_ids.tolist() == list(range(10, 16)) and p.dt == CODA.dt
    full = predictor.predict(hist, labels, top_k=49)
    np.testing.assert_allclose(full.scores.sum(1), 1.0)


def test_world_frame_equivariance(predictor):
    """Rotating and translating the whole scene rotates and translates every prediction the same way."""
    rng = np.random.default_rng(1)
    hist = _scene(rng)
    labels = [0, 1, 2, 0, 1, 2]
    th, shift = 0.7, np.array([30.0, -12.0])
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    a = predictor.predict(hist, labels)
    b = predictor.predict(hist @ R.T + shift, labels)
    np.testing.assert_allclose(b.trajs, a.trajs @ R.T + shift, atol=1e-3)
    np.testing.assert_allclose(b.scores, a.scores, atol=1e-5)


def test_variable_length_histories(predictor):
    rng = np.random.default_rng(2)
    hist = _scene(rng, m=3, T=30)
    items = [hist[0], hist[1, -2:], hist[2, -7:]]  # longer than obs_len, T_min, in between
    p = predictor.predict(items, [0, 0, 2])
    assert p.trajs.shape[:2] == (3, 5) and np.isfinite(p.trajs).all()
    # a longer history is cut to its last obs_len positions
    q = predictor.predict([hist[0, -CODA.obs_len :]], [0])
    np.testing.assert_allclose(p.trajs[0], q.trajs[0], atol=1e-5)


def test_empty_frame(predictor):
    p = predictor.predict(np.zeros((0, 16, 2)), [])
    assert len(p) == 0 and p.trajs.shape == (0, 5, CODA.pred_len, 2) and p.scores.shape == (0, 5)


def test_bad_inputs_are_named(predictor):
    rng = np.random.default_rng(3)
    hist = _scene(rng, m=2)
    nan_now = hist.copy()
    nan_now[1, -1, 0] = np.nan
    with pytest.raises(ValueError, match="track 8: the current"):
        predictor.predict(nan_now, [0, 0], track_ids=[7, 8])
    inf = hist.copy()
    inf[0, 3] = np.inf
    with pytest.raises(ValueError, match="track 0: history has an infinite"):
        predictor.predict(inf, [0, 0])
    with pytest.raises(ValueError, match="at least T_min"):
        predictor.predict([hist[0], hist[1, -1:]], [0, 0])
    with pytest.raises(ValueError, match="unknown class label 7"):
        predictor.predict(hist, [0, 7])
    with pytest.raises(ValueError, match="2 histories"):
        predictor.predict(hist, [0])
    with pytest.raises(ValueError, match=r"histories\[0\]: expected shape"):
        predictor.predict([np.zeros((4, 3))], [0])
    eth = Predictor(RTMCT(ETH_UCY))
    with pytest.raises(ValueError, match="unknown class label 1.*predicts 0 \\(Pedestrian\\)"):
        eth.predict(hist[:, -8:], [0, ObjectClass.CAR])


def test_stack_histories_array_equals_list():
    rng = np.random.default_rng(4)
    hist = _scene(rng, m=4, T=5)  # shorter than obs_len: NaN-padded at the front
    hist[1, :2] = np.nan
    np.testing.assert_array_equal(stack_histories(hist, 16), stack_histories(list(hist), 16))
    long = _scene(rng, m=3, T=20)  # longer: the last obs_len kept
    np.testing.assert_array_equal(stack_histories(long, 16), stack_histories(list(long), 16))
    with pytest.raises(ValueError, match=r"histories: expected an \(M, T, 2\) array"):
        stack_histories(np.zeros((2, 5, 3)), 16)


def test_prediction_thread_count_is_restored(predictor, monkeypatch):
    """The predictor runs its forward pass at its own torch thread count and restores the process's setting.

    The thread count seen inside the forward pass is recorded directly; outputs at 1 and 2 threads are compared on
    every mode in the model's own order (no top-k), since near-tied mode scores of an untrained model may sort
    differently when the reductions are split differently across threads (seen on AMD EPYC)."""
    before = torch.get_num_threads()
    rng = np.random.default_rng(3)
    hist = _scene(rng, m=3)
    seen: list[int] = []
    try:
        torch.set_num_threads(2)
        one = Predictor(predictor.model, top_k=5)  # default: 1 thread during the call
        assert one.threads == 1
        inner = one._forward
        monkeypatch.setattr(one, "_forward", lambda b, k: (seen.append(torch.get_num_threads()), inner(b, k))[1])
        one.predict(hist, [0, 0, 0])
        assert seen == [1]
        assert torch.get_num_threads() == 2
        free = Predictor(predictor.model, top_k=5, threads=None)
        inner_free = free._forward
        monkeypatch.setattr(free, "_forward", lambda b, k: (seen.append(torch.get_num_threads()), inner_free(b, k))[1])
        free.predict(hist, [0, 0, 0])
        assert seen == [1, 2]
        # same numbers whatever the thread count, mode by mode (tolerance: float32 reductions split differently)
        model = predictor.model.eval()
        b = build_agent_batch(CODA, hist, np.zeros(3, dtype=np.int64), None, None, compact=False)
        inputs = [torch.as_tensor(a) for a in (b.obs, b.cls, b.nbr, b.nbr_cls, b.nbr_mask)]
        outs = []
        for n in (1, 2):
            torch.set_num_threads(n)
            with torch.inference_mode():
                outs.append(model.forward_reference(*inputs))
        for a, b in zip(outs[0], outs[1], strict=True):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    finally:
        torch.set_num_threads(before)
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        Predictor(predictor.model, threads=0)
