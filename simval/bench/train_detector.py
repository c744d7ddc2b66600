"""``simval bench train-detector``: UniMT training speed, forward + backward + AdamW frames/s per batch size and
thread count, and where a step's time goes (per stage forward, Hungarian matching, losses, backward, optimiser).

Each (config, threads) runs in a fresh spawned process on synthetic 16-beam frames with painted images (6 agents,
all classes), the same kind of input the training sees. Medians of ``--repeats`` steps after ``--warmup`` steps.
Stage times are wall times of the stage's forward with gradients on; ``backward`` is the whole backward pass.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp

NAME = "train-detector"
HELP = "UniMT training: frames/s per batch size and thread count, time per stage (forward, matching, loss, backward)"
STAGES = ("vfe", "sparse", "image", "mme", "bev", "decoder")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--configs", nargs="+", default=["wheelchair_cpu"], help="settings from CONFIGS")
    parser.add_argument("--lidar-only", action="store_true", help="also measure the LiDAR-only ablation")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)


def _measure(
    name: str, lidar_only: bool, batch_sizes: list[int], threads: int, repeats: int, warmup: int, seed: int
) -> list[dict]:
    import statistics
    import time
    from collections import defaultdict

    import numpy as np
    import torch

    import perception.detection.detector as detector_mod
    from perception.core.classes import ObjectClass
    from perception.data.detection import DetectionBatch
    from perception.detection.config import CONFIGS, ablation
    from perception.detection.detector import Detector
    from perception.detection.synthetic import synthetic_frame
    from perception.detection.train import TrainConfig, make_optimizer, train_step

    torch.set_num_threads(threads)
    cfg = ablation(CONFIGS[name](), lidar_only=lidar_only)
    rng = np.random.default_rng(seed)
    r = cfg.voxel.point_range
    classes = (ObjectClass.PEDESTRIAN, ObjectClass.CYCLIST) + ((ObjectClass.CAR,) if r[3] - max(r[0], 2.0) > 10 else ())
    pairs = [
        synthetic_frame(
            rng,
            cfg.voxel.point_range,
            num_agents=6,
            image_hw=(480, 640),
            num_cameras=cfg.image.num_cameras,
            classes=classes,
        )
        for _ in range(max(batch_sizes))
    ]
    det = Detector(cfg, seed=seed)
    tcfg = TrainConfig(steps=10**6, batch_size=1, lr=1e-5)
    opt = make_optimizer(det.model, tcfg)
    gen = torch.Generator().manual_seed(seed)
    spent: dict[str, float] = defaultdict(float)

    def timer(key, fn):
        def wrapped(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            spent[key] += time.perf_counter() - t0
            return out

        return wrapped

    m = det.model
    for s in STAGES:
        mod = getattr(m, s, None)
        if mod is not None:
            mod.forward = timer(s, mod.forward)
    detector_mod.hungarian_match = timer("matching", detector_mod.hungarian_match)
    detector_mod.detection_losses = timer("loss", detector_mod.detection_losses)
    loss_backward = torch.Tensor.backward
    opt_step = opt.step
    opt.step = timer("optimizer", opt_step)
    out = []
    try:
        torch.Tensor.backward = timer("backward", loss_backward)
        for bs in batch_sizes:
            batch = DetectionBatch.from_truths([p[0] for p in pairs[:bs]], [p[1] for p in pairs[:bs]])
            totals, parts = [], []
            for i in range(warmup + repeats):
                spent.clear()
                t0 = time.perf_counter()
                train_step(det, opt, batch, tcfg, 100, gen)
                if i >= warmup:
                    totals.append(time.perf_counter() - t0)
                    parts.append(dict(spent))
            med = statistics.median(totals)
            stage_ms = {
                k: 1e3 * statistics.median([p.get(k, 0.0) for p in parts])
                for k in (*STAGES, "matching", "loss", "backward", "optimizer")
            }
            out.append(
                {
                    "config": cfg.name + ("+lidar_only" if lidar_only else ""),
                    "threads": threads,
                    "batch_size": bs,
                    "step_ms": 1e3 * med,
                    "frames_per_s": bs / med,
                    "stages_ms": stage_ms,
                }
            )
    finally:
        torch.Tensor.backward = loss_backward
    return out


def main(args: argparse.Namespace) -> int:
    from perception.detection.config import CONFIGS
    from simval.bench.common import machine_info, print_table, write_json

    unknown = [c for c in args.configs if c not in CONFIGS]
    if unknown:
        raise SystemExit(f"unknown config(s) {unknown}; choose from {sorted(CONFIGS)}")
    ctx = mp.get_context("spawn")
    results = []
    for name in args.configs:
        for lidar_only in (False, True) if args.lidar_only else (False,):
            for threads in args.threads:
                with ctx.Pool(1) as pool:
                    results += pool.apply(
                        _measure, (name, lidar_only, args.batch_sizes, threads, args.repeats, args.warmup, args.seed)
                    )
    base = results[0]["frames_per_s"]
    cols = ["config", "threads", "batch", "step ms", "frames/s", "x first row"]
    rows = [
        [
            r["config"],
            r["threads"],
            r["batch_size"],
            round(r["step_ms"], 1),
            round(r["frames_per_s"], 2),
            round(r["frames_per_s"] / base, 2),
        ]
        for r in results
    ]
    print_table("UniMT training step (forward + backward + AdamW), medians", cols, rows, width=140)
    keys = list(results[0]["stages_ms"])
    print_table(
        "time per stage, ms per step (medians)",
        ["config / threads / batch"] + keys,
        [
            [f"{r['config']} x{r['threads']} b{r['batch_size']}"] + [round(r["stages_ms"][k], 1) for k in keys]
            for r in results
        ],
        width=160,
    )
    write_json(args.json, {"machine": machine_info(), "results": results})
    return 0
