"""The detector's training path: schedule, parameter groups, observability rule, ignored objects, checkpoints
(atomic, resumable, refused for another config), and learning proven on decoded boxes."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from perception.core.classes import ObjectClass
from perception.core.types import Truth
from perception.data.augment import GridMask, grid_mask
from perception.data.detection import DetectionBatch, DetectionDataConfig, DetectionDataset, select_ignored
from perception.detection.checkpoint import (
    config_from_dict,
    config_to_dict,
    export_weights,
    load_checkpoint,
    read_weights,
)
from perception.detection.config import Fusion, ablation, tiny, wheelchair_cpu
from perception.detection.detector import Detector, on_ignored
from perception.detection.inputs import frames_to_inputs
from perception.detection.synthetic import synthetic_frame
from perception.detection.train import CHECKPOINT, LOG, TrainConfig, lr_factor, param_groups, train
from simval.metrics.detection import LOOSE_IOU, DetectionSet, evaluate_detection

CLASSES = (ObjectClass.PEDESTRIAN, ObjectClass.CYCLIST)


def _pairs(n, cfg, seed=0, agents=3):
    rng = np.random.default_rng(seed)
    return [
        synthetic_frame(
            rng, cfg.voxel.point_range, num_agents=agents, image_hw=(64, 96), classes=CLASSES, azimuth_step_deg=0.8
        )
        for _ in range(n)
    ]


def test_lr_schedule_is_the_cyclic_cosine():
    cfg = TrainConfig(steps=300, warmup=0.2, peak_mult=6.0, final_mult=1e-3)
    assert lr_factor(0, cfg) == pytest.approx(1.0)
    assert lr_factor(60, cfg) == pytest.approx(6.0)  # peak at the end of the warm-up
    assert lr_factor(300, cfg) == pytest.approx(1e-3)
    f = [lr_factor(s, cfg) for s in range(301)]
    assert all(b >= a - 1e-12 for a, b in zip(f[:60], f[1:61], strict=True))  # rises
    assert all(b <= a + 1e-12 for a, b in zip(f[60:-1], f[61:], strict=True))  # then falls
    assert lr_factor(180, cfg) == pytest.approx(1e-3 + (6 - 1e-3) / 2)  # cosine midpoint
    with pytest.raises(ValueError, match="warmup"):
        TrainConfig(warmup=1.0).validate()


def test_param_groups_give_the_image_backbone_its_factor_and_no_decay_to_norms():
    det = Detector(tiny(), seed=0)
    groups = param_groups(det.model, TrainConfig(image_backbone_lr_mult=0.1))
    by_name = {g["name"]: g for g in groups}
    assert by_name["backbone"]["lr_mult"] == 0.1 and by_name["main"]["lr_mult"] == 1.0
    assert by_name["main_no_decay"]["weight_decay"] == 0.0
    ids = [id(p) for g in groups for p in g["params"]]
    assert len(ids) == len(set(ids)) == sum(1 for p in det.model.parameters() if p.requires_grad)
    backbone = {id(p) for n, p in det.model.named_parameters() if n.startswith("image.") and "fpn" not in n}
    assert backbone == {id(p) for g in groups if g["name"].startswith("backbone") for p in g["params"]}


def test_observability_rule_and_ignored_objects():
    t = Truth(
        boxes=np.tile([5.0, 0, 0, 0.6, 0.6, 1.7, 0], (4, 1)),
        labels=np.array([0, 0, 0, 1]),
        num_points=np.array([10, 0, 1, 0]),
        visible=np.array([0.0, 0.5, 0.1, 0.0]),
    )
    cfg = DetectionDataConfig(min_points=3, min_visible=0.3, classes=(0, 2))
    b = DetectionBatch.from_truths([None], [t], cfg)
    assert b.labels[0].tolist() == [0, 0]  # 10 points; camera-visible 0.5
    assert select_ignored(t, cfg).tolist() == [False, False, True, False]  # the car is not a kept class
    assert len(b.ignore[0]) == 1


def test_queries_on_ignored_objects_are_not_negatives():
    code = torch.tensor([[5.0, 0.0, 0, 0, 0, 0, 0, 1], [5.5, 0.2, 0, 0, 0, 0, 0, 1], [9.0, 0.0, 0, 0, 0, 0, 0, 1]])
    ignore = torch.tensor([[5.0, 0.0, 0.0, 0.6, 0.6, 1.7, 0.0]])
    assert on_ignored(code, ignore).tolist() == [True, True, False]  # half-diagonal 0.42 m + 0.3 m
    cfg = tiny()
    ((frame, truth),) = _pairs(1, cfg, agents=3)
    det = Detector(cfg, seed=0)
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    empty = DetectionBatch([frame], [torch.zeros(0, 7)], [torch.zeros(0, dtype=torch.long)], None)
    # no target: every query is a negative, unless it lies on an ignored object
    everywhere = torch.tensor([[x, y, 0.0, 30.0, 30.0, 2.0, 0.0] for x in (2.4, 7.2) for y in (-2.4, 2.4)])
    plain = det.forward_train(empty, gen(), denoising=False)
    ign = det.forward_train(dataclasses.replace(empty, ignore=[everywhere]), gen(), denoising=False)
    assert plain["layer0.cls"] > 0 and ign["layer0.cls"] == 0
    part = torch.as_tensor(truth.boxes[:1], dtype=torch.float32)  # one small ignored box: some negatives remain
    some = det.forward_train(dataclasses.replace(empty, ignore=[part]), gen(), denoising=False)
    assert 0 < some["layer0.cls"] <= plain["layer0.cls"]
    assert "layer0.dn_cls" not in ign  # denoising off


def test_grid_mask_drops_a_quarter_with_the_mean_colour():
    img = np.full((64, 96, 3), 7, np.uint8)
    out = grid_mask(img, GridMask(prob=1.0, ratio=0.5), np.random.default_rng(0))
    dropped = (out != 7).all(-1)
    assert 0.1 < dropped.mean() < 0.4 and (out[dropped] == [124, 116, 104]).all()
    assert (img == 7).all()  # input untouched
    assert (grid_mask(img, GridMask(prob=0.0), np.random.default_rng(0)) == img).all()


def test_config_round_trip_and_refusal_of_another_config(tmp_path):
    for cfg in (tiny(), wheelchair_cpu(), ablation(wheelchair_cpu(), lidar_only=True, fusion=Fusion.GLOBAL)):
        assert config_from_dict(config_to_dict(cfg)) == cfg
    det = Detector(tiny(), seed=0)
    path = tmp_path / "w.pt"
    export_weights(path, det.cfg, det.model, {"note": "x"})
    cfg, state, meta = read_weights(path, tiny())
    assert cfg == tiny() and meta == {"note": "x"}
    assert read_weights(path, dataclasses.replace(tiny(), post=dataclasses.replace(tiny().post, top_k=3)))[0] == tiny()
    with pytest.raises(ValueError, match=r"w\.pt: made for another UniMT config .*use_camera"):
        read_weights(path, ablation(tiny(), lidar_only=True))
    other = dataclasses.replace(tiny(), classes=(ObjectClass.PEDESTRIAN,))
    with pytest.raises(ValueError, match="classes"):
        read_weights(path, other)
    for bad, what in ((b"", "empty"), (b"garbage" * 10, "not a readable torch file")):
        (tmp_path / "bad.pt").write_bytes(bad)
        with pytest.raises(ValueError, match=what):
            read_weights(tmp_path / "bad.pt")
    (tmp_path / "cut.pt").write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match=r"cut\.pt: not a readable torch file"):
        read_weights(tmp_path / "cut.pt")
    # a file written before a field existed loads when the field has its default, and is refused otherwise
    blob = torch.load(path, weights_only=False)
    del blob["config"]["decoder"]["refine_references"]
    torch.save(blob, tmp_path / "old.pt")
    assert read_weights(tmp_path / "old.pt", tiny())[0] == tiny()
    refined = dataclasses.replace(tiny(), decoder=dataclasses.replace(tiny().decoder, refine_references=True))
    with pytest.raises(ValueError, match=r"old\.pt: made for another UniMT config .*refine_references"):
        read_weights(tmp_path / "old.pt", refined)


def test_reference_refinement_samples_around_the_previous_layers_centres():
    base = tiny()
    cfg = dataclasses.replace(base, decoder=dataclasses.replace(base.decoder, refine_references=True))
    outs = {}
    for c in (base, cfg):
        det = Detector(c, seed=0)
        seen = []
        for layer in det.model.decoder.layers:
            layer.cross.register_forward_pre_hook(lambda m, a, seen=seen: seen.append(a[2].detach().clone()))
        frame, _ = synthetic_frame(np.random.default_rng(1), c.voxel.point_range, image_hw=c.image.image_hw)
        det.model.eval()
        with torch.no_grad():
            outs[c] = (det.model(frames_to_inputs([frame], c, det.device)), seen)
    (plain, plain_refs), (refined, refined_refs) = outs[base], outs[cfg]
    assert len(plain_refs) == len(refined_refs) == base.decoder.num_layers
    learned = plain_refs[0]
    assert all(torch.equal(r, learned) for r in plain_refs)  # released behaviour: one reference for every layer
    assert torch.equal(refined_refs[0], learned)
    head = refined_refs  # layer l+1 samples at layer l's predicted centre, in normalised range coordinates
    r = base.voxel.point_range
    lo, size = torch.tensor(r[:3]), torch.tensor(r[3:]) - torch.tensor(r[:3])
    for l in range(1, len(head)):
        want = ((refined[l - 1][1][..., :3] - lo) / size).clamp(0, 1)
        assert torch.allclose(head[l], want, atol=1e-6)
        assert not torch.allclose(head[l], learned, atol=1e-3)
    assert torch.allclose(refined[0][1], plain[0][1])  # the first layer is unchanged
    assert not torch.allclose(refined[-1][1], plain[-1][1])


def _tiny_run(tmp_path, name, steps, resume=False, stop_after=None, ema=0.0):
    cfg = tiny()
    ds = DetectionDataset([_pairs(4, cfg, seed=1)], DetectionDataConfig(classes=(0, 2)), seed=5)
    det = Detector(cfg, seed=3)
    tcfg = TrainConfig(steps=steps, batch_size=2, checkpoint_every=2, log_every=1, eval_every=0, seed=3, ema=ema)
    if stop_after is not None:  # an interrupted run: the same config, stopped after `stop_after` steps
        calls = {"n": 0}
        orig = det.forward_train

        def limited(*a, **k):
            calls["n"] += 1
            if calls["n"] > stop_after:
                raise KeyboardInterrupt
            return orig(*a, **k)

        det.forward_train = limited
        with pytest.raises(KeyboardInterrupt):
            train(det, ds, tmp_path / name, tcfg, progress=False)
        return det
    train(det, ds, tmp_path / name, tcfg, resume=resume, progress=False)
    return det


def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    full = _tiny_run(tmp_path, "full", steps=6)
    _tiny_run(tmp_path, "resumed", steps=6, stop_after=5)  # checkpoint at step 4, step 5 lost
    assert load_checkpoint(tmp_path / "resumed" / CHECKPOINT, tiny())["step"] == 4
    with pytest.raises(ValueError, match="already there"):
        _tiny_run(tmp_path, "resumed", steps=6)
    with pytest.raises(ValueError, match="another TrainConfig .*steps"):
        _tiny_run(tmp_path, "resumed", steps=8, resume=True)
    resumed = _tiny_run(tmp_path, "resumed", steps=6, resume=True)
    for (n, a), b in zip(full.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, msg=n)
    log = (tmp_path / "resumed" / LOG).read_text().splitlines()
    assert log[0].startswith("step,epoch") and "lr" in log[0] and "layer0.cls" in log[0]


def test_weight_average_is_what_is_shipped_and_it_resumes(tmp_path):
    """With ``ema`` the exported weights are the moving average of the weights after each step (decay ramped as
    min(ema, (1 + t) / (10 + t))), not the last weights, and an interrupted run resumes to the same average."""
    cfg = tiny()
    ds = DetectionDataset([_pairs(4, cfg, seed=1)], DetectionDataConfig(classes=(0, 2)), seed=5)
    det = Detector(cfg, seed=3)
    states = []
    orig = det.forward_train

    def record(*a, **k):  # the weights each step starts from
        states.append({n: v.detach().clone() for n, v in det.model.state_dict().items()})
        return orig(*a, **k)

    det.forward_train = record
    tcfg = TrainConfig(steps=6, batch_size=2, checkpoint_every=2, log_every=1, eval_every=0, seed=3, ema=0.5)
    train(det, ds, tmp_path / "full", tcfg, progress=False)
    states.append({n: v.detach().clone() for n, v in det.model.state_dict().items()})
    avg = {n: v.clone() for n, v in states[0].items()}
    for t in range(1, 7):
        d = min(0.5, (1 + t) / (10 + t))
        for n, v in states[t].items():
            avg[n] = d * avg[n] + (1 - d) * v if v.is_floating_point() else v
    shipped = read_weights(tmp_path / "full" / "best.pt", cfg)[1]
    moved = 0
    for n, v in avg.items():
        if v.is_floating_point():
            torch.testing.assert_close(shipped[n], v, atol=2e-3, rtol=2e-3, msg=n)  # float16 weights
            moved += not torch.allclose(v, states[-1][n], atol=1e-4)
    assert moved > 10  # the average is not the last weights
    _tiny_run(tmp_path, "resumed", steps=6, stop_after=5, ema=0.5)
    resumed = load_checkpoint(tmp_path / "resumed" / CHECKPOINT, cfg)
    assert resumed["step"] == 4 and "ema" in resumed
    _tiny_run(tmp_path, "resumed", steps=6, resume=True, ema=0.5)
    full_ema = load_checkpoint(tmp_path / "full" / CHECKPOINT, cfg)["ema"]
    for n, v in load_checkpoint(tmp_path / "resumed" / CHECKPOINT, cfg)["ema"].items():
        torch.testing.assert_close(v, full_ema[n], msg=n)
    with pytest.raises(ValueError, match="TrainConfig.ema must be in"):
        TrainConfig(ema=1.0).validate()


def test_warm_start_begins_from_the_weights_with_a_fresh_optimiser(tmp_path):
    first = _tiny_run(tmp_path, "first", steps=4)
    export_weights(tmp_path / "w.pt", first.cfg, first.model, {"step": 4})
    cfg = tiny()
    ds = DetectionDataset([_pairs(4, cfg, seed=1)], DetectionDataConfig(classes=(0, 2)), seed=5)
    tcfg = TrainConfig(steps=2, batch_size=2, checkpoint_every=2, log_every=1, eval_every=0, seed=3)
    seen = {}
    warm = Detector(cfg, seed=9)  # other initial parameters: the warm start must replace every one of them
    orig = warm.forward_train

    def first_call(*a, **k):  # the parameters the first step starts from
        seen.setdefault("state", {n: v.clone() for n, v in warm.model.state_dict().items()})
        return orig(*a, **k)

    warm.forward_train = first_call
    train(warm, ds, tmp_path / "warm", tcfg, progress=False, init_weights=tmp_path / "w.pt")
    want = read_weights(tmp_path / "w.pt", cfg)[1]
    for n, v in seen["state"].items():
        torch.testing.assert_close(v, want[n], msg=n)  # float16 weights, read back as float32
    blob = load_checkpoint(tmp_path / "warm" / CHECKPOINT, cfg)
    assert blob["step"] == 2  # a new run: its own step count, schedule and optimiser state
    assert all(s["step"] == 2 for s in blob["optimizer"]["state"].values())
    with pytest.raises(ValueError, match=r"w\.pt: made for another UniMT config .*use_camera"):
        train(
            Detector(ablation(cfg, lidar_only=True), seed=0),
            ds,
            tmp_path / "other",
            tcfg,
            progress=False,
            init_weights=tmp_path / "w.pt",
        )


def test_lidar_warm_up_starts_fusion_from_the_lidar_only_weights(tmp_path):
    """A fusion run from LiDAR-only weights: every LiDAR-only parameter copied, MDA's fused output projection reads
    the LiDAR half as trained and the image half from zero (so the decoder layer's output is the LiDAR-only one for
    the same sampled features), image backbone and MME fresh; weights of anything else are refused."""
    cfg = tiny()
    lidar_cfg = ablation(cfg, lidar_only=True)
    lidar = Detector(lidar_cfg, seed=4)
    export_weights(tmp_path / "lidar.pt", lidar_cfg, lidar.model, {"step": 7})
    ds = DetectionDataset([_pairs(4, cfg, seed=1)], DetectionDataConfig(classes=(0, 2)), seed=5)
    tcfg = TrainConfig(steps=1, batch_size=2, checkpoint_every=1, log_every=1, eval_every=0, seed=3)
    fusion = Detector(cfg, seed=9)
    fresh = {n: v.clone() for n, v in fusion.model.state_dict().items()}
    seen = {}
    orig = fusion.forward_train

    def first_call(*a, **k):
        seen.setdefault("state", {n: v.clone() for n, v in fusion.model.state_dict().items()})
        return orig(*a, **k)

    fusion.forward_train = first_call
    train(fusion, ds, tmp_path / "fusion", tcfg, progress=False, init_lidar_weights=tmp_path / "lidar.pt")
    start, want = seen["state"], read_weights(tmp_path / "lidar.pt", lidar_cfg)[1]
    widened = 0
    for n, v in want.items():
        if start[n].shape == v.shape:
            torch.testing.assert_close(start[n], v, msg=n)
        else:
            d = v.shape[1]
            assert n.endswith("cross.out_proj.weight") and torch.all(start[n][:, :d] == 0)
            torch.testing.assert_close(start[n][:, d:], v, msg=n)
            widened += 1
    assert widened == cfg.decoder.num_layers
    untouched = [n for n in start if n not in want]
    assert any(n.startswith("image") for n in untouched) and any(n.startswith("mme") for n in untouched)
    for n in untouched:
        torch.testing.assert_close(start[n], fresh[n], msg=n)
    # the fused projection of [image, LiDAR] features equals the LiDAR-only projection of the LiDAR features
    layer = next(k for k in want if k.endswith("cross.out_proj.weight"))
    w, b = start[layer], start[layer.replace("weight", "bias")]
    v_img, v_pc = torch.randn(5, w.shape[1] // 2), torch.randn(5, w.shape[1] // 2)
    torch.testing.assert_close(
        torch.cat([v_img, v_pc], -1) @ w.T + b, v_pc @ want[layer].T + want[layer.replace("weight", "bias")]
    )
    export_weights(tmp_path / "fusion.pt", cfg, fusion.model, {"step": 1})
    with pytest.raises(ValueError, match=r"fusion\.pt: made for another UniMT config"):
        train(
            Detector(cfg, seed=0), ds, tmp_path / "f2", tcfg, progress=False, init_lidar_weights=tmp_path / "fusion.pt"
        )
    with pytest.raises(ValueError, match="initialises a fusion model"):
        train(
            Detector(lidar_cfg, seed=0),
            ds,
            tmp_path / "l2",
            tcfg,
            progress=False,
            init_lidar_weights=tmp_path / "lidar.pt",
        )


def test_overfit_reaches_high_ap_on_decoded_boxes():
    """Learning shown on decoded boxes, not a falling loss: 4 frames, 300 steps of the training loop, then BEV AP_R40
    >= 90 per class at the loose IoU (0.25; the test-sized model's BEV cells are 0.6 m) on those frames. An
    untrained model scores ~0 here; a model that only lowers its loss without placing boxes fails."""
    torch.set_num_threads(1)
    cfg = dataclasses.replace(tiny(), post=dataclasses.replace(tiny().post, score_threshold=0.05))
    pairs = _pairs(4, cfg, seed=2, agents=3)
    det = Detector(cfg, seed=0)
    ds = DetectionDataset([pairs], DetectionDataConfig(classes=(0, 2), global_aug=None), seed=0)
    tcfg = TrainConfig(
        steps=300,
        batch_size=2,
        lr=2e-3,
        peak_mult=1.0,
        warmup=0.0,
        final_mult=0.05,
        eval_every=0,
        dn_off=0.25,
        checkpoint_every=10_000,
        log_every=10_000,
    )
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        train(det, ds, d, tcfg, progress=False)
    dets = det.detect([f for f, _ in pairs])
    res = evaluate_detection(DetectionSet.from_frames([t for _, t in pairs], dets), LOOSE_IOU, classes=CLASSES)
    for c in ("Pedestrian", "Cyclist"):
        curve = res.iou[c]["bev"]["hard"]
        if curve.num_gt:
            assert 100 * curve.ap40 >= 90, (c, curve.ap40)
    assert math.isfinite(res.centre_map)


def test_half_turn_heading_loss_and_cost():
    """With ``heading_half_turn`` a box predicted with yaw + pi costs nothing more than the exact box; without it
    (the released loss) it costs the full heading error. Loss and matching cost agree."""
    from perception.detection.box_coder import encode_boxes
    from perception.detection.config import LossConfig
    from perception.detection.losses import detection_losses
    from perception.detection.matching import l1_cost

    gt = torch.tensor([[5.0, 1.0, 0.0, 0.8, 0.6, 1.7, 0.4]])
    turned = gt.clone()
    turned[0, 6] = 0.4 - math.pi
    quarter = gt.clone()
    quarter[0, 6] = 0.4 + math.pi / 2
    code_gt, code_turned, code_quarter = encode_boxes(gt), encode_boxes(turned), encode_boxes(quarter)
    logits = torch.zeros(1, 2)
    labels = torch.tensor([0])
    for half, turned_cost in ((True, 0.0), (False, 0.25 * 2 * (2 * math.sin(0.4) + 2 * math.cos(0.4)) / 2)):
        cfg = LossConfig(heading_half_turn=half)
        _, l1 = detection_losses(logits, code_turned, labels, code_gt, 1.0, cfg)
        assert float(l1) == pytest.approx(turned_cost, abs=1e-5)
        assert float(l1_cost(code_turned, code_gt, cfg)[0, 0]) * cfg.l1_weight == pytest.approx(turned_cost, abs=1e-5)
        _, lq = detection_losses(logits, code_quarter, labels, code_gt, 1.0, cfg)
        assert float(lq) > 0.1  # a quarter turn is an error either way
    assert wheelchair_cpu().loss.heading_half_turn and not tiny().loss.heading_half_turn


def test_fused_adamw_equals_the_per_tensor_update():
    from perception.detection.train import make_optimizer

    cfg = TrainConfig(lr=1e-3)
    models = [Detector(tiny(), seed=0).model for _ in range(2)]
    opts = [make_optimizer(m, cfg, fused=f) for m, f in zip(models, (True, False), strict=True)]
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        grads = [torch.randn(p.shape, generator=gen) for p in models[0].parameters()]
        for m, opt in zip(models, opts, strict=True):
            for p, g in zip(m.parameters(), grads, strict=True):
                p.grad = g.clone()
            opt.step()
    for a, b in zip(models[0].parameters(), models[1].parameters(), strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)
