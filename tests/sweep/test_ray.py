"""The Ray backend on a local Ray instance (``ray.init(num_cpus=2, include_dashboard=False)`` on 127.0.0.1): the same
table as the local backend, resume, retries and a killed worker (tiny 1 s episodes).

Slow: starting the instance takes ~20 s on a shared core, and each test runs several episodes. Without ray the tests
are skipped, except under CI=true, where the missing package is a failure."""

import json

import pyarrow.parquet as pq
import pytest
from sweep_support import Shared, require_ray, runs_by_seed, stable

from simval.cli import main
from simval.sweep.runner import run_sweep
from simval.sweep.spec import load_spec

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def ray_instance():
    """One local instance for the module (2 CPUs, localhost only, no dashboard), started by the backend's init."""
    require_ray()
    from simval.sweep.ray_backend import init_ray

    ray, started = init_ray(None, num_cpus=2)
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def on_ray(ray_instance):
    """``run_sweep``'s executor factory: one RayExecutor (2 tasks in flight) kept for the module."""
    from simval.sweep.ray_backend import RayExecutor

    executor = RayExecutor(workers=2)
    yield lambda: Shared(executor)
    executor.close()


def test_the_local_instance_listens_on_localhost_only(ray_instance):
    ray = ray_instance
    assert ray.util.get_node_ip_address() == "127.0.0.1"
    nodes = ray.nodes()
    assert len(nodes) == 1 and nodes[0]["NodeManagerAddress"] == "127.0.0.1"
    assert ray.get_runtime_context().gcs_address.startswith("127.0.0.1:")
    assert ray.cluster_resources()["CPU"] == 2


def test_ray_and_local_backends_give_the_same_table(make_spec, tmp_path, ray_instance):
    spec = make_spec(seeds=(1, 2), modes=("oracle", "noisy-oracle"), extra='gates = ["success >= 0.0"]')
    tables = {}
    for backend in ("local", "ray"):
        out = tmp_path / backend
        argv = ["sweep", str(spec), "--out", str(out), "--backend", backend, "--workers", "2", "--no-progress"]
        assert main(argv) == 0
        tables[backend] = json.loads((out / "results.json").read_text())["rows"]
    local, ray = tables["local"], tables["ray"]
    assert len(ray) == 4 and all(r["status"] == "ok" and r["attempts"] == 1 for r in ray)
    assert {r["worker"] for r in ray} != {r["worker"] for r in local}  # they did run elsewhere
    assert stable(ray) == stable(local)
    parquet = pq.read_table(tmp_path / "ray" / "results.parquet").to_pylist()
    assert stable(parquet) == stable(local)


def test_resumed_ray_sweep_equals_an_uninterrupted_one_and_reruns_nothing(make_spec, tmp_path, on_ray):
    spec = load_spec(make_spec(seeds=(1, 2, 3, 4)))
    whole = run_sweep(spec, tmp_path / "whole", on_ray, progress=False)
    assert whole.complete and whole.ran == 4
    (tmp_path / "runs.log").unlink()
    part = run_sweep(spec, tmp_path / "part", on_ray, progress=False, stop_after=2)
    assert not part.complete and len(part.rows) >= 2
    done_before = {r["seed"] for r in part.rows}
    rest = run_sweep(spec, tmp_path / "part", on_ray, progress=False)
    assert rest.complete and rest.skipped == len(done_before) and rest.ran == 4 - len(done_before)
    runs = runs_by_seed(tmp_path)
    for seed in done_before:  # a finished task never runs again
        assert runs[seed] == 1
    assert stable(rest.rows) == stable(whole.rows)


def test_a_raising_task_is_retried_then_recorded_as_failed_on_ray(make_spec, tmp_path, on_ray):
    spec = load_spec(make_spec(planner="AlwaysRaise", seeds=(1, 2), extra="retries = 1"))
    res = run_sweep(spec, tmp_path / "always", on_ray, progress=False)
    by_seed = {r["seed"]: r for r in res.rows}
    assert len(res.rows) == 2 and res.failed == 1 and by_seed[1]["status"] == "ok"
    assert by_seed[2]["status"] == "failed" and by_seed[2]["attempts"] == 2
    assert "RuntimeError: planner always fails on seed 2" in by_seed[2]["error"]


def test_a_killed_ray_worker_costs_only_its_task(make_spec, tmp_path, on_ray):
    spec = load_spec(make_spec(planner="KillOnce", seeds=(1, 2, 3, 4)))
    outcomes = []
    res = run_sweep(spec, tmp_path / "k", on_ray, progress=False, on_outcome=lambda t, o: outcomes.append(o))
    assert (tmp_path / "killed").exists()  # the worker did die
    crashed = [o for o in outcomes if o.crashed]
    assert len(crashed) == 1 and "WorkerCrashedError" in crashed[0].error
    assert res.complete and res.failed == 0 and len(res.rows) == 4
    assert len({r["task_id"] for r in res.rows}) == 4  # nothing lost, nothing duplicated
    assert runs_by_seed(tmp_path) == {1: 1, 2: 2, 3: 1, 4: 1}  # only the killed task ran again
    assert {r["seed"]: r["attempts"] for r in res.rows} == {1: 1, 2: 2, 3: 1, 4: 1}
