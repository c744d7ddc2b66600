"""`simval bench prediction-sim`: seeds and scenarios from the command line, held-out seeds enforced, recordings
outside the repository unless --data says where."""

import argparse
import json

import pytest

from simval.bench import prediction_sim as ps


def test_seeds_accept_ranges_and_lists():
    assert ps.parse_seeds("20000-20003") == (20000, 20001, 20002, 20003)
    assert ps.parse_seeds("20005, 20000-20001,20005") == (20000, 20001, 20005)
    for bad in ("20003-20000", "abc", "-3", "1-x", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="--seeds"):
            ps.parse_seeds(bad)


def test_training_seeds_and_unknown_scenarios_are_refused(tmp_path, capsys):
    from simval.cli import main

    with pytest.raises(SystemExit):
        main(["bench", "prediction-sim", "--seeds", "x"])
    assert "--seeds: 'x' is not a seed" in capsys.readouterr().err
    assert main(["bench", "prediction-sim", "--seeds", "5", "--data", str(tmp_path)]) == 2
    assert "--seeds: [5] are below 20000" in capsys.readouterr().err
    assert main(["bench", "prediction-sim", "--scenarios", "nowhere", "--data", str(tmp_path)]) == 2
    assert "--scenarios: 'nowhere' is not a scenario" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing recorded for a refused run


def test_default_recordings_go_outside_the_repository(monkeypatch, tmp_path):
    from simval.paths import REPO_ROOT

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert ps.default_cache() == tmp_path / "simval" / "prediction-sim"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert not ps.default_cache().is_relative_to(REPO_ROOT)


def test_bench_scores_each_scenario_on_the_given_seeds(tmp_path):
    """Two seeds of a short recording under --data: the table and JSON hold that scenario, both baselines beside."""
    from simval.cli import main
    from simval.datasets.trajectories import record_tracks
    from simval.paths import SCENARIOS_DIR

    folder = tmp_path / "data" / "default"
    folder.mkdir(parents=True)
    for seed in (20998, 20999):  # 10 s each (the bench would record the scenario's whole duration)
        record_tracks(SCENARIOS_DIR / "default.toml", seed, duration=10.0).save(folder / f"seed_{seed:05d}.npz")
    out = tmp_path / "out.json"
    argv = ["bench", "prediction-sim", "--seeds", "20998-20999", "--data", str(tmp_path / "data"), "--json", str(out)]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert res["seeds"] == [20998, 20999] and res["scenarios"] == ["default"]
    assert set(res["results"]["default"]) >= {"rtmct", "cv", "cv_sampled", "samples"}
    summary = res["summary"]["default/all"]
    assert summary["minADE_5_reduction_vs_cv"] > summary["minADE_5_reduction_vs_cv_sampled"] - 1.0
    assert sorted(p.name for p in folder.iterdir()) == ["seed_20998.npz", "seed_20999.npz"]  # nothing re-recorded
