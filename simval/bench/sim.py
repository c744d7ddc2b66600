"""``simval bench sim``: behaviour + physics throughput of the world for 10, 50 and 200 agents on the campus map.

Each agent count is a mixed scene (70 % walking pedestrians, some in groups, 10 % standing, 10 % cyclists on the plaza
loop, 10 % cars on the road loop) with the wheelchair crossing the plaza. The world is stepped one sensor frame
(0.1 s) at a time; the table reports the median over repeats of the real-time factor (simulated seconds per second of
this thread's CPU time, i.e. on one core, and per wall second), physics substeps per CPU second and the cost per
simulated second, with its growth against the smallest scene ("cost x"). The reference stepping (kinematics and
collision detection of every agent at every substep, ``World(lazy_contacts=False)``, mode "ref") is measured in the
same run as the baseline ("vs ref": its cost over the lazy path's). RTF cpu: simulated seconds per CPU second.
"""

from __future__ import annotations

import statistics
import time

NAME = "sim"
HELP = "world stepping: steps/s and real-time factor for 10, 50, 200 agents (goal: 200 agents >= 50x real time)"
GOAL_RTF = 50.0  # at 200 agents, on one core


def add_arguments(p) -> None:
    p.add_argument("--agents", type=int, nargs="+", default=[10, 50, 200], help="agent counts (default 10 50 200)")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per timed run (default 10)")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per configuration (median reported)")
    p.add_argument("--no-reference", action="store_true", help="skip the reference-stepping baseline")


def crowd_scenario(n: int, seed: int = 0):
    """A campus scenario with ``n`` agents in the benchmark's class mix."""
    from simval.world import parse_scenario

    cyclists, cars, standing = round(0.1 * n), round(0.1 * n), round(0.1 * n)
    walkers = n - cyclists - cars - standing
    agents = [
        {
            "class": "pedestrian",
            "behaviour": "walk",
            "count": walkers,
            "group_size": 3,
            "spawn": {"center": [0.0, 0.0], "size": [54.0, 36.0]},
        },
        {
            "class": "pedestrian",
            "behaviour": "stand",
            "count": standing,
            "spawn": {"center": [0.0, 0.0], "size": [54.0, 36.0]},
        },
        {
            "class": "cyclist",
            "behaviour": "path",
            "count": cyclists,
            "path": [[-15.5, -16.0], [15.5, -16.0], [15.5, 17.0], [-15.5, 17.0]],
        },
        {
            "class": "car",
            "behaviour": "path",
            "count": cars,
            "path": [[-30.0, -23.6], [30.0, -23.6], [30.0, -26.0], [-30.0, -26.0]],
        },
    ]
    doc = {
        "map": "campus",
        "duration": 3600.0,
        "seed": seed,
        "name": f"bench_{n}",
        "robot": {"start": [-14.0, -12.0, 0.62], "goal": [14.0, 8.0], "command": [0.8, 0.05]},
        "agents": [a for a in agents if a["count"] > 0],
    }
    return parse_scenario(doc, source=f"bench sim ({n} agents)", name=f"bench_{n}")


def measure(n: int, seconds: float, repeats: int, lazy: bool) -> dict:
    from simval.world import World

    scenario = crowd_scenario(n)
    t0 = time.perf_counter()
    world = World(scenario, lazy_contacts=lazy)
    build = time.perf_counter() - t0
    frames = int(round(seconds * scenario.sensor_rate))
    world.step(1.0)  # warm-up
    cpu, wall, ticks = [], [], []
    for _ in range(repeats):
        tick0 = world._tick
        c0, w0 = time.thread_time(), time.perf_counter()
        for _ in range(frames):
            world.step(scenario.frame_period)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - w0)
        ticks.append(world._tick - tick0)
    sim_s = frames * scenario.frame_period
    cpu_s, wall_s = statistics.median(cpu), statistics.median(wall)
    return {
        "agents": len(world.agents),
        "lazy_contacts": lazy,
        "geoms": int(world.model.ngeom),
        "build_s": build,
        "sim_seconds": sim_s,
        "cpu_s_per_sim_s": cpu_s / sim_s,
        "wall_s_per_sim_s": wall_s / sim_s,
        "rtf_cpu": sim_s / cpu_s,
        "rtf_wall": sim_s / wall_s,
        "substeps_per_cpu_s": statistics.median(ticks) / cpu_s,
        "frames_per_cpu_s": frames / cpu_s,
        "cpu_samples_s": cpu,
        "collisions": len(world.collisions),
    }


def main(args) -> int:
    from simval.bench.common import machine_info, print_table, write_json

    if min(args.agents) < 0 or args.seconds <= 0 or args.repeats < 1:
        raise ValueError("--agents must be >= 0, --seconds > 0 and --repeats >= 1")
    results = []
    for n in args.agents:
        results.append(measure(n, args.seconds, args.repeats, lazy=True))
        if not args.no_reference:
            results.append(measure(n, args.seconds, args.repeats, lazy=False))
    base = {r["lazy_contacts"]: r["cpu_s_per_sim_s"] for r in results if r["agents"] == results[0]["agents"]}
    rows = []
    for r in results:
        lazy = r["lazy_contacts"]
        ref = next((q for q in results if q["agents"] == r["agents"] and not q["lazy_contacts"]), None)
        rows.append(
            (
                r["agents"],
                "lazy" if lazy else "ref",
                r["geoms"],
                r["rtf_cpu"],
                r["rtf_wall"],
                r["substeps_per_cpu_s"],
                1e3 * r["cpu_s_per_sim_s"],
                r["cpu_s_per_sim_s"] / base[lazy],
                ref["cpu_s_per_sim_s"] / r["cpu_s_per_sim_s"] if (ref and lazy) else 1.0,
            )
        )
    print_table(
        f"world stepping, {args.seconds:.0f} s simulated per run, median of {args.repeats} (campus, 0.1 s frames)",
        ("agents", "mode", "geoms", "RTF cpu", "RTF wall", "substeps/s", "ms/sim s", "cost x", "vs ref"),
        rows,
    )
    big = [r for r in results if r["lazy_contacts"] and r["agents"] >= 200]
    if big:
        ok = big[0]["rtf_cpu"] >= GOAL_RTF
        print(
            f"goal: {big[0]['agents']} agents >= {GOAL_RTF:.0f}x real time on one core: "
            f"{'met' if ok else 'NOT met'} ({big[0]['rtf_cpu']:.1f}x)"
        )
    write_json(args.json, {"benchmark": NAME, "machine": machine_info(), "goal_rtf_200": GOAL_RTF, "results": results})
    return 0
