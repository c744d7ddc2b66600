"""``simval train detector``: UniMT training on generated native sequences (a thin CLI over
``perception.detection.train``), validation mAP on a separate split, resumable checkpoints under ``--out``.

    simval train detector --config wheelchair_cpu --data data/detection/train --val data/detection/val --out runs/unimt
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

# --flag, type, meaning: each maps onto the TrainConfig field of the same name
TRAIN_FLAGS = (
    ("--steps", int, "optimiser steps"),
    ("--batch-size", int, "frames per step"),
    ("--lr", float, "base learning rate"),
    ("--peak-mult", float, "peak learning rate / base learning rate of the cyclic schedule"),
    ("--warmup", float, "fraction of the steps over which the learning rate rises to its peak"),
    ("--seed", int, "the one seed"),
    ("--threads", int, "torch threads"),
    ("--eval-every", int, "steps between validations"),
    ("--checkpoint-every", int, "steps between checkpoints"),
    ("--ema", float, "decay of the weights' moving average that is validated and shipped (0: none)"),
)


def add_parser(sub) -> None:
    parser = sub.add_parser(
        "train",
        help="train a model (detector)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    tsub = parser.add_subparsers(dest="model", metavar="MODEL")
    p = tsub.add_parser(
        "detector",
        help="train UniMT on native sequences",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", default="wheelchair_cpu", help="UniMT config name (wheelchair_cpu, wheelchair, tiny)")
    p.add_argument("--lidar-only", action="store_true", help="the LiDAR-only ablation of the config")
    p.add_argument("--no-l2i", action="store_true", help="ablation: without the MME's LiDAR-to-image branch")
    p.add_argument("--no-i2l", action="store_true", help="ablation: without the MME's image-to-LiDAR branch")
    p.add_argument(
        "--fusion",
        choices=("mda", "global", "bilinear"),
        default=None,
        help="ablation: the decoder's cross fusion (default the config's, MDA)",
    )
    p.add_argument("--single-scale", action="store_true", help="ablation: one image level in the decoder")
    p.add_argument(
        "--refine-references",
        action="store_true",
        help="each decoder layer samples around the previous layer's box centres (convergence aid, docs/detection.md)",
    )
    p.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        metavar="DIR",
        help="training sequences: runs of `simval generate`, or folders of runs",
    )
    p.add_argument("--val", type=Path, nargs="+", default=None, metavar="DIR", help="validation sequences")
    p.add_argument("--val-stride", type=int, default=2, metavar="K", help="validate on every K-th frame (default 2)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="checkpoints, logs and best.pt")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument(
        "--init-weights",
        type=Path,
        default=None,
        metavar="PT",
        help="warm start: a new run from these weights (same config), with a fresh optimiser and schedule",
    )
    p.add_argument(
        "--init-lidar",
        type=Path,
        default=None,
        metavar="PT",
        help="LiDAR-only warm-up: a fusion run starting from weights of its LiDAR-only variant (the image backbone "
        "and MME start fresh)",
    )
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    # training settings: None = the TrainConfig default (read in main, so that `simval --help` imports no torch)
    for flag, kind, what in TRAIN_FLAGS:
        p.add_argument(flag, type=kind, default=None, help=f"{what} (default: TrainConfig's)")
    p.add_argument("--no-grid-mask", action="store_true", help="train without GridMask")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (logs still written)")
    p.set_defaults(func=main)
    parser.set_defaults(func=lambda args: parser.print_help() or 0)


def variant_config(cfg, args: argparse.Namespace):
    """The config with the command line's ablation and convergence-aid flags applied -> (config, names of the
    changes, e.g. ["lidar_only", "refine"])."""
    from perception.detection.config import Fusion, ablation

    changes = []
    kw: dict = {}
    if args.no_l2i:
        kw["l2i"] = False
        changes.append("no_l2i")
    if args.no_i2l:
        kw["i2l"] = False
        changes.append("no_i2l")
    if args.fusion is not None and Fusion[args.fusion.upper()] is not cfg.decoder.fusion:
        kw["fusion"] = Fusion[args.fusion.upper()]
        changes.append(args.fusion)
    if args.single_scale:
        kw["multi_scale"] = False
        changes.append("single_scale")
    if args.lidar_only:
        kw["lidar_only"] = True
        changes.append("lidar_only")
    cfg = ablation(cfg, **kw)
    if args.refine_references:
        cfg = dataclasses.replace(cfg, decoder=dataclasses.replace(cfg.decoder, refine_references=True)).validate()
        changes.append("refine")
    return cfg, changes


def main(args: argparse.Namespace) -> int:
    import torch

    from perception.data.augment import GridMask
    from perception.data.detection import DetectionDataConfig, DetectionDataset
    from perception.detection.config import CONFIGS
    from perception.detection.detector import Detector
    from perception.detection.train import TrainConfig, train
    from simval.bench.common import cpu_model
    from simval.datasets.generate import software_versions
    from simval.detection_eval import make_evaluator, open_runs

    if args.config not in CONFIGS:
        raise ValueError(f"--config: unknown config {args.config!r} (known: {', '.join(CONFIGS)})")
    if args.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available")
    if args.val_stride < 1:
        raise ValueError(f"--val-stride: must be >= 1, got {args.val_stride}")
    cfg, variant = variant_config(CONFIGS[args.config](), args)
    given = {f[2:].replace("-", "_"): getattr(args, f[2:].replace("-", "_")) for f, _, _ in TRAIN_FLAGS}
    tcfg = TrainConfig(**{k: v for k, v in given.items() if v is not None}).validate()
    train_seqs = open_runs(args.data)
    val_seqs = open_runs(args.val) if args.val else []
    data_cfg = DetectionDataConfig(
        classes=tuple(int(c) for c in cfg.classes),
        grid_mask=None if args.no_grid_mask or not cfg.use_camera else GridMask(),
        with_images=cfg.use_camera,
    )
    train_set = DetectionDataset(train_seqs, data_cfg, seed=tcfg.seed)
    evaluate = make_evaluator(val_seqs, args.val_stride, cfg.classes, not cfg.use_camera) if val_seqs else None
    detector = Detector(cfg, seed=tcfg.seed, device=args.device)
    meta = {
        "config": cfg.name + "".join(f"+{v}" for v in variant),
        "data": [str(p) for p in args.data],
        "val": [str(p) for p in args.val or []],
        "train_frames": len(train_set),
        "train_sequences": len(train_seqs),
        "val_frames": sum(len(s) for s in val_seqs) // args.val_stride,
        "data_config": {
            "min_points": data_cfg.min_points,
            "min_visible": data_cfg.min_visible,
            "grid_mask": data_cfg.grid_mask is not None,
        },
        "hardware": {"cpu": cpu_model(), "device": args.device, "threads": tcfg.threads},
        "software": software_versions(),
    }
    if args.init_weights is not None and args.init_lidar is not None:
        raise ValueError("--init-weights and --init-lidar: give one of them")
    if args.init_lidar is not None:
        from perception.detection.checkpoint import read_weights
        from perception.detection.config import ablation

        if args.lidar_only:
            raise ValueError("--init-lidar: initialises a fusion run; drop --lidar-only")
        _, _, init_meta = read_weights(args.init_lidar, ablation(cfg, lidar_only=True))  # refused if not its variant
        meta["init_lidar"] = {
            "file": str(args.init_lidar),
            "step": init_meta.get("step"),
            "commit": init_meta.get("commit"),
        }
    if args.init_weights is not None:
        from perception.detection.checkpoint import read_weights

        _, _, init_meta = read_weights(args.init_weights, cfg)  # refused if made for another config
        meta["init_weights"] = {
            "file": str(args.init_weights),
            "step": init_meta.get("step"),
            "commit": init_meta.get("commit"),
        }
    print(
        f"train {meta['config']}: {len(train_set)} frames from {len(train_seqs)} sequences; "
        f"validation {meta['val_frames']} frames; {tcfg.steps} steps x {tcfg.batch_size} frames -> {args.out}"
    )
    result = train(
        detector,
        train_set,
        args.out,
        tcfg,
        evaluate,
        resume=args.resume,
        progress=not args.no_progress,
        meta=meta,
        init_weights=args.init_weights,
        init_lidar_weights=args.init_lidar,
    )
    (args.out / "summary.json").write_text(
        json.dumps({**meta, "train_config": dataclasses.asdict(tcfg), "result": result}, indent=2, default=float) + "\n"
    )
    print(
        f"done: {result['steps']} steps in {result['wall_s'] / 60:.1f} min; best {tcfg.select_metric} "
        f"{result['best']['value']:.2f} at step {result['best']['step']}; weights {args.out / 'best.pt'}"
    )
    return 0
