"""``simval generate --backend ray``: the sequences of a run as Ray tasks, the same bytes as the local backend.

A task is one sequence: its ``SequenceSpec`` as plain data (``to_json()``), the output folder's absolute path and the
image format. The task function (``simval.datasets.generate.simulate_task``, passed in by the caller) rebuilds the
spec and calls the same ``simulate_sequence`` as a local worker, which writes ``OUT/.NAME.partial`` and renames it to
``OUT/NAME`` (on a cluster OUT is a folder every node mounts at the same path). It is a module-level function,
pickled by reference: the worker imports it from its installed simval, never receives it as code.
Ray's retries are off: an error in a sequence stops the run as it does locally, and the next run resumes it.

Ray's workers are processes the raylet starts (fork + exec of a fresh interpreter), so no worker inherits a MuJoCo
Renderer; ``MUJOCO_GL`` (egl unless set) reaches them through the runtime environment.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from simval.datasets.suites import SequenceSpec


def sequence_from_json(d: dict) -> SequenceSpec:
    """The ``SequenceSpec`` of ``spec.to_json()`` (JSON lists back to the tuples of the dataclass)."""
    return SequenceSpec(
        **{
            **d,
            "route": tuple(tuple(float(c) for c in p) for p in d["route"]),
            "calib_rotation_deg": tuple(d["calib_rotation_deg"]),
            "calib_translation_m": tuple(d["calib_translation_m"]),
        }
    )


def run_on_ray(
    todo: list[SequenceSpec],
    out: Path,
    workers: int,
    image_format: str,
    address: str | None,
    on_done: Callable[[SequenceSpec, dict], None],
    task: Callable[[dict, str, str], dict],
) -> None:
    """Simulate ``todo`` with at most ``workers`` sequences in flight, each by ``task(spec_json, out, image_format)``;
    ``on_done(spec, result)`` per finished one. Without ``address`` a local instance (localhost only, no dashboard,
    ``workers`` CPUs) is started and stopped."""
    from simval.sweep.ray_backend import init_ray

    ray, started = init_ray(address, workers)
    remote = ray.remote(num_cpus=1, max_retries=0)(task)
    queue = list(reversed(todo))
    pending: dict = {}  # ObjectRef -> SequenceSpec
    target = str(Path(out).resolve())
    try:
        while queue or pending:
            while queue and len(pending) < workers:
                spec = queue.pop()
                pending[remote.remote(spec.to_json(), target, image_format)] = spec
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                spec = pending.pop(ref)
                on_done(spec, ray.get(ref))  # re-raises a worker's error here (as its own exception type)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
