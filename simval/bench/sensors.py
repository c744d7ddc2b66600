"""``simval bench sensors``: LiDAR sweep, camera and whole-frame costs on the campus scene with 30 agents.

One core by default (the process is pinned to one CPU and llvmpipe to one thread). Every row is the median of
repeated runs; the per-ray loop runs the same sweep in the same process, for the speed-up ratio. CPU time (this
process, all threads) is shown beside wall time because the machines are shared.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import replace

NAME = "sensors"
HELP = "LiDAR sweep (snapshot / motion distortion / per-ray loop), camera RGB, visibility and whole-frame costs"

TARGETS_MS = {  # the targets, one core
    "lidar sweep, snapshot": 10.0,
    "lidar sweep, motion distortion": 15.0,
    "camera RGB 640x480": 40.0,
    "sensor frame (LiDAR + camera)": 1000.0 / 15.0,
}


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", default="default", help="scenario name or TOML path (default: default)")
    parser.add_argument("--agents", type=int, default=30, help="total agents: the first walking group is resized")
    parser.add_argument("--repeats", type=int, default=15, help="timed runs per row (median reported)")
    parser.add_argument("--loop-repeats", type=int, default=3, help="timed runs of the per-ray loop sweep")
    parser.add_argument("--cores", type=int, default=1, help="CPUs to pin the process to (0: no pinning)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-effects", action="store_true", help="skip the sensor-effect rows")


def _timed(fn, repeats: int, warmup: int = 1) -> dict:
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return {
        "median_ms": statistics.median(wall) * 1e3,
        "min_ms": min(wall) * 1e3,
        "max_ms": max(wall) * 1e3,
        "cpu_median_ms": statistics.median(cpu) * 1e3,
        "repeats": repeats,
    }


def _scenario(name: str, agents: int):
    from simval.world import load_scenario

    sc = load_scenario(name)
    extra = agents - sc.num_agents
    if extra != 0:
        groups = list(sc.agents)
        first = next((i for i, g in enumerate(groups) if g.count + extra > 0 and not g.positions), None)
        if first is None:
            raise ValueError(f"--agents {agents}: scenario {name!r} has no counted agent group to resize")
        groups[first] = replace(groups[first], count=groups[first].count + extra)
        sc = replace(sc, agents=tuple(groups))
    return sc


def pin_cores(cores: int) -> None:
    """Pin the process to its first ``cores`` CPUs and llvmpipe to as many threads (0: leave both alone)."""
    if cores > 0:
        cpus = sorted(os.sched_getaffinity(0))[:cores]
        os.sched_setaffinity(0, set(cpus))
        os.environ.setdefault("LP_NUM_THREADS", str(cores))  # llvmpipe threads, read when GL starts


def time_rows(world, rig, args) -> tuple[dict[str, dict], int]:
    """Every timed row on ``world`` with ``rig``, in table order, and the points of one more distorted sweep."""
    import numpy as np

    from simval.sensors.lidar import Lidar
    from simval.sensors.raycast import cast_rays, cast_rays_loop
    from simval.sensors.visibility import camera_visibility, camera_visibility_reference

    rows: dict[str, dict] = {}
    rng = np.random.default_rng(args.seed)
    site = rig.config.lidar_site
    pose = lambda: world.site_pose(site)  # noqa: E731
    lidar = rig.lidar
    snapshot = Lidar(replace(lidar.config, slices=1))

    rows["lidar sweep, snapshot, mj_multiRay"] = _timed(
        lambda: snapshot.sweep(rig.scene, pose, rng, cast=cast_rays), args.repeats
    )
    rows["lidar sweep, snapshot"] = _timed(lambda: snapshot.sweep(rig.scene, pose, rng, cast=rig.caster), args.repeats)
    rows["lidar sweep, snapshot, per-ray mj_ray loop"] = _timed(
        lambda: snapshot.sweep(rig.scene, pose, rng, cast=cast_rays_loop), args.loop_repeats, warmup=0
    )
    rows["world.step 0.1 s in 10 slices"] = _timed(
        lambda: [world.step(lidar.config.period / lidar.config.slices) for _ in range(lidar.config.slices)],
        args.repeats,
    )
    rows["lidar sweep, motion distortion"] = _timed(lambda: rig.sweep(world, rng), args.repeats)
    cam_pose = lambda: world.site_pose(rig.config.camera_site)  # noqa: E731
    rows["camera RGB 640x480"] = _timed(lambda: rig.camera.render_rgb(world.data, cam_pose(), rng), args.repeats)
    truth = world.truth()
    depth = rig.camera.scene_depth  # of the RGB render just timed (the world has not moved since)
    rows["camera visibility truth"] = _timed(
        lambda: camera_visibility(rig.camera, world.data, cam_pose(), world.geom_agent_ids, truth.track_ids, depth),
        args.repeats,
    )
    rows["camera visibility truth, segmentation reference"] = _timed(
        lambda: camera_visibility_reference(rig.camera, world.data, cam_pose(), world.geom_agent_ids, truth.track_ids),
        args.repeats,
    )
    rig.config = replace(rig.config, visibility=False)
    rows["sensor frame (LiDAR + camera)"] = _timed(lambda: rig.capture(world), args.repeats)
    rig.config = replace(rig.config, visibility=True)
    rows["sensor frame + visibility truth"] = _timed(lambda: rig.capture(world), args.repeats)
    return rows, len(rig.sweep(world, rng).points)


def effect_configs(base):
    """(name, SensorRigConfig) of the base rig with one sensor effect on at its default severity, then all of them:
    ``simval bench effects``' variants at their default severities (``docs/sensors.md``)."""
    from simval.bench.effects import default_variants, variants

    every = variants()
    out = [(f"{v.group}: {v.name}, {v.severity}", v.apply(base)) for v in default_variants(every)]
    return out + [(every[-1].name, every[-1].apply(base))]


def time_effects(scenario, base, args) -> dict[str, dict]:
    """Whole-frame capture (LiDAR + camera + visibility truth) with each effect on, beside the plain frame. Each row
    runs on a fresh world of the same seed, so every row captures the same sequence of world states (a capture
    advances the world by a sweep, and the cost depends on what is in view)."""
    from simval.sensors.rig import SensorRig
    from simval.world import World

    rows = {}
    for name, cfg in [("no effect", base), *effect_configs(base)]:
        world = World(scenario, seed=args.seed)
        world.step(0.5)
        with SensorRig(world, cfg) as rig:
            rows[f"frame + visibility, {name}"] = _timed(lambda rig=rig, world=world: rig.capture(world), args.repeats)
    return rows


def table_rows(rows: dict[str, dict]) -> list[list]:
    """Targets, speed-ups against the per-ray loop and rates added to each row (in place); the printed table."""
    loop = rows["lidar sweep, snapshot, per-ray mj_ray loop"]
    table = []
    for name, r in rows.items():
        target = TARGETS_MS.get(name)
        r["target_ms"] = target
        r["meets_target_wall"] = None if target is None else bool(r["median_ms"] <= target)
        r["meets_target_cpu"] = None if target is None else bool(r["cpu_median_ms"] <= target)
        snapshot_row = name.startswith("lidar sweep, snapshot")
        r["loop_over_this_wall"] = loop["median_ms"] / r["median_ms"] if snapshot_row else None
        r["loop_over_this_cpu"] = loop["cpu_median_ms"] / r["cpu_median_ms"] if snapshot_row else None
        r["per_s_wall"] = 1000.0 / r["median_ms"]
        r["per_s_cpu"] = 1000.0 / r["cpu_median_ms"]

        def ok(v):
            return "-" if v is None else ("ok" if v else "MISSED")

        table.append([
            name, r["median_ms"], r["cpu_median_ms"], r["min_ms"], r["per_s_wall"], r["per_s_cpu"],
            "-" if target is None else f"{target:.1f}", ok(r["meets_target_wall"]), ok(r["meets_target_cpu"]),
            "-" if not snapshot_row else f"{r['loop_over_this_wall']:.1f}x / {r['loop_over_this_cpu']:.1f}x",
        ])  # fmt: skip
    return table


def main(args) -> int:
    pin_cores(args.cores)
    from simval.bench.common import machine_info, print_table, write_json
    from simval.sensors.lidar import LidarConfig
    from simval.sensors.rig import SensorRig, SensorRigConfig
    from simval.world import World

    sc = _scenario(args.scenario, args.agents)
    world = World(sc, seed=args.seed)
    world.step(0.5)  # let the agents spread from their spawn state
    with SensorRig(world, SensorRigConfig(seed=args.seed)) as rig:
        rows, points = time_rows(world, rig, args)
    if not args.no_effects:
        rows |= time_effects(sc, SensorRigConfig(seed=args.seed), args)
    lidar = rig.lidar
    table = table_rows(rows)
    print_table(
        f"sensors: {sc.name} ({sc.map}), {sc.num_agents} agents, {world.model.ngeom} geoms, "
        f"{lidar.num_rays} rays/sweep, {points} points, cores={args.cores or 'all'}",
        ["row", "wall ms", "cpu ms", "wall min", "per s wall", "per s cpu", "target ms", "wall", "cpu",
         "loop/this wall/cpu"],
        table,
        width=160,
    )  # fmt: skip
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "scenario": sc.name,
            "map": sc.map,
            "agents": sc.num_agents,
            "geoms": int(world.model.ngeom),
            "rays_per_sweep": lidar.num_rays,
            "points_per_sweep": points,
            "slices": lidar.config.slices,
            "cores": args.cores,
            "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
            "rows": rows,
            "machine": machine_info(),
            "lidar": {"pattern": LidarConfig().pattern.name, "azimuth_step_deg": lidar.config.azimuth_step_deg},
        },
    )
    return 0
