"""The local backend: table, resume, retries, a killed worker, gates and exit status (tiny 1 s episodes).

Slow: each test spawns worker processes and runs several episodes (~15-40 s each on a shared core); run them with
``pytest -m slow tests/sweep``."""

import json

import pyarrow.parquet as pq
import pytest
from sweep_support import Shared, runs_by_seed

from simval.cli import main
from simval.sweep.episode import is_volatile
from simval.sweep.executor import LocalExecutor
from simval.sweep.runner import run_sweep
from simval.sweep.spec import load_spec

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def local():
    """``run_sweep``'s executor factory: two spawned workers kept for the module."""
    executor = LocalExecutor(2)
    yield lambda: Shared(executor)
    executor.close()


def stable(rows):
    """The rows without the columns that describe how and when they ran."""
    return [{k: v for k, v in r.items() if not is_volatile(k)} for r in rows]


def test_sweep_writes_one_row_per_task_with_every_metric(make_spec, tmp_path, capsys):
    spec = make_spec(seeds=(1, 2), modes=("oracle", "noisy-oracle"), extra='gates = ["success >= 0.0"]')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [(r["seed"], r["mode"]) for r in rows] == [
        (1, "oracle"),
        (1, "noisy-oracle"),
        (2, "oracle"),
        (2, "noisy-oracle"),
    ]
    assert len({r["task_id"] for r in rows}) == 4
    for r in rows:
        assert r["status"] == "ok" and r["attempts"] == 1 and r["frames"] == 10
        assert r["outcome"] == "timeout"  # 2 m in 1 s is out of reach
        assert r["code_version"].startswith("simval ")
        assert r["wall_s"] > 0 and r["finished_at"] >= r["started_at"]
        for metric in ("nav.success", "nav.collisions", "det.mAP", "trk.MOTA", "lat.plan_ms", "nav.path_length"):
            assert metric in r
    assert rows[0]["det.mAP"] == pytest.approx(100.0) and rows[1]["det.mAP"] < 100.0  # oracle vs noisy
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert table == [{k: r.get(k) for k in table[0]} for r in rows]
    md = (out / "report.md").read_text()
    assert "Wilson" in md and "| tiny | oracle |" in md and (out / "rates.png").stat().st_size > 5000
    assert "passed: `success >= 0`" in md


def test_a_failed_gate_exits_1_and_a_bad_spec_exits_2(make_spec, tmp_path, capsys):
    spec = make_spec(seeds=(1,), extra='gates = ["success >= 0.5", "nav.path_length.max <= 100"]')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"]) == 1
    out = capsys.readouterr().out
    assert "gate failed: success = 0 fails success >= 0.5" in out and "path_length" not in out.split("gate failed")[1]
    bad = make_spec(seeds=(1,), extra='gates = ["success >= lots"]', name="bad")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "b"), "--no-progress"]) == 2
    assert "bad.toml: gates[0]: threshold 'lots' is not a number" in capsys.readouterr().err


def test_resumed_sweep_equals_an_uninterrupted_one_and_reruns_nothing(make_spec, tmp_path, local):
    spec = load_spec(make_spec(seeds=(1, 2, 3, 4)))
    whole = run_sweep(spec, tmp_path / "whole", local, progress=False)
    assert whole.complete and whole.ran == 4
    (tmp_path / "runs.log").unlink()
    part = run_sweep(spec, tmp_path / "part", local, progress=False, stop_after=2)
    assert not part.complete and len(part.rows) >= 2
    done_before = {r["seed"] for r in part.rows}
    rest = run_sweep(spec, tmp_path / "part", local, progress=False)
    assert rest.complete and rest.skipped == len(done_before) and rest.ran == 4 - len(done_before)
    runs = runs_by_seed(tmp_path)
    for seed in done_before:  # a finished task never runs again
        assert runs[seed] == 1
    assert stable(rest.rows) == stable(whole.rows)
    again = run_sweep(spec, tmp_path / "part", local, progress=False)
    assert again.ran == 0 and stable(again.rows) == stable(whole.rows)


def test_a_raising_task_is_retried_then_recorded_as_failed(make_spec, tmp_path, local):
    once = load_spec(make_spec(planner="RaiseOnce", seeds=(1, 2)))
    res = run_sweep(once, tmp_path / "once", local, progress=False)
    by_seed = {r["seed"]: r for r in res.rows}
    assert by_seed[2]["status"] == "ok" and by_seed[2]["attempts"] == 2 and by_seed[1]["attempts"] == 1
    always = load_spec(make_spec(planner="AlwaysRaise", seeds=(1, 2), extra="retries = 2", name="always"))
    res = run_sweep(always, tmp_path / "always", local, progress=False)
    by_seed = {r["seed"]: r for r in res.rows}
    assert len(res.rows) == 2 and res.failed == 1
    assert by_seed[2]["status"] == "failed" and by_seed[2]["outcome"] == "error" and by_seed[2]["attempts"] == 3
    assert "RuntimeError: planner always fails on seed 2" in by_seed[2]["error"]
    assert by_seed[1]["status"] == "ok"


def test_a_killed_worker_costs_only_its_task(make_spec, tmp_path, local):
    spec = load_spec(make_spec(planner="KillOnce", seeds=(1, 2, 3, 4)))
    outcomes = []
    res = run_sweep(spec, tmp_path / "k", local, progress=False, on_outcome=lambda t, o: outcomes.append(o))
    assert (tmp_path / "killed").exists()  # the worker did die
    crashed = [o for o in outcomes if o.crashed]
    assert len(crashed) == 1 and "died" in crashed[0].error
    assert res.complete and res.failed == 0 and len(res.rows) == 4
    assert len({r["task_id"] for r in res.rows}) == 4  # nothing lost, nothing duplicated
    assert runs_by_seed(tmp_path) == {1: 1, 2: 2, 3: 1, 4: 1}  # only the killed task ran again
    assert {r["seed"]: r["attempts"] for r in res.rows} == {1: 1, 2: 2, 3: 1, 4: 1}
