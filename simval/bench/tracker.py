"""``simval bench tracker``: milliseconds per frame of the batched tracker against the per-object reference.

A synthetic scene of N agents (pedestrians, cars, cyclists in equal shares, on straight lines at class speeds, box
noise, 5 % missed detections, a quarter of them low-score) is tracked for ``--frames`` frames. After ``--warmup``
frames (tracks established) every ``update`` is timed; the table shows the median per frame. Both trackers see the
same frames in the same run and their outputs are compared (same ids). The batched tracker runs on one CPU thread,
and on CUDA too when a device is present. Wall time and the thread's CPU time are both reported: on a shared,
loaded machine wall time includes the waits for a core, CPU time is what the update costs one core.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

NAME = "tracker"
HELP = "SimpleTrack ms per frame for 10-200 objects: batched (CPU, CUDA) vs the per-object reference"

SIZES = np.array([[0.8, 0.6, 1.7], [4.5, 1.8, 1.5], [1.8, 0.6, 1.7]])  # (l, w, h) m per class (Ped, Car, Cyc)
SPEEDS = np.array([1.4, 8.0, 4.0])  # m/s per class


def add_arguments(parser) -> None:
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100, 200], help="objects per frame")
    parser.add_argument("--frames", type=int, default=40, help="timed frames of the batched tracker (default 40)")
    parser.add_argument("--ref-frames", type=int, default=5, help="timed frames of the reference (default 5)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed frames first (default 5)")
    parser.add_argument("--seed", type=int, default=0)


def synthetic_frames(n: int, frames: int, seed: int):
    """[(Detections in the ego frame, ego_pose, timestamp)] for n agents; the ego drives forward at 2 m/s."""
    from perception.core.boxes import pose_matrix, transform_boxes
    from perception.core.types import Detections

    rng = np.random.default_rng(seed)
    labels = np.arange(n) % 3
    half = 10.0 * np.sqrt(n)  # m: the area grows with n, about 400 m^2 per agent
    pos = rng.uniform(-half, half, (n, 2))
    heading = rng.uniform(-np.pi, np.pi, n)
    vel = SPEEDS[labels, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
    size = SIZES[labels] * rng.uniform(0.9, 1.1, (n, 3))
    out = []
    for f in range(frames):
        t = 0.1 * f
        seen = rng.uniform(size=n) > 0.05
        centre = pos + vel * t + rng.normal(0, 0.1, (n, 2))
        world = np.c_[centre, rng.normal(0, 0.05, n), size, heading + rng.normal(0, 0.05, n)][seen]
        scores = np.where(rng.uniform(size=n) < 0.25, rng.uniform(0.1, 0.5, n), rng.uniform(0.5, 1.0, n))[seen]
        ego = pose_matrix(2.0 * t, 0.0, 0.0, 0.0)
        dets = Detections(transform_boxes(world, np.linalg.inv(ego)), scores, labels[seen].astype(np.int64))
        out.append((dets, ego, t))
    return out


def time_updates(tracker, frames, warmup: int, timed: int, sync=None) -> tuple[float, float, list]:
    """Median wall and CPU (this thread) seconds per update over ``timed`` frames after ``warmup`` untimed ones,
    and the outputs. CPU time is what one core spends, whatever else the machine runs; wall time includes waiting."""
    outputs, wall, cpu = [], [], []
    for k, (dets, pose, t) in enumerate(frames[: warmup + timed]):
        t0, c0 = time.perf_counter(), time.thread_time()
        outputs.append(tracker.update(dets, pose, t))
        if sync is not None:
            sync()
        if k >= warmup:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
    return statistics.median(wall), statistics.median(cpu), outputs


def main(args) -> int:
    import torch

    from perception.tracking import ReferenceTracker, Tracker, paper_diou_config
    from simval.bench.common import machine_info, print_table, write_json

    torch.set_num_threads(1)
    cfg = paper_diou_config()
    cuda = torch.cuda.is_available()
    rows, results = [], []
    for n in args.sizes:
        frames = synthetic_frames(n, args.warmup + max(args.frames, args.ref_frames), args.seed)
        fast_s, fast_cpu, fast_out = time_updates(Tracker(cfg), frames, args.warmup, args.frames)
        ref_s, ref_cpu, ref_out = time_updates(ReferenceTracker(cfg), frames, args.warmup, args.ref_frames)
        same = all(
            np.array_equal(a.track_ids, b.track_ids) and np.allclose(a.boxes, b.boxes, atol=1e-5)
            for a, b in zip(fast_out, ref_out, strict=False)
        )
        entry = {
            "objects": n,
            "batched_cpu_ms": fast_s * 1e3,
            "batched_cpu_thread_ms": fast_cpu * 1e3,
            "reference_ms": ref_s * 1e3,
            "reference_thread_ms": ref_cpu * 1e3,
            "speedup": ref_s / fast_s,
            "speedup_thread_time": ref_cpu / fast_cpu,
            "same_output": same,
            "tracks_reported": float(np.mean([len(o) for o in fast_out[args.warmup :]])),
        }
        if cuda:
            gpu_s, _, _ = time_updates(
                Tracker(cfg, device="cuda", dtype=torch.float32),
                frames,
                args.warmup,
                args.frames,
                torch.cuda.synchronize,
            )
            entry["batched_cuda_ms"] = gpu_s * 1e3
        results.append(entry)
        rows.append(
            (n, fast_s * 1e3, fast_cpu * 1e3, ref_s * 1e3, ref_cpu * 1e3, ref_cpu / fast_cpu, "yes" if same else "NO")
            + ((entry["batched_cuda_ms"],) if cuda else ())
        )
    print_table(
        "SimpleTrack update, median ms per frame (CPU: 1 thread; wall and thread CPU time)",
        ["objects", "batched wall", "batched cpu", "reference wall", "reference cpu", "speed-up (cpu)", "same ids"]
        + (["CUDA fp32 wall"] if cuda else []),
        rows,
    )
    write_json(args.json, {"config": cfg.name, "results": results, "machine": machine_info()})
    return 0 if all(r["same_output"] for r in results) else 1
