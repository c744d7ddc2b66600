import dataclasses

import numpy as np
import pytest
import torch

from perception.core.boxes import wrap_angle
from perception.core.classes import ObjectClass
from perception.detection.config import Fusion, ablation, tiny, wheelchair, wheelchair_cpu
from perception.detection.detector import Detector, TrainBatch
from perception.detection.synthetic import synthetic_frame


def _frames(n, cfg, seed=0, agents=3):
    rng = np.random.default_rng(seed)
    out = [
        synthetic_frame(
            rng,
            cfg.voxel.point_range,
            num_agents=agents,
            image_hw=(96, 128),
            num_cameras=cfg.image.num_cameras,
            azimuth_step_deg=0.8,
        )
        for _ in range(n)
    ]
    return [f for f, _ in out], [t for _, t in out]


def test_detector_returns_detections_in_the_box_convention():
    cfg = tiny()
    frames, _ = _frames(1, cfg)
    det = Detector(cfg, seed=0)(frames[0])
    assert det.boxes.shape == (len(det), 7) and len(det) == cfg.post.top_k
    assert np.all(det.boxes[:, 3:6] > 0)
    np.testing.assert_allclose(wrap_angle(det.boxes[:, 6]), det.boxes[:, 6])
    assert set(det.labels.tolist()) <= {int(c) for c in cfg.classes}
    assert np.all((det.scores >= 0) & (det.scores <= 1))


def test_same_seed_same_model_and_output():
    """Same seed: identical parameters, and identical output on one thread. With more threads the sparse
    convolutions' scatter-adds sum in a run-dependent order (2e-6 m seen at 2 threads), so the output agrees to a
    tolerance there."""
    cfg = tiny()
    frames, _ = _frames(1, cfg)
    da, db = Detector(cfg, seed=3), Detector(cfg, seed=3)
    for (n, p), q in zip(da.model.state_dict().items(), db.model.state_dict().values(), strict=True):
        assert torch.equal(p, q), n
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        a, b = da(frames[0]), db(frames[0])
        np.testing.assert_array_equal(a.boxes, b.boxes)
    finally:
        torch.set_num_threads(threads)
    from perception.detection.inputs import frames_to_inputs

    with torch.no_grad():  # raw outputs (decoded top-k could swap near-tied queries)
        inputs = frames_to_inputs(frames[:1], cfg)
        ra, rb = da.model.eval()(inputs)[-1], db.model.eval()(inputs)[-1]
    for x, y in zip(ra, rb, strict=True):
        torch.testing.assert_close(x, y, atol=1e-4, rtol=1e-4)
    c = Detector(cfg, seed=4)(frames[0])
    assert not np.array_equal(a.scores, c.scores)


def test_bad_inputs_are_named():
    cfg = tiny()
    frames, _ = _frames(1, cfg)
    det = Detector(cfg)
    bad = dataclasses.replace(frames[0], points=np.zeros((10, 2), np.float32))
    with pytest.raises(ValueError, match=r"frames\[0\]\.points"):
        det(bad)
    with pytest.raises(ValueError, match="expects 1 camera"):
        det(dataclasses.replace(frames[0], images=[], cameras=[]))
    with pytest.raises(ValueError, match="uint8"):
        det(dataclasses.replace(frames[0], images=[frames[0].images[0].astype(np.float32)]))
    with pytest.raises(ValueError, match="SECOND strides"):
        dataclasses.replace(cfg, voxel=dataclasses.replace(cfg.voxel, voxel_size=(0.8, 0.15, 0.2))).validate()
    with pytest.raises(ValueError, match="multiples of 32"):
        dataclasses.replace(cfg, image=dataclasses.replace(cfg.image, image_hw=(100, 128))).validate()


def test_forward_train_losses_and_gradients():
    cfg = tiny()
    frames, truths = _frames(2, cfg)
    det = Detector(cfg, seed=0)
    losses = det.forward_train(TrainBatch.from_truths(frames, truths), torch.Generator().manual_seed(0))
    n_layers = cfg.decoder.num_layers
    assert {f"layer{i}.{k}" for i in range(n_layers) for k in ("cls", "l1", "dn_cls", "dn_l1")} < set(losses)
    assert torch.isfinite(losses["loss"])
    losses["loss"].backward()
    grads = {n: p.grad for n, p in det.model.named_parameters()}
    for prefix in ("vfe", "sparse", "image", "mme.l2i_layers", "mme.down", "mme.final", "bev", "decoder"):
        with_grad = [n for n, g in grads.items() if n.startswith(prefix) and g is not None and g.abs().sum() > 0]
        assert with_grad, f"no gradient reaches {prefix}"


@pytest.mark.parametrize(
    "variant",
    [
        {"l2i": False, "i2l": False},
        {"l2i": True, "i2l": False},
        {"l2i": False, "i2l": True},
        {"fusion": Fusion.GLOBAL},
        {"fusion": Fusion.BILINEAR},
        {"multi_scale": False},
        {"lidar_only": True},
    ],
)
def test_ablation_variants_run(variant):
    cfg = ablation(tiny(), **variant)
    frames, truths = _frames(1, cfg)
    det = Detector(cfg, seed=0)
    assert len(det(frames[0])) == cfg.post.top_k
    loss = det.forward_train(TrainBatch.from_truths(frames, truths))["loss"]
    assert torch.isfinite(loss)
    if variant.get("lidar_only"):
        assert det.model.image is None and det.model.mme is None
    if variant == {"l2i": False, "i2l": False}:
        assert det.model.mme is None


def test_configs_validate():
    w, c = wheelchair(), wheelchair_cpu()
    assert w.voxel.grid_size == (192, 256, 36) and w.encoder_grid == (48, 64, 8)
    assert w.image.image_hw == (480, 640) and w.decoder.num_queries == 150 and w.post.top_k == 50
    assert c.image.num_cameras == 1 and ObjectClass.PEDESTRIAN in c.classes


def test_tiny_model_overfits_a_few_synthetic_frames():
    cfg = dataclasses.replace(tiny(), decoder=dataclasses.replace(tiny().decoder, dn_groups=0))
    frames, truths = _frames(2, cfg, seed=1, agents=2)
    det = Detector(cfg, seed=0)
    opt = torch.optim.AdamW(det.model.parameters(), lr=2e-3, weight_decay=0.0)
    batch = TrainBatch.from_truths(frames, truths)
    history = []
    for _ in range(30):
        opt.zero_grad()
        loss = det.forward_train(batch)["loss"]
        loss.backward()
        torch.nn.utils.clip_grad_norm_(det.model.parameters(), 35.0)
        opt.step()
        history.append(loss.item())
    assert min(history[-5:]) < 0.3 * history[0], history


def _paper_frame(cfg, seed=0):
    rng = np.random.default_rng(seed)
    frame, truth = synthetic_frame(rng, cfg.voxel.point_range, num_agents=4, image_hw=cfg.image.image_hw)
    return frame, truth


@pytest.mark.parametrize("factory", [wheelchair_cpu, wheelchair])
def test_wheelchair_configs_forward_and_loss(factory):
    cfg = factory()
    frame, truth = _paper_frame(cfg)
    det = Detector(cfg, seed=0)
    out = det(frame)
    assert out.boxes.shape == (len(out), 7) and np.isfinite(out.boxes).all()
    assert len(out) <= cfg.post.top_k
    losses = det.forward_train(TrainBatch.from_truths([frame], [truth]), torch.Generator().manual_seed(0))
    assert len([k for k in losses if k.endswith(".cls")]) == cfg.decoder.num_layers
    assert torch.isfinite(losses["loss"])
    losses["loss"].backward()
    assert all(torch.isfinite(p.grad).all() for p in det.model.parameters() if p.grad is not None)


def test_frame_without_points_in_range_still_runs_on_the_camera():
    cfg = tiny()
    frames, truths = _frames(1, cfg)
    far = frames[0].points.copy()
    far[:, 0] += 100.0  # every point outside the range
    frame = dataclasses.replace(frames[0], points=far)
    det = Detector(cfg, seed=0)
    out = det(frame)
    assert len(out) == cfg.post.top_k and np.isfinite(out.boxes).all()
    assert torch.isfinite(det.forward_train(TrainBatch.from_truths([frame], truths))["loss"])


def test_dataset_configs():
    from perception.detection.config import coda, nuscenes

    c, n = coda(), nuscenes()
    assert (c.image.num_cameras, c.image.image_hw, c.decoder.num_queries, c.post.top_k) == (2, (640, 768), 500, 100)
    assert c.encoder_grid == (140, 140, 8)  # [36, 560, 560] -> [8, 140, 140] as in the released CODa config
    assert (n.image.num_cameras, n.image.dims) == (6, (96, 192, 384, 768))


@pytest.mark.slow
def test_coda_config_full_size_forward():
    from perception.detection.config import coda

    cfg = coda()
    rng = np.random.default_rng(0)
    frame, _ = synthetic_frame(rng, cfg.voxel.point_range, num_agents=6, image_hw=cfg.image.image_hw, num_cameras=2)
    out = Detector(cfg, seed=0)(frame)
    assert len(out) <= cfg.post.top_k and np.isfinite(out.boxes).all()
