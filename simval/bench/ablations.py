"""``simval bench ablations``: the paper's ablation tables re-run in simulation.

Each variant of UniMT (the full model, without the LiDAR-to-image or image-to-LiDAR branch of the MME or both,
global attention or bilinear sampling instead of MDA, one image level instead of three, LiDAR only) is trained by
``simval train detector`` with the same budget, data and seeds, and scored on the same held-out split. The table
gives BEV / 3-D AP_R40 per class and the mAPs, the mean and spread over training seeds, and a paired bootstrap over
test frames of each variant's BEV mAP minus the full model's (same frames drawn for both, seeds averaged).

Resumable: a run whose ``summary.json`` reports the budget is not retrained, an interrupted one resumes from its
checkpoint, and detections are cached beside each ``best.pt``.

    simval bench ablations --budget 6000 --seeds 2 --out runs/ablations --json out/ablations.json
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

NAME = "ablations"
HELP = "train the paper's ablation variants with one budget and score them on a held-out split (seed spread, bootstrap)"


def nan_mean(values) -> float:
    """Mean over seeds of the finite values; NaN (a class absent from the split) when there are none."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


@dataclass(frozen=True)
class Variant:
    name: str
    flags: tuple[str, ...]  # the `simval train detector` flags that make it
    claim: str  # the paper's claim this variant tests


VARIANTS: tuple[Variant, ...] = (
    Variant("full", (), "the full model"),
    Variant("no_l2i", ("--no-l2i",), "L2I adds on top of I2L"),
    Variant("no_i2l", ("--no-i2l",), "I2L helps"),
    Variant("no_mme", ("--no-l2i", "--no-i2l"), "the MME helps"),
    Variant("global", ("--fusion", "global"), "MDA beats global attention"),
    Variant("bilinear", ("--fusion", "bilinear"), "MDA beats bilinear sampling"),
    Variant("single_scale", ("--single-scale",), "multi-scale image features help"),
    Variant("lidar_only", ("--lidar-only",), "fusion beats LiDAR only"),
)
BY_NAME = {v.name: v for v in VARIANTS}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--budget", type=int, default=6000, metavar="STEPS", help="training steps per run")
    parser.add_argument("--seeds", type=int, default=2, metavar="N", help="training seeds per variant (0..N-1)")
    parser.add_argument(
        "--variants", nargs="+", choices=list(BY_NAME), default=list(BY_NAME), help="variants (default all)"
    )
    parser.add_argument("--config", default="wheelchair_cpu", help="UniMT config (default wheelchair_cpu)")
    parser.add_argument("--refine-references", action="store_true", help="train every variant with it")
    parser.add_argument("--data", type=Path, default=Path("data/detection/train"), metavar="DIR")
    parser.add_argument("--val", type=Path, default=Path("data/detection/val"), metavar="DIR")
    parser.add_argument("--test", type=Path, default=Path("data/detection/test"), metavar="DIR")
    parser.add_argument("--stride", type=int, default=1, metavar="K", help="score every K-th test frame")
    parser.add_argument("--out", type=Path, default=Path("runs/ablations"), metavar="DIR", help="one run per folder")
    parser.add_argument("--bootstrap", type=int, default=200, metavar="N", help="paired bootstrap draws (0: none)")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG", help="write the table as a chart")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--eval-every", type=int, default=1000, metavar="STEPS")
    parser.add_argument("--no-progress", action="store_true")


def run_dir(out: Path, variant: Variant, seed: int) -> Path:
    return out / f"{variant.name}_s{seed}"


def finished(run: Path, budget: int) -> bool:
    """The run in ``run`` trained ``budget`` steps to the end (its summary says so)."""
    path = run / "summary.json"
    if not path.is_file():
        return False
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    return summary.get("result", {}).get("steps") == budget and (run / "best.pt").is_file()


def train_command(args: argparse.Namespace, variant: Variant, seed: int) -> list[str]:
    """The `simval train detector` arguments of one run (what a user would type to reproduce it)."""
    run = run_dir(args.out, variant, seed)
    cmd = ["train", "detector", "--config", args.config, *variant.flags]
    if args.refine_references:
        cmd.append("--refine-references")
    cmd += ["--data", str(args.data), "--val", str(args.val), "--out", str(run), "--steps", str(args.budget)]
    cmd += ["--seed", str(seed), "--threads", str(args.threads), "--eval-every", str(args.eval_every)]
    if (run / "checkpoint.pt").is_file():
        cmd.append("--resume")
    if args.no_progress:
        cmd.append("--no-progress")
    return cmd


def run_train_command(cmd: list[str]) -> int:
    """``simval train ...`` (``cmd`` without the program name) in this process; returns its exit status."""
    from simval.commands import train

    parser = argparse.ArgumentParser(prog="simval")
    train.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(cmd)
    return int(args.func(args) or 0)


def ensure_trained(args: argparse.Namespace, variant: Variant, seed: int) -> Path:
    """Train (or resume) one run unless it is finished; returns its folder."""
    run = run_dir(args.out, variant, seed)
    if finished(run, args.budget):
        return run
    cmd = train_command(args, variant, seed)
    print("simval " + " ".join(cmd))
    code = run_train_command(cmd)
    if code != 0 or not finished(run, args.budget):
        raise RuntimeError(f"{run}: training did not finish (exit {code}); rerun the same command to resume")
    return run


def bootstrap_difference(truths, dets_a: list, dets_b: list, classes, draws: int, seed: int = 0) -> dict:
    """BEV mAP of ``dets_a`` minus ``dets_b`` (each a list over seeds of per-frame detections, averaged over seeds)
    over ``draws`` resamplings of the frames with replacement, the same frames for both -> percentiles 5 / 50 / 95."""
    from simval.detection_eval import score, summary

    rng = np.random.default_rng(seed)
    n = len(truths)

    def mean_map(dets_sets, idx) -> float:
        t = [truths[i] for i in idx]
        return float(
            np.nanmean([summary(score(t, [d[i] for i in idx], classes), classes)["bev_map"] for d in dets_sets])
        )

    diffs = []
    for _ in range(draws):
        idx = rng.integers(0, n, n)
        diffs.append(mean_map(dets_a, idx) - mean_map(dets_b, idx))
    d = np.asarray(diffs)
    p05, p50, p95 = np.percentile(d, [5, 50, 95])
    return {
        "draws": draws,
        "p05": float(p05),
        "median": float(p50),
        "p95": float(p95),
        "share_below_zero": float(np.mean(d < 0)),
    }


def _plot(table: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(table)
    fig, ax = plt.subplots(figsize=(1.1 * len(names) + 2, 3.6))
    for k, name in enumerate(names):
        maps = table[name]["bev_map_per_seed"]
        ax.bar(k, np.mean(maps), color="#8fb3d9", width=0.6)
        ax.plot([k] * len(maps), maps, "o", color="#1f3f66", ms=4)
        boot = table[name].get("bootstrap_vs_full")
        if boot:
            full = table["full"]["bev_map_mean"] if "full" in table else 0.0
            ax.plot([k, k], [full + boot["p05"], full + boot["p95"]], color="#c0392b", lw=2)
    ax.set_xticks(range(len(names)), names, rotation=20)
    ax.set_ylabel("test BEV mAP_R40, %")
    ax.set_title("UniMT ablations: bars = seed mean, dots = seeds, red = full + 90 % bootstrap of the difference")
    ax.title.set_fontsize(8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    import torch

    from perception.core.classes import CLASS_NAMES
    from simval.bench.common import machine_info, print_table, write_json
    from simval.detection_eval import EvalFrames, cached_detections, open_runs, score, summary

    if args.budget < 1 or args.seeds < 1 or args.stride < 1 or args.bootstrap < 0:
        raise ValueError(
            f"--budget {args.budget}, --seeds {args.seeds}, --stride {args.stride} must be >= 1 and --bootstrap "
            f"{args.bootstrap} >= 0"
        )
    torch.set_num_threads(args.threads)
    variants = [BY_NAME[n] for n in args.variants]
    runs = {v.name: [ensure_trained(args, v, s) for s in range(args.seeds)] for v in variants}
    frames = EvalFrames(open_runs(args.test), args.stride)
    dets: dict[str, list] = {}
    truths = classes = None
    table: dict[str, dict] = {}
    for v in variants:
        dets[v.name] = []
        per_seed = []
        for run in runs[v.name]:
            truths, d, cfg, meta = cached_detections(run / "best.pt", frames)
            classes = classes or cfg.classes
            dets[v.name].append(d)
            per_seed.append(summary(score(truths, d, classes), classes) | {"best_step": meta.get("step")})
        keys = [k for k in per_seed[0] if k.endswith("_ap") or k.endswith("map")]
        table[v.name] = {
            "claim": v.claim,
            "runs": [str(r) for r in runs[v.name]],
            "per_seed": per_seed,
            "mean": {k: nan_mean([s[k] for s in per_seed]) for k in keys},
            "bev_map_per_seed": [s["bev_map"] for s in per_seed],
            "bev_map_mean": float(np.mean([s["bev_map"] for s in per_seed])),
            "bev_map_range": float(np.ptp([s["bev_map"] for s in per_seed])),
        }
    if "full" in dets and args.bootstrap > 0:
        for v in variants:
            if v.name != "full":
                table[v.name]["bootstrap_vs_full"] = bootstrap_difference(
                    truths, dets[v.name], dets["full"], classes, args.bootstrap
                )
    names = [CLASS_NAMES[int(c)] for c in classes]
    cols = (
        ["variant"] + [f"{n[:3]} BEV/3D" for n in names] + ["BEV mAP (seeds)", "range", "3D mAP", "vs full: 5/50/95 %"]
    )
    rows = []
    for name, r in table.items():
        m = r["mean"]
        boot = r.get("bootstrap_vs_full")
        rows.append(
            [name]
            + [f"{m.get(f'{n}.bev_ap', float('nan')):.1f}/{m.get(f'{n}.3d_ap', float('nan')):.1f}" for n in names]
            + [
                f"{r['bev_map_mean']:.1f} (" + ", ".join(f"{x:.1f}" for x in r["bev_map_per_seed"]) + ")",
                round(r["bev_map_range"], 1),
                round(m["3d_map"], 1),
                "" if not boot else f"{boot['p05']:+.1f} / {boot['median']:+.1f} / {boot['p95']:+.1f}",
            ]
        )
    n_frames = len(truths)
    print_table(
        f"UniMT ablations, {args.budget} steps x {args.seeds} seeds, {n_frames} test frames: AP_R40 % "
        "(Car 0.7, Ped / Cyc 0.5), moderate",
        cols,
        rows,
        width=170,
    )
    if args.plot is not None:
        _plot(table, args.plot)
        print(f"wrote {args.plot}")
    write_json(
        args.json,
        {
            "machine": machine_info(),
            "budget": args.budget,
            "seeds": args.seeds,
            "config": args.config,
            "refine_references": args.refine_references,
            "test": str(args.test),
            "stride": args.stride,
            "frames": n_frames,
            "variants": table,
        },
    )
    return 0
