"""``simval bench generate``: generation throughput (frames/s) with 1 and 2 workers, bytes per frame, and the
PNG-versus-JPEG measurement behind the native format's image encoding."""

from __future__ import annotations

import itertools
import tempfile
import time
from pathlib import Path

NAME = "generate"
HELP = "dataset generation: frames/s with 1 and 2 workers, bytes per frame, image encodings"


def add_arguments(p) -> None:
    p.add_argument("--suite", default="default", help="suite to generate (default: default)")
    p.add_argument("--sequences", type=int, default=2, help="sequences per run (default 2: one per worker)")
    # 100 frames per sequence as in the training set (docs/datasets.md): with 10, process start-up and world
    # building dominate and the figure says little about a generation run
    p.add_argument("--frames", type=int, default=100, help="frames per sequence (default 100)")
    p.add_argument("--repeats", type=int, default=2, help="timed runs per worker count (median reported)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to measure")


def _bytes_per_frame(root: Path, frames: int) -> dict:
    sizes: dict[str, int] = {}
    for f in root.rglob("*"):
        if f.is_file():
            key = f.parent.name if f.parent.name in ("lidar", "image_0") else "metadata"
            sizes[key] = sizes.get(key, 0) + f.stat().st_size
    return {k: v / frames for k, v in sorted(sizes.items())} | {"total": sum(sizes.values()) / frames}


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process (every thread: llvmpipe's render threads too) and of its waited-for
    children (spawned workers)."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _stages(suite: str, frames: int, repeats: int) -> tuple[list[list], list]:
    """Per-frame cost of each stage in one process (median over frames): the rig's parts, then writing; wall and CPU
    ms (CPU: every thread of the process, so a render on llvmpipe's threads can cost more CPU than wall time).

    Returns the table rows [stage, wall ms, CPU ms] and the rendered images (lossless, for the encoding table)."""
    import statistics

    import numpy as np

    from perception.core.types import Frame
    from simval.datasets.generate import RouteFollower
    from simval.datasets.suites import draw_sequence, load_suite
    from simval.io.native import SequenceWriter
    from simval.sensors.camera import make_calib
    from simval.sensors.rig import SensorRig
    from simval.world.world import World

    spec = draw_sequence(load_suite(suite), 0, 0, frames)
    world = World(spec.scenario_obj())
    follower = RouteFollower(spec.route, spec.robot_speed)
    cpu: dict[str, list[float]] = {}
    times: dict[str, list[float]] = {
        "lidar sweep (world advanced inside)": [],
        "camera RGB": [],
        "visibility truth": [],
        "write (jpeg)": [],
    }
    images = []
    with tempfile.TemporaryDirectory() as tmp, SensorRig(world, spec.rig_config()) as rig:
        writer = SequenceWriter(Path(tmp) / "s", image_format="jpeg")
        for i in range(frames * repeats):
            world.set_robot_command(*follower.command(world.robot.x, world.robot.y, world.robot.yaw))
            rng = np.random.default_rng([0, i])
            t0, c0 = time.perf_counter(), time.process_time()
            sweep = rig.sweep(world, rng)
            t1, c1 = time.perf_counter(), time.process_time()
            cam_pose = world.site_pose(rig.config.camera_site)
            image = rig.camera.render_rgb(world.data, cam_pose, rng)
            t2, c2 = time.perf_counter(), time.process_time()
            truth = world.truth(sweep.ref_pose)
            rig.fill_visibility(truth, sweep, world, cam_pose, rig.camera.scene_depth)
            t3, c3 = time.perf_counter(), time.process_time()
            frame = Frame(
                points=sweep.points,
                images=[image],
                cameras=[make_calib(rig.camera.config, sweep.ref_pose, cam_pose)],
                ego_pose=sweep.ref_pose,
                timestamp=world.time,
            )
            writer.add(frame, truth)
            t4, c4 = time.perf_counter(), time.process_time()
            walls, cpus = (t1 - t0, t2 - t1, t3 - t2, t4 - t3), (c1 - c0, c2 - c1, c3 - c2, c4 - c3)
            for key, dt, dc in zip(times, walls, cpus, strict=True):
                times[key].append(dt)
                cpu.setdefault(key, []).append(dc)
            if len(images) < 8:
                images.append(image)
    rows = [[k, statistics.median(v) * 1e3, statistics.median(cpu[k]) * 1e3] for k, v in times.items()]
    rows.append(["total", sum(r[1] for r in rows), sum(r[2] for r in rows)])
    return rows, images


def _encodings(images: list, repeats: int = 5) -> list[list]:
    """Encode and decode rendered images as PNG (levels 1, 3) and JPEG (q 90, 95): size, time and error."""
    import cv2
    import numpy as np

    rows = []
    for label, ext, params in (
        ("png level 1", ".png", [cv2.IMWRITE_PNG_COMPRESSION, 1]),
        ("png level 3", ".png", [cv2.IMWRITE_PNG_COMPRESSION, 3]),
        ("jpeg q90", ".jpg", [cv2.IMWRITE_JPEG_QUALITY, 90]),
        ("jpeg q95", ".jpg", [cv2.IMWRITE_JPEG_QUALITY, 95]),
    ):
        enc, dec, size, err = [], [], [], []
        for img in images:
            bgr = np.ascontiguousarray(img[:, :, ::-1])
            for _ in range(repeats):
                t0 = time.perf_counter()
                buf = cv2.imencode(ext, bgr, params)[1]
                t1 = time.perf_counter()
                back = cv2.imdecode(buf, cv2.IMREAD_COLOR)
                t2 = time.perf_counter()
                enc.append(t1 - t0)
                dec.append(t2 - t1)
            size.append(len(buf))
            err.append(float(np.abs(back.astype(np.int16) - bgr).mean()))
        rows.append(
            [
                label,
                float(np.median(size)) / 1e3,
                float(np.median(enc)) * 1e3,
                float(np.median(dec)) * 1e3,
                float(np.mean(err)),
            ]
        )
    return rows


def main(args) -> int:
    import statistics

    from simval.bench.common import machine_info, print_table, write_json
    from simval.datasets.generate import GenerateConfig, generate

    frames_total = args.sequences * args.frames
    counter = itertools.count()
    results = []
    with tempfile.TemporaryDirectory(prefix="simval_bench_generate_") as tmp:
        tmp = Path(tmp)
        last = None
        for workers in args.workers:
            samples, cpu_samples = [], []
            for _ in range(args.repeats):
                out = tmp / f"run{next(counter)}"
                cfg = GenerateConfig(args.suite, out, sequences=args.sequences, frames=args.frames, workers=workers)
                t0, c0 = time.perf_counter(), _cpu_s()
                generate(cfg, progress=False)
                samples.append(time.perf_counter() - t0)
                cpu_samples.append(_cpu_s() - c0)
                last = out
            med = statistics.median(samples)
            results.append(
                {
                    "workers": workers,
                    "median_s": med,
                    "min_s": min(samples),
                    "max_s": max(samples),
                    "frames": frames_total,
                    "frames_per_s": frames_total / med,
                    "cpu_ms_per_frame": statistics.median(cpu_samples) / frames_total * 1e3,
                }
            )
        sizes = _bytes_per_frame(last, frames_total)
    stages, images = _stages(args.suite, args.frames, 1)
    enc = _encodings(images)
    base = results[0]["frames_per_s"]
    print_table(
        f"generate {args.suite}: {args.sequences} sequences x {args.frames} frames, median of {args.repeats} "
        "(process start, world build and writing included)",
        ["workers", "median s", "frames/s", f"speed-up vs {results[0]['workers']}", "CPU ms/frame"],
        [
            [r["workers"], r["median_s"], r["frames_per_s"], r["frames_per_s"] / base, r["cpu_ms_per_frame"]]
            for r in results
        ],
    )
    print_table("bytes per frame (kB)", ["part", "kB"], [[k, v / 1e3] for k, v in sizes.items()])
    print_table(
        f"per-frame stages in one process (median of {args.frames} frames)", ["stage", "wall ms", "CPU ms"], stages
    )
    print_table(
        "image encodings of rendered frames (640x480 RGB, lossless originals, OpenCV)",
        ["encoding", "kB", "encode ms", "decode ms", "mean abs error"],
        enc,
    )
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "suite": args.suite,
            "sequences": args.sequences,
            "frames_per_sequence": args.frames,
            "repeats": args.repeats,
            "runs": results,
            "bytes_per_frame": sizes,
            "stages_ms": {r[0]: r[1] for r in stages},
            "stages_cpu_ms": {r[0]: r[2] for r in stages},
            "image_encodings": [
                dict(zip(["encoding", "kB", "encode_ms", "decode_ms", "mean_abs_error"], r, strict=True)) for r in enc
            ],
            "goal_frames_per_s_2_workers": 15.0,
            "machine": machine_info(),
        },
    )
    return 0
