"""Simulation frames and the ``simval run`` / ``simval preview`` commands."""

from __future__ import annotations

import json

import cv2
import numpy as np

from simval.cli import main
from simval.world import Simulation


def test_simulation_yields_frames_at_the_sensor_rate(scenario):
    sc = scenario(
        [
            {
                "class": "pedestrian",
                "behaviour": "walk",
                "count": 3,
                "spawn": {"center": [0.0, 0.0], "size": [10.0, 10.0]},
            }
        ],
        duration=1.5,
    )
    sim = Simulation(sc)
    frames = list(sim.frames())
    assert len(frames) == sc.num_frames == 15 and sim.done
    for k, (frame, truth) in enumerate(frames, start=1):
        assert frame.points.shape == (0, 5) and frame.points.dtype == np.float32
        assert frame.frame_index == k and frame.sequence == sc.name
        assert frame.timestamp == truth.timestamp
        assert abs(frame.timestamp - 0.1 * k) < 1e-9
        np.testing.assert_array_equal(frame.ego_pose, truth.ego_pose)
        assert len(truth) == 3
    assert len(sim.world.history[1]) == 16  # t = 0 and every frame


def test_run_command_writes_its_preview(tmp_path):
    """``simval run`` (extended by the closed loop) still writes the BEV preview and the JSON summary."""
    assert main(["run", "--frames", "12", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 12
    image = cv2.imread(str(tmp_path / "bev.png"))
    assert image is not None and image.std() > 10


def test_preview_command_renders_the_scene(tmp_path):
    assert main(["preview", "corridor", "--out", str(tmp_path), "--time", "1.0"]) == 0
    overview = cv2.imread(str(tmp_path / "overview.png"))
    bev = cv2.imread(str(tmp_path / "bev.png"))
    assert overview.shape == (960, 1280, 3) and overview.std() > 10
    assert bev is not None and bev.std() > 10


def test_commands_report_bad_input_in_one_line(tmp_path, capsys):
    assert main(["run", "nowhere", "--out", str(tmp_path)]) == 2
    assert main(["run", "--frames", "0", "--out", str(tmp_path)]) == 2
    assert main(["preview", "default", "--out", str(tmp_path), "--time", "-1"]) == 2
    err = capsys.readouterr().err
    assert "nowhere.toml not found" in err and "--frames" in err and "--time" in err
