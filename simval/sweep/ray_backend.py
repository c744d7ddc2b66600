"""The Ray backend of the sweeps: the same ``execute`` as the local backend, as Ray tasks.

Without an address it starts a local Ray instance whose every server (GCS, raylet, object manager, workers, runtime
env agent) listens on 127.0.0.1 only, with the dashboard off; with ``--address`` it joins a running cluster
(``ray://HOST:10001`` through Ray Client, or ``HOST:6379`` / ``auto`` from a cluster node; docs/scaling.md).
What travels to a worker is the task's plain dict and the output folder's absolute path; the function is
``simval.sweep.episode.execute``, pickled by reference (module and name) and imported by the worker from its installed
simval, never a callable taken from a spec. Ray's own retries are off (``max_retries=0``): a task that raises comes
back as an error and a worker that dies as ``WorkerCrashedError``, and the driver's retry policy treats both as it does
on the local backend.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from simval.sweep.executor import Outcome, outcome_from

LOCAL_OBJECT_STORE_BYTES = 256 * 2**20  # a local instance's object store: rows are small, nothing large is shipped
# Read by Ray when it is imported: "0" makes a Linux driver treat its instance as a single-machine one, so that the node
# address is 127.0.0.1 and Ray's servers bind to the loopback interface instead of every interface.
LOCAL_ONLY_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
WORKER_ENV = {"OMP_NUM_THREADS": "1"}  # one thread per episode; MUJOCO_GL is added (egl unless set)


class RayUnavailable(ValueError):
    """``--backend ray`` without the ray package (a ValueError: the command line prints it as one line, exit 2)."""


def require_ray() -> None:
    """``RayUnavailable`` naming the extra that installs ray when it is missing (checked without importing it: the
    local instance's settings must be in the environment before ray is imported)."""
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise RayUnavailable(
            "--backend ray: the ray package is not installed (pip install 'simval[ray]', or 'ray>=2.9')"
        )


def worker_env() -> dict[str, str]:
    return {**WORKER_ENV, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def init_ray(address: str | None, num_cpus: int) -> tuple[object, bool]:
    """Connect to ``address`` or start a local instance (localhost only, no dashboard, ``num_cpus`` CPUs).

    Returns ``(ray, started)``: ``started`` is True when this call initialised Ray (its caller shuts it down). A
    running ``ray.init`` of this process is reused as it is (the tests start one local instance per module)."""
    if address is None and "ray" not in sys.modules:
        os.environ[LOCAL_ONLY_ENV] = "0"
    require_ray()
    import ray

    if ray.is_initialized():
        return ray, False
    runtime_env = {"env_vars": worker_env()}
    if address:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
        return ray, True
    ray.init(
        num_cpus=num_cpus,
        include_dashboard=False,
        object_store_memory=LOCAL_OBJECT_STORE_BYTES,
        runtime_env=runtime_env,
        log_to_driver=False,
    )
    node_ip = ray.util.get_node_ip_address()
    if node_ip != "127.0.0.1":
        ray.shutdown()
        raise RuntimeError(
            f"a local Ray instance started on {node_ip}, not 127.0.0.1, and was stopped: ray was imported before "
            f"init_ray could set {LOCAL_ONLY_ENV}=0 (set it in the environment before importing ray)"
        )
    return ray, True


class RayExecutor:
    """At most ``workers`` tasks in flight on a Ray cluster (default: its CPUs)."""

    def __init__(self, workers: int | None = None, address: str | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"--workers: must be >= 1, got {workers}")
        self.ray, self._started = init_ray(address, workers or os.cpu_count() or 1)
        from simval.sweep.episode import execute

        self._remote = self.ray.remote(num_cpus=1, max_retries=0)(execute)
        self.capacity = workers or max(1, int(self.ray.cluster_resources().get("CPU", 1)))
        self._refs: dict = {}  # ObjectRef -> (task_id, submitted at)
        self.latencies: list[tuple[float, float]] = []  # (submit -> result s, in-worker s) per finished task

    def submit(self, task: dict, out: str) -> None:
        from simval.sweep.tasks import Task

        if len(self._refs) >= self.capacity:
            raise RuntimeError("RayExecutor.submit: `capacity` tasks are already in flight")
        # absolute: a Ray worker's working directory is not the driver's (on a cluster, OUT is a shared mount)
        ref = self._remote.remote(task, str(Path(out).resolve()))
        self._refs[ref] = (Task.from_json(task).task_id, time.perf_counter())

    def poll(self, timeout: float) -> list[Outcome]:
        if not self._refs:
            return []
        refs = list(self._refs)
        ready, _ = self.ray.wait(refs, num_returns=1, timeout=timeout)  # returns as soon as one is done
        if ready:  # and whatever else is done by now
            ready, _ = self.ray.wait(refs, num_returns=len(refs), timeout=0)
        done = []
        for ref in ready:
            task_id, t0 = self._refs.pop(ref)
            try:
                outcome = outcome_from(self.ray.get(ref))
            except self.ray.exceptions.RayError as exc:  # the worker died (killed, OOM) or the task was lost
                text = str(exc).strip()
                msg = text.splitlines()[0] if text else type(exc).__name__
                outcome = Outcome(task_id, False, error=f"{type(exc).__name__}: {msg}", crashed=True)
            if outcome.ok and outcome.exec_s is not None:
                self.latencies.append((time.perf_counter() - t0, outcome.exec_s))
            done.append(outcome)
        return done

    def close(self) -> None:
        for ref in list(self._refs):
            self.ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started:
            self.ray.shutdown()
            self._started = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
