import json

import numpy as np
import pytest

from perception.pipeline import PerceptionMode, PipelineConfig
from simval.cli import main
from simval.loop import ClosedLoop, LoopConfig
from simval.report import check_gates, parse_comparison, parse_gate, score_run
from simval.report.gates import at_most
from simval.world import parse_scenario

EASY = {
    "map": "campus",
    "duration": 25.0,
    "robot": {"start": [-16.0, 1.0, 0.0], "goal": [-4.0, 1.0]},
    "agents": [
        # one standing on the straight line to the goal, one crossing it at walking speed
        {"class": "pedestrian", "behaviour": "stand", "positions": [[-10.0, 1.2, 0.0]]},
        {"class": "pedestrian", "behaviour": "walk", "positions": [[-7.0, -4.0, 1.57]], "goals": [[-7.0, 8.0]]},
    ],
}


@pytest.fixture(scope="module")
def easy_run():
    sc = parse_scenario(EASY, name="easy")
    with ClosedLoop(sc, LoopConfig(sensors=False)) as loop:
        result = loop.run()
    return result, score_run(result)


def test_planner_reaches_the_goal_without_collision(easy_run):
    result, scores = easy_run
    nav = scores.navigation
    assert nav["success"] == 1.0 and nav["collisions"] == 0 and result.world.collisions == []
    assert nav["min_separation"] > 0.0  # the discs never overlap
    # 12 m at up to 1.2 m/s: 10 s straight; a detour around the standing pedestrian costs a few seconds at most
    assert 10.0 <= nav["time_to_goal"] < 18.0
    assert 11.5 <= nav["path_length"] < 12 * 1.25
    assert result.reached_goal and abs(result.goal_time - nav["time_to_goal"]) <= 0.11


def test_oracle_scores_are_perfect_and_noise_lowers_them(easy_run):
    _, scores = easy_run
    assert scores.detection["mAP"] == pytest.approx(100.0)
    assert scores.tracking["MOTA"] > 95.0 and scores.tracking["id_switches"] == 0
    assert scores.prediction["samples"] > 100 and scores.prediction["minADE5"] < 0.3
    sc = parse_scenario(EASY, name="easy")
    cfg = LoopConfig(perception=PipelineConfig(mode=PerceptionMode.NOISY_ORACLE), sensors=False, frames=60)
    with ClosedLoop(sc, cfg) as loop:
        noisy = score_run(loop.run())
    assert noisy.detection["mAP"] < 90.0
    assert noisy.prediction["minADE5"] > scores.prediction["minADE5"]


def test_gates_have_a_direction_per_metric():
    scores = {"det.mAP": 72.0, "nav.collisions": 1.0, "pred.minADE5": 0.4, "lat.track_ms": 3.0, "lat.loop_fps": 12.0}
    assert at_most("nav.collisions") and at_most("pred.minADE5") and at_most("lat.track_ms")
    assert at_most("pred.minADE5.Pedestrian") and at_most("trk.id_switches")
    assert not at_most("det.mAP") and not at_most("nav.success") and not at_most("trk.MOTA")
    assert not at_most("lat.loop_fps")  # frames per second: higher is better, although it is a latency figure
    assert check_gates([parse_gate("det.mAP=70"), parse_gate("pred.minADE5=0.5")], scores) == []
    assert check_gates([parse_gate("lat.loop_fps=10"), parse_comparison("lat.loop_fps>=10")], scores) == []
    failed = check_gates(
        [parse_gate("det.mAP=75"), parse_gate("nav.collisions=0"), parse_gate("lat.loop_fps=15")], scores
    )
    assert failed == [
        "det.mAP = 72 fails the gate det.mAP >= 75",
        "nav.collisions = 1 fails the gate nav.collisions <= 0",
        "lat.loop_fps = 12 fails the gate lat.loop_fps >= 15",
    ]
    # an explicit comparator overrides the direction
    assert check_gates([parse_comparison("det.mAP<=71")], scores) == ["det.mAP = 72 fails the gate det.mAP <= 71"]
    assert "was not measured" in check_gates([parse_gate("det.AP.Car=1")], {"det.mAP": 1.0})[0]
    for bad in ("det.mAP", "=3", "det.mAP=high", "det.mAP=inf", "det.AP.Bus=1", "lat.loop_fps>=10"):
        with pytest.raises(ValueError, match="--fail-under"):
            parse_gate(bad)
    for bad in ("det.mAP=3", "det.mAP>3", "det.nope>=3", "lat.loop_fps>=fast"):
        with pytest.raises(ValueError, match="--gate"):
            parse_comparison(bad)
    with pytest.raises(ValueError, match="unknown metric 'nav.speed'"):
        at_most("nav.speed")


def test_unknown_gate_metric_is_refused_before_the_run(tmp_path, capsys):
    from simval.cli import main

    assert main(["run", "--fail-under", "det.mAPP=3", "--out", str(tmp_path / "o"), "--frames", "2"]) == 2
    assert "unknown metric 'det.mAPP'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["run", "--gate", "lat.loop_fps=>10", "--out", str(tmp_path / "o"), "--frames", "2"]) == 2
    assert "--gate" in capsys.readouterr().err


def _easy_file(tmp_path, duration=3.0):
    d = dict(EASY, duration=duration)
    lines = [
        f'map = "{d["map"]}"',
        f"duration = {d['duration']}",
        "[robot]",
        f"start = {d['robot']['start']}",
        f"goal = {d['robot']['goal']}",
    ]
    lines += ["[[agents]]", 'class = "pedestrian"', 'behaviour = "stand"', "positions = [[-10.0, 1.2, 0.0]]"]
    p = tmp_path / "easy.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def test_run_writes_the_report_and_the_recording(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(
        [
            "run",
            _easy_file(tmp_path),
            "--frames",
            "6",
            "--camera-every",
            "3",
            "--out",
            str(out),
            "--fail-under",
            "nav.collisions=0",
            "--fail-under",
            "det.mAP=50",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    for table in ("navigation", "detection", "tracking", "prediction", "latency"):
        assert table in text
    report = json.loads((out / "report.json").read_text())
    assert report["scenario"]["frames"] == 6 and report["perception"] == "oracle"
    assert report["metrics"]["nav.collisions"] == 0 and report["gates_failed"] == []
    assert any("constant-velocity" in n or "RTMCT" in n for n in report["notes"])
    md = (out / "report.md").read_text()
    assert "## Figures" in md and "bev_snapshots.png" in md
    for png in ("bev_snapshots.png", "precision_recall.png", "ade_by_horizon.png", "latency.png", "bev.png"):
        assert (out / png).stat().st_size > 5000, png
    rrd = out / "recording.rrd"
    assert rrd.stat().st_size > 50_000  # LiDAR points and two camera images


def test_failed_gate_returns_one_with_a_message(tmp_path, capsys):
    rc = main(
        [
            "run",
            _easy_file(tmp_path),
            "--frames",
            "3",
            "--no-sensors",
            "--no-record",
            "--out",
            str(tmp_path / "o"),
            "--fail-under",
            "nav.success=1",
            "--fail-under",
            "det.mAP=50",
        ]
    )
    assert rc == 1
    out = capsys.readouterr().out
    assert "gate failed: nav.success = 0 fails the gate nav.success >= 1" in out
    assert "det.mAP" not in out.split("gate failed")[-1]
    assert main(["run", _easy_file(tmp_path), "--frames", "3", "--fail-under", "det.mAP"]) == 2
    assert "expected METRIC=VALUE" in capsys.readouterr().err


def test_loop_is_deterministic():
    sc = parse_scenario(EASY, name="easy")
    runs = []
    for _ in range(2):
        with ClosedLoop(sc, LoopConfig(sensors=False, frames=30)) as loop:
            r = loop.run()
        runs.append((r.world.state_hash(), np.array([x.plan.v for x in r.records])))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_bad_loop_config_is_named():
    with pytest.raises(ValueError, match="frames"):
        LoopConfig(frames=0)
    with pytest.raises(ValueError, match="'full' needs the sensors"):
        LoopConfig(perception=PipelineConfig(mode=PerceptionMode.FULL), sensors=False)


@pytest.mark.slow
def test_full_mode_runs_unimt_and_says_when_it_is_untrained(tmp_path, capsys):
    rc = main(
        [
            "run",
            _easy_file(tmp_path),
            "--perception",
            "full",
            "--frames",
            "3",
            "--no-record",
            "--out",
            str(tmp_path / "full"),
        ]
    )
    assert rc == 0
    report = json.loads((tmp_path / "full" / "report.json").read_text())
    assert report["perception"] == "full"
    notes = " ".join(report["notes"])
    assert "UniMT weights" in notes  # either the shipped weights or the loud untrained note
    assert report["metrics"]["lat.detect_ms"] > 1.0  # the detector really ran


def test_full_mode_with_the_shipped_weights_detects_the_pedestrian_ahead():
    """The shipped UniMT in the closed loop finds the pedestrian standing 6 m ahead of the robot: a detection of the
    right class within 0.5 m of it in most frames. Untrained weights (or weights not loaded) fail this: their boxes
    land anywhere, with scores near the 0.1 prior."""
    from simval.loop import UNIMT_WEIGHTS

    assert UNIMT_WEIGHTS.is_file(), f"no shipped UniMT weights at {UNIMT_WEIGHTS}"
    sc = parse_scenario(EASY, name="easy")
    cfg = LoopConfig(perception=PipelineConfig(mode=PerceptionMode.FULL), camera_every=1, frames=6)
    with ClosedLoop(sc, cfg) as loop:
        result = loop.run()
    assert any("UniMT weights" in n and "UNTRAINED" not in n for n in loop.notes)
    hits = 0
    for rec in result.records:
        t = rec.truth
        ped = t.boxes[(t.labels == 0) & (np.hypot(t.boxes[:, 0] - 6.0, t.boxes[:, 1]) < 1.0)]
        assert len(ped) == 1  # the standing pedestrian, about 6 m ahead in the ego frame
        d = rec.output.detections
        near = (d.labels == 0) & (np.hypot(d.boxes[:, 0] - ped[0, 0], d.boxes[:, 1] - ped[0, 1]) < 0.5)
        hits += bool(near.any())
    assert hits >= 4, f"the pedestrian ahead was detected in {hits} of {len(result.records)} frames"
