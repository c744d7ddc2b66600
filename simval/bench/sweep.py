"""``simval bench sweep``: sweep throughput (episodes/s) with 1 and 2 workers on the local and Ray backends, the
scaling ratio from 1 to 2 workers, and Ray's overhead per task (a task's round trip seen by the driver minus the
episode's wall time inside the worker).

Each (backend, workers) pair keeps one executor across its runs: ``workers`` spawned processes, or a local Ray
instance with ``workers`` CPUs started for the pair (127.0.0.1 only, dashboard off; a Ray instance this process
already runs is used as it is); one untimed warm-up round gives every worker its first episode
(imports, perception pipeline, cost-to-go maps), then each timed run sweeps the spec into a fresh folder, so nothing
is skipped as finished. The figures feed the plan in docs/scaling.md.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

NAME = "sweep"
HELP = "sweeps: episodes/s with 1 and 2 workers on the local and Ray backends, scaling, Ray's overhead per task"
BACKENDS = ("local", "ray")
GOAL_SCALING = 1.8  # episodes/s with 2 workers over 1 worker (issue 17)
GOAL_RAY_OVERHEAD = 0.05  # Ray's per-task overhead as a fraction of an episode's wall time
WARMUP_FRAMES = 2  # frames of the warm-up episodes (they build the caches, not the figures)


def add_arguments(p) -> None:
    p.add_argument("--spec", default="bench", help="sweep spec (scenes/sweeps/NAME.toml or a path; default bench)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to measure (default 1 2)")
    p.add_argument("--backends", nargs="+", choices=BACKENDS, default=list(BACKENDS), help="default: local ray")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per (backend, workers); median reported")
    p.add_argument("--seeds", type=int, default=None, metavar="N", help="only the spec's first N seeds (smoke runs)")
    p.add_argument("--frames", type=int, default=None, metavar="M", help="frames per episode (default: the spec's)")


@dataclass(frozen=True)
class Run:
    """The timed runs of one (backend, workers) pair."""

    backend: str
    workers: int
    episodes: int  # per run
    wall_s: tuple[float, ...]  # per run, driver's view (submit of the first task -> row of the last written)
    round_trip_s: tuple[float, ...]  # per task: submit -> outcome at the driver
    exec_s: tuple[float, ...]  # per task: the episode's wall time inside the worker (the row's wall_s)

    @property
    def median_s(self) -> float:
        return statistics.median(self.wall_s)

    @property
    def episodes_per_s(self) -> float:
        return self.episodes / self.median_s

    @property
    def episode_s(self) -> float:
        return statistics.median(self.exec_s)

    @property
    def overhead_s(self) -> float:
        """Median per-task overhead: round trip minus the time inside the episode."""
        return statistics.median(rt - ex for rt, ex in zip(self.round_trip_s, self.exec_s, strict=True))

    @property
    def overhead_fraction(self) -> float:
        return self.overhead_s / self.episode_s

    def to_json(self) -> dict:
        return {
            "backend": self.backend,
            "workers": self.workers,
            "episodes": self.episodes,
            "median_s": self.median_s,
            "min_s": min(self.wall_s),
            "max_s": max(self.wall_s),
            "episodes_per_s": self.episodes_per_s,
            "episode_s_median": self.episode_s,
            "round_trip_s_median": statistics.median(self.round_trip_s),
            "overhead_ms_per_task": self.overhead_s * 1e3,
            "overhead_fraction": self.overhead_fraction,
            "wall_s": list(self.wall_s),
        }


def scaling(runs: list[Run], backend: str, low: int = 1, high: int = 2) -> float:
    """episodes/s with ``high`` workers over ``low`` workers on ``backend`` (NaN when one was not measured)."""
    by_workers = {r.workers: r for r in runs if r.backend == backend}
    if low not in by_workers or high not in by_workers:
        return float("nan")
    return by_workers[high].episodes_per_s / by_workers[low].episodes_per_s


class _Timed:
    """One executor kept across the runs of a pair (``run_sweep`` closes its executor; this ``close`` only waits for
    the tasks in flight) that notes each task's round trip."""

    def __init__(self, executor):
        from simval.sweep.tasks import Task

        self._task = Task
        self.executor = executor
        self.capacity = executor.capacity
        self._submitted: dict[str, float] = {}
        self.samples: list[tuple[float, float]] = []  # (round trip s, in-worker s)

    def submit(self, task: dict, out: str) -> None:
        self._submitted[self._task.from_json(task).task_id] = time.perf_counter()
        self.executor.submit(task, out)

    def poll(self, timeout: float):
        done = self.executor.poll(timeout)
        now = time.perf_counter()
        for o in done:
            t0 = self._submitted.pop(o.task_id)
            if o.ok and o.exec_s is not None:
                self.samples.append((now - t0, o.exec_s))
        return done

    def close(self) -> None:
        while self._submitted:
            self.poll(0.2)


def _executor(backend: str, workers: int):
    if backend == "ray":
        from simval.sweep.ray_backend import RayExecutor

        return RayExecutor(workers=workers)
    from simval.sweep.executor import LocalExecutor

    return LocalExecutor(workers)


def measure(spec, backend: str, workers: int, repeats: int, tmp: Path) -> Run:
    """``repeats`` timed sweeps of ``spec`` on one executor of ``backend`` with ``workers`` workers."""
    from simval.sweep.runner import run_sweep

    executor = _executor(backend, workers)
    timed = _Timed(executor)
    try:
        warm = replace(spec, seeds=tuple(range(10_000, 10_000 + workers)), frames=WARMUP_FRAMES, gates=())
        run_sweep(warm, tmp / f"{backend}-{workers}-warmup", lambda: timed, progress=False)
        walls, samples = [], []
        for r in range(repeats):
            timed.samples = []
            t0 = time.perf_counter()
            res = run_sweep(spec, tmp / f"{backend}-{workers}-{r}", lambda: timed, progress=False)
            walls.append(time.perf_counter() - t0)
            if res.failed or not res.complete:
                failed = next((row["error"] for row in res.rows if row["status"] == "failed"), "incomplete")
                raise RuntimeError(f"bench sweep: {spec.source}: a task failed on {backend}: {failed}")
            samples += timed.samples
    finally:
        executor.close()
    return Run(
        backend=backend,
        workers=workers,
        episodes=spec.num_tasks,
        wall_s=tuple(walls),
        round_trip_s=tuple(s[0] for s in samples),
        exec_s=tuple(s[1] for s in samples),
    )


def main(args) -> int:
    from simval.bench.common import machine_info, print_table, write_json
    from simval.sweep.spec import load_spec

    if args.repeats < 1 or min(args.workers) < 1:
        raise ValueError(f"--repeats and --workers: must be >= 1, got {args.repeats} and {args.workers}")
    spec = load_spec(args.spec)
    if args.seeds is not None:
        if not 1 <= args.seeds <= len(spec.seeds):
            raise ValueError(f"--seeds: must be in 1..{len(spec.seeds)} (the spec's seeds), got {args.seeds}")
        spec = replace(spec, seeds=spec.seeds[: args.seeds])
    if args.frames is not None:
        if args.frames < 1:
            raise ValueError(f"--frames: must be >= 1, got {args.frames}")
        spec = replace(spec, frames=args.frames)
    runs = []
    with tempfile.TemporaryDirectory(prefix="simval_bench_sweep_") as tmp:
        for backend in args.backends:
            for workers in args.workers:
                runs.append(measure(spec, backend, workers, args.repeats, Path(tmp)))
    low = min(args.workers)
    base = {r.backend: r.episodes_per_s for r in runs if r.workers == low}
    print_table(
        f"sweep {spec.name}: {spec.num_tasks} episodes per run, median of {args.repeats} (after a warm-up round)",
        [
            "backend",
            "workers",
            "median s",
            "episodes/s",
            f"speed-up vs {low}",
            "episode s",
            "round trip s",
            "overhead ms/task",
            "overhead %",
        ],
        [
            [
                r.backend,
                r.workers,
                r.median_s,
                r.episodes_per_s,
                r.episodes_per_s / base[r.backend],
                r.episode_s,
                statistics.median(r.round_trip_s),
                r.overhead_s * 1e3,
                100 * r.overhead_fraction,
            ]
            for r in runs
        ],
        width=160,
    )
    ratios = {b: scaling(runs, b) for b in args.backends}
    ray_overhead = [r.overhead_fraction for r in runs if r.backend == "ray"]
    print_table(
        "goals (issue 17)",
        ["figure", "measured", "goal"],
        [[f"scaling 1 -> 2 workers, {b}", v, f">= {GOAL_SCALING}"] for b, v in ratios.items()]
        + (
            [["Ray overhead per task (fraction)", max(ray_overhead), f"<= {GOAL_RAY_OVERHEAD}"]] if ray_overhead else []
        ),
    )
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "spec": spec.name,
            "spec_file": spec.source,
            "episodes_per_run": spec.num_tasks,
            "frames_per_episode": spec.frames,
            "repeats": args.repeats,
            "runs": [r.to_json() for r in runs],
            "scaling_1_to_2": {b: (v if math.isfinite(v) else None) for b, v in ratios.items()},  # None: not measured
            "goal_scaling_1_to_2": GOAL_SCALING,
            "goal_ray_overhead_fraction": GOAL_RAY_OVERHEAD,
            "machine": machine_info(),
        },
    )
    return 0
