"""`simval bench miscalibration`: the calibration error is what it claims to be, it reaches a fusion model and not a
LiDAR-only one, and the bench writes its table and plot (tiny untrained models on generated smoke frames)."""

import json

import numpy as np
import pytest
import torch

from perception.detection.checkpoint import export_weights
from perception.detection.config import ablation, tiny
from perception.detection.detector import Detector
from simval.bench import miscalibration as mc
from simval.cli import main
from simval.datasets.generate import GenerateConfig, generate
from simval.detection_eval import EvalFrames, open_runs


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    generate(GenerateConfig("smoke", out, sequences=1, frames=3, seed=5, workers=1), progress=False)
    return out


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    folder = tmp_path_factory.mktemp("weights")
    paths = {}
    for name, cfg in (("fusion", tiny()), ("lidar", ablation(tiny(), lidar_only=True))):
        torch.manual_seed(0)
        det = Detector(cfg, seed=0)
        export_weights(folder / f"{name}.pt", cfg, det.model, {"note": "untrained, for the bench's test"})
        paths[name] = folder / f"{name}.pt"
    return paths


def test_error_transform_has_the_requested_angle_and_offset():
    axes, dirs = mc.frame_errors(50, seed=3)
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0)
    for a, d in zip(axes[:5], dirs[:5], strict=True):
        E = mc.error_transform(mc.Setting(rotation_deg=2.0, translation_cm=5.0), a, d)
        R = E[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        angle = np.rad2deg(np.arccos((np.trace(R) - 1) / 2))
        assert angle == pytest.approx(2.0)
        np.testing.assert_allclose(R @ a, a, atol=1e-12)  # the axis is fixed
        assert np.linalg.norm(E[:3, 3]) == pytest.approx(0.05)
    np.testing.assert_array_equal(mc.error_transform(mc.Setting(), axes[0], dirs[0]), np.eye(4))
    assert [s.name for s in mc.settings((0, 1), (0, 5))] == ["clean", "rot 1 deg", "trans 5 cm"]


def test_a_rotation_moves_projected_points_by_the_expected_pixels(smoke):
    """1 degree about the camera's vertical axis shifts a far point's column by about fx * tan(1 deg)."""
    s = open_runs(smoke)[0]
    frame = s.frame(0)
    cam = frame.cameras[0]
    p = np.array([0.0, 0.0, 20.0, 1.0])  # 20 m ahead in the camera frame
    lidar_p = np.linalg.inv(cam.lidar2cam) @ p
    moved = mc.perturbed(frame, mc.error_transform(mc.Setting(rotation_deg=1.0), np.array([0, 1.0, 0]), np.ones(3)))
    uv = [(c.lidar2img @ lidar_p)[:2] / (c.lidar2img @ lidar_p)[2] for c in (cam, moved.cameras[0])]
    assert abs(uv[1][0] - uv[0][0]) == pytest.approx(cam.intrinsics[0, 0] * np.tan(np.deg2rad(1.0)), rel=1e-3)
    assert moved.images[0] is frame.images[0] and moved.points is frame.points  # only the calibration changes


def test_errors_reach_the_fusion_model_and_not_the_lidar_only_one(smoke, weights):
    from perception.detection.checkpoint import read_weights

    frames = EvalFrames(open_runs(smoke), 1)
    axes, dirs = mc.frame_errors(3, seed=0)
    outs = {}
    for name, path in weights.items():
        cfg, state, _ = read_weights(path)
        det = Detector(cfg)
        det.model.load_state_dict(state)
        det.model.eval()
        for s in (mc.Setting(), mc.Setting(rotation_deg=3.0)):
            _, dets = mc.detect_under(det, frames, s, axes, dirs, cfg.use_camera)
            outs[name, s.name] = np.concatenate([d.scores for d in dets])
    np.testing.assert_array_equal(outs["lidar", "clean"], outs["lidar", "rot 3 deg"])
    assert not np.array_equal(outs["fusion", "clean"], outs["fusion", "rot 3 deg"])


def test_bench_writes_the_table_and_plot_and_checks_the_control(smoke, weights, tmp_path):
    js, png = tmp_path / "m.json", tmp_path / "m.png"
    argv = ["bench", "miscalibration", "--weights", str(weights["fusion"]), str(weights["lidar"])]
    argv += ["--data", str(smoke), "--stride", "1", "--rotations", "0", "2", "--translations", "10"]
    assert main([*argv, "--json", str(js), "--plot", str(png)]) == 0
    res = json.loads(js.read_text())
    assert res["frames"] == 3 and [s["name"] for s in res["settings"]] == ["clean", "rot 2 deg", "trans 10 cm"]
    assert len(res["controls"]) == 1 and "LiDAR-only" in res["controls"][0]
    assert png.stat().st_size > 5000
