"""`simval bench sweep`: its figures from synthetic timings, and a 1-worker smoke run on both backends (the real
measurement, with 1 and 2 workers, is `simval bench sweep --json PATH`)."""

import json
import math

import pytest
from sweep_support import require_ray

from simval.bench.sweep import Run, scaling
from simval.cli import main


def _run(backend, workers, wall, rt=(1.1, 1.2, 1.0), ex=(1.0, 1.0, 1.0)):
    return Run(backend, workers, episodes=8, wall_s=wall, round_trip_s=rt, exec_s=ex)


def test_episodes_per_second_scaling_and_overhead_from_medians():
    one = _run("ray", 1, (8.0, 10.0, 9.0))
    two = _run("ray", 2, (5.0, 4.0, 6.0))
    assert one.episodes_per_s == pytest.approx(8 / 9.0) and two.episodes_per_s == pytest.approx(8 / 5.0)
    assert scaling([one, two], "ray") == pytest.approx(9.0 / 5.0)
    assert math.isnan(scaling([one, two], "local"))
    assert one.overhead_s == pytest.approx(0.1) and one.overhead_fraction == pytest.approx(0.1)
    row = two.to_json()
    assert row["overhead_ms_per_task"] == pytest.approx(100.0) and row["min_s"] == 4.0


@pytest.mark.slow
def test_bench_sweep_smoke_run_writes_its_json(tmp_path, capsys):
    require_ray()
    path = tmp_path / "bench.json"
    argv = ["bench", "sweep", "--workers", "1", "--backends", "local", "ray", "--seeds", "1", "--frames", "5"]
    assert main([*argv, "--repeats", "1", "--json", str(path)]) == 0
    out = json.loads(path.read_text())
    assert out["benchmark"] == "sweep" and out["episodes_per_run"] == 1 and out["frames_per_episode"] == 5
    assert [(r["backend"], r["workers"]) for r in out["runs"]] == [("local", 1), ("ray", 1)]
    for r in out["runs"]:
        assert r["episodes_per_s"] > 0 and r["round_trip_s_median"] >= r["episode_s_median"] > 0
    assert set(out["scaling_1_to_2"]) == {"local", "ray"}  # not measured with --workers 1: NaN
    assert "overhead ms/task" in capsys.readouterr().out


def test_bad_bench_options_exit_2(capsys):
    assert main(["bench", "sweep", "--seeds", "0", "--backends", "local"]) == 2
    assert "--seeds: must be in 1..8" in capsys.readouterr().err
