"""The Ray backend of the sweeps: the same ``execute`` as the local backend, as Ray tasks.

Without an address it starts a local Ray instance bound to 127.0.0.1 with the dashboard off; with ``--address`` it
joins a running cluster (``ray://HOST:10001`` through Ray Client, or ``HOST:6379`` / ``auto`` from a cluster node;
docs/scaling.md). What travels to a worker is the task's plain dict and the output folder's name; the function is
``simval.sweep.episode.execute``, imported by the worker from the installed simval (never a callable from a spec).
Ray's own retries are off (``max_retries=0``): a task that raises comes back as an error and a worker that dies
as ``WorkerCrashedError``, and the driver's retry policy treats both as it does on the local backend.
"""

from __future__ import annotations

import os
import time

from simval.sweep.executor import Outcome, outcome_from

LOCAL_OBJECT_STORE_BYTES = 256 * 2**20  # a local instance's object store: rows are small, nothing large is shipped


def init_ray(address: str | None, num_cpus: int):
    """Connect to ``address`` or start a local instance (localhost only, no dashboard). Reuses a running
    ``ray.init`` of this process (the tests start one with ``num_cpus=2``)."""
    import ray

    if ray.is_initialized():
        return ray
    env = {"OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    if address:
        ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=False)
    else:
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            _node_ip_address="127.0.0.1",
            object_store_memory=LOCAL_OBJECT_STORE_BYTES,
            runtime_env={"env_vars": env},
            log_to_driver=False,
        )
    return ray


class RayExecutor:
    """At most ``workers`` tasks in flight on a Ray cluster (default: its CPUs)."""

    def __init__(self, workers: int | None = None, address: str | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"--workers: must be >= 1, got {workers}")
        self.ray = ray = init_ray(address, workers or os.cpu_count() or 1)
        from simval.sweep.episode import execute

        self._remote = ray.remote(num_cpus=1, max_retries=0)(execute)
        self.capacity = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._refs: dict = {}  # ObjectRef -> (task_id, submitted at)
        self.latencies: list[tuple[float, float]] = []  # (submit -> result s, in-worker s) per finished task

    def submit(self, task: dict, out: str) -> None:
        from simval.sweep.tasks import Task

        if len(self._refs) >= self.capacity:
            raise RuntimeError("RayExecutor.submit: `capacity` tasks are already in flight")
        ref = self._remote.remote(task, str(out))
        self._refs[ref] = (Task.from_json(task).task_id, time.perf_counter())

    def poll(self, timeout: float) -> list[Outcome]:
        if not self._refs:
            return []
        ready, _ = self.ray.wait(list(self._refs), num_returns=len(self._refs), timeout=timeout)
        done = []
        for ref in ready:
            task_id, t0 = self._refs.pop(ref)
            try:
                outcome = outcome_from(self.ray.get(ref))
            except self.ray.exceptions.RayError as exc:  # the worker died (killed, OOM) or the task was lost
                msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                outcome = Outcome(task_id, False, error=f"{type(exc).__name__}: {msg}", crashed=True)
            if outcome.ok and outcome.exec_s is not None:
                self.latencies.append((time.perf_counter() - t0, outcome.exec_s))
            done.append(outcome)
        return done

    def close(self) -> None:
        for ref in list(self._refs):
            self.ray.cancel(ref, force=True)
        self._refs.clear()

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
