"""``simval run [SCENARIO]``: the main job. The closed loop (world, LiDAR + camera, perception pipeline, avoidance
planner) on a scenario (default: ``default``) with the shipped weights; a progress bar; tables of detection,
tracking, prediction, navigation and latency; a report (``report.json``, ``report.md``, figures), a ground-truth BEV
(``bev.png``), a short ``summary.json`` and a rerun recording, in a new folder ``runs/<scenario>-<timestamp>/``
(``runs/latest`` points to the newest) or in ``--out DIR``, which must be empty unless ``--overwrite``
(``simval.commands.run_outputs``): no run replaces another silently.

Perception modes (``--perception``): ``oracle`` (default: truth boxes into the tracker and predictor), ``noisy-oracle``
(truth with noise, misses and false positives), ``full`` (the shipped UniMT weights on the sensor frames; without
weights it runs untrained ones and says so).
Without shipped RTMCT weights the predictor is the constant-velocity baseline (the report's notes say which ran).

``--fail-under METRIC=VALUE`` (repeatable) makes the exit status 1 when a gate fails, for CI, in the metric's own
direction: "at least" for scores, rates and frames per second (``det.mAP=70``: mAP >= 70 %, ``lat.loop_fps=10``),
"at most" for counts, errors, times and latencies (``nav.collisions=0``, ``pred.minADE5=0.5``,
``lat.perception_ms=100``). ``--gate 'METRIC>=VALUE'`` or ``'METRIC<=VALUE'`` states the comparator. An unknown metric
is refused before the run (exit 2); ``report.json`` lists every metric a run measured.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

DEFAULT_SCENARIO = "default"
MODES = ("oracle", "noisy-oracle", "full")


def add_parser(sub) -> None:
    from simval.report.gates import metric_help

    p = sub.add_parser(
        "run",
        help="the closed loop on a scenario: perception, planner, scores, report and recording",
        description=__doc__.split("\n\n", 1)[0],
    )
    p.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name or TOML path (default: default)"
    )
    p.add_argument("--perception", choices=MODES, default="oracle", help="perception mode (default: oracle)")
    p.add_argument(
        "--planner",
        default=None,
        metavar="MODULE:CLASS",
        help="the planner driving the robot: module:Class or path/to/file.py:Class, built with no arguments, or "
        "agent:PATH.zip, a trained policy (default: the built-in simval.planner:SamplingPlanner; baselines "
        "simval.planner:ConstantVelocityPlanner, :OrcaPlanner, :SocialForceRobot; see docs/closed_loop.md)",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        metavar="N",
        help="frames to run (default: to the goal or the end of the scenario)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output folder, refused if not empty (default: a new runs/<scenario>-<timestamp>/, linked as runs/latest)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="allow a non-empty --out: the earlier run's outputs there are removed"
    )
    p.add_argument(
        "--record", type=Path, default=None, metavar="PATH.rrd", help="rerun recording (default OUT/recording.rrd)"
    )
    p.add_argument("--no-record", action="store_true", help="write no rerun recording")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed (default: the scenario's)")
    p.add_argument(
        "--camera-every",
        type=int,
        default=10,
        metavar="N",
        help="render the camera every N frames (default 10; 'full' renders every frame)",
    )
    p.add_argument(
        "--no-sensors",
        action="store_true",
        help="no LiDAR or camera: oracle modes on every box in range (fast; nothing to record but boxes)",
    )
    p.add_argument(
        "--fail-under",
        action="append",
        default=[],
        metavar="METRIC=VALUE",
        help="CI gate in the metric's direction, e.g. det.mAP=70 or nav.collisions=0 (repeatable). Metrics: "
        + metric_help().replace("%", "%%"),
    )
    p.add_argument(
        "--gate",
        action="append",
        default=[],
        metavar="'METRIC>=VALUE'",
        help="CI gate with an explicit comparator, e.g. 'lat.loop_fps>=10' or 'nav.collisions<=0' (repeatable)",
    )
    p.set_defaults(func=main)


def check_writable_dir(out: Path, flag: str) -> None:
    """Create ``out`` and check it takes a file, before any work: a file in its place, a read-only or full disk is a
    one-line error naming the folder (``ValueError``), not a traceback at the end of a run."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{flag} {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".simval-write-probe"
        probe.write_bytes(b"x" * 4096)
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{flag} {out}: cannot write there ({exc.strerror or exc})") from None


def run_scenario(
    scenario, frames: int | None, out: Path, seed: int | None = None, progress: bool = True, **options
) -> dict:
    """``run_and_report`` returning only the summary (``summary.json``)."""
    return run_and_report(scenario, frames, out, seed=seed, progress=progress, **options)[0]


def run_and_report(
    scenario,
    frames: int | None,
    out: Path,
    seed: int | None = None,
    progress: bool = True,
    perception: str = "oracle",
    record: Path | None = None,
    camera_every: int = 10,
    gates: tuple[str, ...] = (),
    sensors: bool = True,
    comparisons: tuple[str, ...] = (),
    planner: str | None = None,
):
    """Run the closed loop, write the report into ``out``; return (summary dict, RunScores, failed gate messages)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from perception.core.classes import CLASS_NAMES
    from perception.pipeline import PerceptionMode, PipelineConfig
    from simval.loop import ClosedLoop, LoopConfig
    from simval.report import check_gates, parse_comparison, parse_gate, score_run, write_report
    from simval.world.preview import plot_bev

    parsed = [parse_gate(g) for g in gates] + [parse_comparison(g) for g in comparisons]  # bad gates: before the run
    if frames is not None and frames <= 0:
        raise ValueError(f"--frames: must be > 0, got {frames}")
    if camera_every < 0:
        raise ValueError(f"--camera-every: must be >= 0, got {camera_every}")
    mode = PerceptionMode.parse(perception)
    if mode is PerceptionMode.FULL:
        camera_every = 1
    if mode is PerceptionMode.FULL and not sensors:
        raise ValueError("--no-sensors: perception mode 'full' needs the sensors")
    cfg = LoopConfig(perception=PipelineConfig(mode=mode), frames=frames, camera_every=camera_every, sensors=sensors)
    out = Path(out)
    check_writable_dir(out, "--out")
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} frames"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    from simval.planner import DEFAULT_PLANNER, load_planner

    planner_name = planner or DEFAULT_PLANNER
    driver = load_planner(planner) if planner else None  # a bad name is refused before the run
    t0 = time.perf_counter()
    with ClosedLoop(scenario, cfg, seed=seed, planner=driver) as loop:
        if progress:
            for note in loop.notes:
                print(f"note: {note}")
        recorder = None
        if record is not None:
            from simval.record import Recorder

            recorder = Recorder(record, loop.world)
        with Progress(*columns, disable=not progress, transient=False) as bar:
            task = bar.add_task(f"{scenario.name} ({mode.value})", total=loop.num_frames)
            while not loop.done:
                rec = loop.step()
                if recorder is not None:
                    recorder(rec, loop.last_frame)
                bar.advance(task)
            bar.update(task, total=len(loop.records))
        if recorder is not None:
            recorder.close()
        result = loop.result(time.perf_counter() - t0)
    scores = score_run(result)
    failed = check_gates(parsed, scores.flat())
    write_report(out, result, scores, failed)
    world = result.world
    plot_bev(world, out / "bev.png", title=f"{scenario.name}: closed loop ({mode.value}), t = {world.time:.1f} s")
    gx, gy = scenario.robot.goal
    to_goal = float(np.hypot(gx - world.robot.x, gy - world.robot.y))
    hist = world.robot_history
    nav = scores.navigation
    summary = {
        "scenario": scenario.name,
        "map": scenario.map,
        "seed": world.seed,
        "perception": mode.value,
        "planner": planner_name,
        "frames": len(result.records),
        "sim_time_s": round(world.time, 6),
        "wall_time_s": round(result.wall_s, 3),
        "real_time_factor": round(world.time / result.wall_s, 2) if result.wall_s > 0 else None,
        "agents": {name: int(sum(a.cls == k for a in world.agents)) for k, name in enumerate(CLASS_NAMES)},
        "collisions": [
            {"time": round(c.time, 3), "other": c.other, "robot_geom": c.robot_geom} for c in world.collisions
        ],
        "goal_reached": bool(result.reached_goal),
        "time_to_goal_s": result.goal_time,
        "distance_to_goal_m": round(to_goal, 3),
        "path_length_m": round(float(np.hypot(*np.diff(hist[:, 1:3], axis=0).T).sum()), 3),
        "min_clearance_m": None if not np.isfinite(nav["min_separation"]) else round(nav["min_separation"], 3),
        "state_hash": world.state_hash(),
        "recording": None if record is None else str(record),
        "gates_failed": failed,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary, scores, failed


def _print_tables(summary: dict, scores) -> None:
    from simval.bench.common import print_table

    s = summary
    rows = [
        ("scenario", f"{s['scenario']} ({s['map']}, seed {s['seed']}), perception {s['perception']}"),
        ("frames / sim time", f"{s['frames']} / {s['sim_time_s']:.1f} s"),
        ("wall time / real-time factor", f"{s['wall_time_s']:.2f} s / {s['real_time_factor']}x"),
        ("agents", ", ".join(f"{v} {k}" for k, v in s["agents"].items())),
        ("goal reached / distance left", f"{s['goal_reached']} / {s['distance_to_goal_m']:.2f} m"),
        ("collisions", str(len(s["collisions"]))),
    ]
    print_table("simval run", ("", "value"), rows)
    for title, d in (
        ("navigation", scores.navigation),
        ("detection (AP_R40 3D moderate, %)", scores.detection),
        ("tracking (3D IoU 0.25)", scores.tracking),
        ("prediction (matched tracks, m)", scores.prediction),
        ("latency (ms per frame)", scores.latency),
    ):
        print_table(title, ("metric", "value"), [(k, v) for k, v in d.items() if not isinstance(v, str)])
    if scores.navigation.get("deadlock_reason"):
        print(scores.navigation["deadlock_reason"])


def main(args) -> int:
    from simval.commands.run_outputs import (
        check_explicit_out,
        new_run_dir,
        point_latest,
        remove_if_empty,
        remove_stale_outputs,
    )
    from simval.world import load_scenario

    scenario = load_scenario(args.scenario)
    if args.out is not None:
        check_explicit_out(args.out, args.overwrite)
    out = args.out if args.out is not None else new_run_dir(scenario.name)
    record = None if args.no_record else (args.record or out / "recording.rrd")
    try:
        summary, scores, failed = run_and_report(
            scenario,
            args.frames,
            out,
            seed=args.seed,
            perception=args.perception,
            record=record,
            camera_every=args.camera_every,
            gates=tuple(args.fail_under),
            sensors=not args.no_sensors,
            comparisons=tuple(args.gate),
            planner=args.planner,
        )
    except BaseException:
        if args.out is None:
            remove_if_empty(out)  # a run refused before it started leaves no folder behind
        raise
    latest = point_latest(out) if args.out is None else None
    if args.overwrite and args.out is not None:
        for path in remove_stale_outputs(out, recorded_here=record == out / "recording.rrd"):
            print(f"removed {path} of the earlier run (this run recorded none there)")
    _print_tables(summary, scores)
    for note in json.loads((out / "report.json").read_text())["notes"]:
        if "UNTRAINED" in note or "no RTMCT" in note:
            print(f"note: {note}")  # repeated under the tables: it qualifies the scores above
    print(f"wrote report.md, report.json, figures, bev.png and summary.json in {out}")
    if latest is not None:
        print(f"{latest} points to {out}")
    if record is not None:
        print(f"wrote the rerun recording {record} (open it with: rerun {record})")
    for msg in failed:
        print(f"simval run: gate failed: {msg}")
    return 1 if failed else 0
