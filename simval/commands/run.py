"""``simval run [SCENARIO]``: the simulator on a scenario with ground-truth perception, a progress bar, a summary
table and a preview (BEV plot PNG and a JSON summary) in ``--out`` (default ``runs/latest``).

The wheelchair drives to the scenario's goal with ``goal_command``: steer towards the goal, slow down for anything
whose ground-truth box is close ahead, stop at the goal.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

DEFAULT_SCENARIO = "default"
DEFAULT_OUT = Path("runs/latest")
GOAL_TOLERANCE = 0.5  # m
CRUISE_SPEED = 1.0  # m/s
SLOW_DISTANCE = (1.0, 3.0)  # m: stop at the first, full speed beyond the second (gap ahead to a box)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run the simulator on a scenario (ground-truth perception) and write a preview",
        description="Simulate a scenario with ground-truth perception: the wheelchair drives to its goal, slowing for "
        "what is ahead. Prints a summary table and writes bev.png and summary.json to --out.",
    )
    p.add_argument(
        "scenario", nargs="?", default=DEFAULT_SCENARIO, help="scenario name or TOML path (default: default)"
    )
    p.add_argument("--frames", type=int, default=None, metavar="N", help="frames to run (default: the whole scenario)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR", help="output folder (default runs/latest)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed (default: the scenario's)")
    p.set_defaults(func=main)


def goal_command(world, truth) -> tuple[float, float]:
    """(v, omega) towards the scenario goal from ground truth: heading error -> omega, boxes ahead -> slower."""
    pose = world.robot_pose()
    x, y, yaw = pose[0, 3], pose[1, 3], math.atan2(pose[1, 0], pose[0, 0])
    gx, gy = world.scenario.robot.goal
    dist = math.hypot(gx - x, gy - y)
    if dist < GOAL_TOLERANCE:
        return 0.0, 0.0
    err = (math.atan2(gy - y, gx - x) - yaw + math.pi) % (2 * math.pi) - math.pi
    omega = 1.5 * err
    v = min(CRUISE_SPEED, 0.6 * dist) * max(0.0, math.cos(err))
    if len(truth):  # the ego frame has x forward: boxes in a corridor ahead slow the chair down
        b = truth.boxes
        ahead = (b[:, 0] > 0) & (np.abs(b[:, 1]) < 0.5 * world.wheelchair.width + 0.5 * b[:, 4] + 0.4)
        if ahead.any():
            gap = float((b[ahead, 0] - 0.5 * np.maximum(b[ahead, 3], b[ahead, 4])).min())
            lo, hi = SLOW_DISTANCE
            v *= min(max((gap - lo) / (hi - lo), 0.0), 1.0)
    return v, omega


def run_scenario(scenario, frames: int | None, out: Path, seed: int | None = None, progress: bool = True) -> dict:
    """Simulate ``frames`` frames (default: the scenario's duration) with ground-truth perception; write the
    preview to ``out``; return the summary."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from perception.core.classes import CLASS_NAMES
    from simval.world import Simulation
    from simval.world.preview import plot_bev

    n = scenario.num_frames if frames is None else frames
    if n <= 0:
        raise ValueError(f"--frames: must be > 0, got {n}")
    sim = Simulation(scenario, seed=seed)
    world = sim.world
    truth = world.truth()
    min_gap = math.inf
    t0 = time.perf_counter()
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} frames"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task(f"simulating {scenario.name}", total=n)
        for _ in range(n):
            _, truth = sim.step(goal_command(world, truth))
            if len(truth):
                centre = np.hypot(truth.boxes[:, 0], truth.boxes[:, 1]) - 0.5 * np.hypot(
                    truth.boxes[:, 3], truth.boxes[:, 4]
                )
                min_gap = min(min_gap, float(centre.min()))
            bar.advance(task)
    wall = time.perf_counter() - t0
    pose = world.robot_pose()
    gx, gy = scenario.robot.goal
    to_goal = math.hypot(gx - pose[0, 3], gy - pose[1, 3])
    counts = {name: int(np.sum(truth.labels == k)) for k, name in enumerate(CLASS_NAMES)}
    hist = world.robot_history
    summary = {
        "scenario": scenario.name,
        "map": scenario.map,
        "seed": world.seed,
        "frames": n,
        "sim_time_s": round(world.time, 6),
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(world.time / wall, 2) if wall > 0 else None,
        "agents": counts,
        "collisions": [
            {"time": round(c.time, 3), "other": c.other, "robot_geom": c.robot_geom} for c in world.collisions
        ],
        "goal_reached": to_goal < GOAL_TOLERANCE,
        "distance_to_goal_m": round(to_goal, 3),
        "path_length_m": round(float(np.hypot(*np.diff(hist[:, 1:3], axis=0).T).sum()), 3),
        "min_clearance_m": round(min_gap, 3) if math.isfinite(min_gap) else None,
        "state_hash": world.state_hash(),
    }
    out.mkdir(parents=True, exist_ok=True)
    plot_bev(world, out / "bev.png", title=f"{scenario.name}: ground-truth run, t = {world.time:.1f} s")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def main(args) -> int:
    from simval.bench.common import print_table
    from simval.world import load_scenario

    scenario = load_scenario(args.scenario)
    s = run_scenario(scenario, args.frames, args.out, seed=args.seed)
    rows = [
        ("scenario", f"{s['scenario']} ({s['map']}, seed {s['seed']})"),
        ("frames / sim time", f"{s['frames']} / {s['sim_time_s']:.1f} s"),
        ("wall time / real-time factor", f"{s['wall_time_s']:.2f} s / {s['real_time_factor']}x"),
        ("agents", ", ".join(f"{v} {k}" for k, v in s["agents"].items())),
        ("goal reached / distance left", f"{s['goal_reached']} / {s['distance_to_goal_m']:.2f} m"),
        ("path length", f"{s['path_length_m']:.2f} m"),
        ("min clearance (box surface, approx.)", f"{s['min_clearance_m']} m"),
        ("collisions", str(len(s["collisions"]))),
    ]
    print_table("simval run (ground-truth perception)", ("", "value"), rows)
    print(f"wrote {args.out / 'bev.png'} and {args.out / 'summary.json'}")
    return 0
