"""One sweep task in a worker: the closed loop of ``simval run`` on plain data, returning one row of the table.

``execute(task, out)`` is what both backends call in their worker processes. It never raises: an error becomes
``{"ok": False, "error": ...}`` and the driver decides whether to retry. A row holds every metric of ``simval run``
(``RunScores.flat()``: ``nav.*``, ``det.*``, ``trk.*``, ``pred.*``, ``lat.*``), the episode's outcome, its seed, the
code version and timings. Per process, the perception pipeline of each mode and the cost-to-go maps are built once
and reused (a pipeline is reset between episodes, so reuse does not change a result).
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from pathlib import Path

import numpy as np

from simval.sweep.tasks import Task

RECORDINGS_DIR = "recordings"
# columns that describe how and when a task ran rather than what it measured: left out when tables are compared
VOLATILE_COLUMNS = ("wall_s", "started_at", "finished_at", "worker", "attempts")
VOLATILE_PREFIXES = ("lat.",)  # latencies and loop rates are timings

_PIPELINES: dict = {}  # perception mode -> Pipeline, per worker process
_COSTMAPS: dict = {}  # ClosedLoop's cost-to-go cache, per worker process
_CODE_VERSION: str | None = None


def is_volatile(column: str) -> bool:
    return column in VOLATILE_COLUMNS or column.startswith(VOLATILE_PREFIXES)


def code_version() -> str:
    """``simval VERSION (COMMIT)`` of the code this process runs (computed once per process)."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        import simval
        from simval.paths import git_commit

        _CODE_VERSION = f"simval {simval.__version__} ({git_commit()})"
    return _CODE_VERSION


def prepare_worker() -> None:
    """One thread per worker (the backends run one episode per core) and off-screen GL."""
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)


def outcome_of(metrics: dict) -> str:
    """success | collision | timeout of a finished episode (a collision outranks reaching the goal afterwards)."""
    if metrics.get("nav.collisions", 0) > 0:
        return "collision"
    if metrics.get("nav.success", 0) >= 1:
        return "success"
    return "timeout"


def _pipeline(mode):
    from perception.pipeline import PipelineConfig
    from simval.loop import build_pipeline

    if mode not in _PIPELINES:
        _PIPELINES[mode] = build_pipeline(PipelineConfig(mode=mode))
    return _PIPELINES[mode]


def run_episode(task: Task, out: Path) -> dict:
    """Run ``task``; returns its row (raises on errors)."""
    from perception.pipeline import PerceptionMode
    from simval.loop import ClosedLoop, LoopConfig
    from simval.planner import load_planner
    from simval.report import score_run
    from simval.world.scenario import parse_scenario

    started = time.time()
    t0 = time.perf_counter()
    scenario = parse_scenario(task.scenario, source=f"sweep task {task.scenario_name}", name=task.scenario_name)
    mode = PerceptionMode.parse(task.mode)
    pipeline, notes = _pipeline(mode)
    cfg = LoopConfig(
        perception=pipeline.config,
        frames=task.frames,
        sensors=task.sensors,
        camera_every=1 if mode is PerceptionMode.FULL else task.camera_every,
    )
    planner = load_planner(task.planner)
    record_to = None
    if task.record != "none":
        rec_dir = out / RECORDINGS_DIR
        rec_dir.mkdir(parents=True, exist_ok=True)
        record_to = rec_dir / f".{task.task_id}.partial.rrd"
    with ClosedLoop(scenario, cfg, seed=task.seed, pipeline=pipeline, costmaps=_COSTMAPS, planner=planner) as loop:
        recorder = None
        if record_to is not None:
            from simval.record import Recorder

            recorder = Recorder(record_to, loop.world)
        while not loop.done:
            rec = loop.step()
            if recorder is not None:
                recorder(rec, loop.last_frame)
        if recorder is not None:
            recorder.close()
        result = loop.result(time.perf_counter() - t0)
    scores = score_run(result)
    metrics = scores.flat()
    outcome = outcome_of(metrics)
    recording = None
    if record_to is not None:
        if task.record == "all" or outcome != "success":
            final = record_to.with_name(f"{task.task_id}.rrd")
            os.replace(record_to, final)
            recording = f"{RECORDINGS_DIR}/{final.name}"
        else:
            record_to.unlink(missing_ok=True)
    world = result.world
    gx, gy = scenario.robot.goal
    return {
        **task_columns(task),
        "status": "ok",
        "outcome": outcome,
        "error": None,
        "frames": len(result.records),
        "sim_time_s": round(float(world.time), 6),
        "distance_to_goal_m": round(float(np.hypot(gx - world.robot.x, gy - world.robot.y)), 4),
        "state_hash": world.state_hash(),
        "recording": recording,
        "notes": "; ".join(notes),
        "code_version": code_version(),
        **{k: _number(v) for k, v in sorted(metrics.items())},
        "wall_s": round(time.perf_counter() - t0, 4),
        "started_at": started,
        "finished_at": time.time(),
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }


def task_columns(task: Task) -> dict:
    return {
        "index": task.index,
        "task_id": task.task_id,
        "family": task.family,
        "scenario": task.scenario_name,
        "seed": task.seed,
        "mode": task.mode,
        "planner": task.planner,
    }


def failed_row(task: Task, error: str, attempts: int) -> dict:
    """The row of a task that failed every attempt: its error, no metrics."""
    return {
        **task_columns(task),
        "status": "failed",
        "outcome": "error",
        "error": error,
        "code_version": code_version(),
        "attempts": attempts,
    }


def _number(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def execute(task: dict, out: str) -> dict:
    """The worker entry point of both backends: ``{"ok": True, "row": ...}`` or ``{"ok": False, "error": ...}``."""
    t = Task.from_json(task)
    try:
        prepare_worker()
        return {"ok": True, "task_id": t.task_id, "row": run_episode(t, Path(out))}
    except Exception as exc:  # noqa: BLE001 (any error of an episode is recorded with the task, never lost)
        last = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(last.filename).name}:{last.lineno} in {last.name}"
        return {"ok": False, "task_id": t.task_id, "error": f"{type(exc).__name__}: {exc} ({where})"}
