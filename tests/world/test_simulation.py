"""Simulation frames and the ``simval run`` / ``simval preview`` commands."""

from __future__ import annotations

import json

import cv2
import numpy as np

from simval.cli import main
from simval.commands.run import run_scenario
from simval.world import Simulation, load_scenario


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


def test_ground_truth_run_reaches_the_goal_in_an_empty_scene(scenario, tmp_path):
    sc = scenario([], robot={"start": [-10.0, -2.0, 1.0], "goal": [-2.0, 3.0]}, duration=20.0)
    summary = run_scenario(sc, None, tmp_path, progress=False)
    assert summary["goal_reached"] and summary["collisions"] == []
    assert 8.9 < summary["path_length_m"] < 11.0  # 9.4 m straight, minus the 0.5 m goal tolerance, plus the turn
    assert (tmp_path / "bev.png").is_file()
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_run_command_writes_the_preview_and_is_deterministic(tmp_path, capsys):
    assert main(["run", "--frames", "12", "--out", str(tmp_path / "a")]) == 0
    assert main(["run", "default", "--frames", "12", "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "simval run" in out and "collisions" in out
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert a["frames"] == 12 and a["sim_time_s"] == 1.2 and sum(a["agents"].values()) == 25
    assert a["state_hash"] == b["state_hash"]
    image = cv2.imread(str(tmp_path / "a" / "bev.png"))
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


def test_default_scenario_runs_collision_free_to_its_goal(tmp_path):
    summary = run_scenario(load_scenario("default"), None, tmp_path, progress=False)
    assert summary["goal_reached"] and summary["collisions"] == []
