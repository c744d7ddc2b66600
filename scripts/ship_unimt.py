"""Ship the UniMT weights: the fusion run's best checkpoint (picked on the validation split) is scored on the held-out
test split beside its LiDAR-only variants, then written to ``weights/unimt/wheelchair_cpu.pt`` (float16) with its
card ``wheelchair_cpu.json`` (data, seeds, frame counts, commands, commit, steps, wall time, hardware, figures).

    .venv/bin/python scripts/ship_unimt.py --fusion runs/unimt/fusion_s0 \
        --lidar runs/unimt/lidar_s0 runs/unimt/lidar_s1 --test data/detection/test
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run_info(run: Path) -> dict:
    summary = json.loads((run / "summary.json").read_text())
    vals = [json.loads(line) for line in (run / "val.jsonl").read_text().splitlines() if line.strip()]
    return {"run": str(run), "summary": summary, "val_history": vals}


def lineage(run: Path) -> list[Path]:
    """The runs that led to ``run``, oldest first: each run's ``--init-weights`` / ``--init-lidar`` source folder."""
    runs = [run]
    while True:
        summary = json.loads((runs[0] / "summary.json").read_text())
        source = summary.get("init_weights") or summary.get("init_lidar")
        parent = ROOT / Path(source["file"]).parent if source else None
        if parent is None or not (parent / "summary.json").exists() or parent in runs:
            return runs
        runs.insert(0, parent)


def training_lines(chain: list[Path], previous: dict | None) -> list[str]:
    """The ``scripts/train_unimt.sh`` lines of ``chain``; when its first run warm-started from a weights file with no
    run folder beside it (the weights shipped before, copied out), the previous card's training lines come first, so
    that the card keeps the whole lineage."""
    lines = [train_command(r) for r in chain]
    source = json.loads((chain[0] / "summary.json").read_text()).get("init_weights")
    if source is None or previous is None or (ROOT / Path(source["file"]).parent / "summary.json").exists():
        return lines
    earlier = [
        x for x in previous.get("produced_by", []) if not x.startswith(("scripts/ship_unimt.py", "scripts/make_"))
    ]
    lines[0] += f"   # {source['file']}: the weights shipped at {str(previous.get('commit', '?'))[:7]} (warm_start)"
    return [*earlier, *lines]


def train_command(run: Path) -> str:
    """The ``scripts/train_unimt.sh`` line that trained ``run`` (from its summary.json)."""
    s = json.loads((run / "summary.json").read_text())
    tc = s["train_config"]
    variant = "lidar" if "lidar_only" in s["config"] else "fusion"
    env = []
    if "refine" in s["config"]:
        env.append("REFINE=1")
    for key, var in (("init_weights", "INIT"), ("init_lidar", "INIT_LIDAR")):
        if s.get(key):
            env.append(f"{var}={s[key]['file']}")
    env.append(f"STEPS={tc['steps']}")
    for key, var, default in (("peak_mult", "PEAK", 6.0), ("warmup", "WARMUP", 4 / 30), ("ema", "EMA", 0.0)):
        if tc.get(key, default) != default:
            env.append(f"{var}={tc[key]:g}")
    default_out = (
        f"runs/unimt/{variant}{'_refine' if 'refine' in s['config'] else ''}{'_warm' if s.get('init_weights') else ''}"
        f"{'_fromlidar' if s.get('init_lidar') else ''}_s{tc['seed']}"
    )
    rel = str(run.resolve().relative_to(ROOT)) if run.resolve().is_relative_to(ROOT) else str(run)
    if rel != default_out:
        env.append(f"OUT={rel}")
    return " ".join([*env, f"scripts/train_unimt.sh {variant} {tc['seed']}"])


def _manifest(root: Path) -> list[dict]:
    """Suite, seed, sequence and frame counts of every generated run under ``root``."""
    out = []
    for m in sorted(root.glob("*/manifest.json")):
        d = json.loads(m.read_text())
        n = d.get("num_sequences", len(d.get("sequences", [])))
        out.append(
            {
                "run": str(m.parent.relative_to(ROOT)) if m.parent.is_relative_to(ROOT) else str(m.parent),
                "suite": d.get("suite"),
                "seed": d.get("seed"),
                "sequences": n,
                "frames": n * int(d.get("frames_per_sequence", 0)),
            }
        )
    return out


def evaluate_run(run: Path, frames) -> dict:
    """Test-split figures of a run's ``best.pt`` (its detections cached beside it: ``best.dets.npz``)."""
    from simval.bench.detection import evaluate_model
    from simval.detection_eval import cached_detections

    truths, dets, cfg, meta = cached_detections(run / "best.pt", frames)
    res = evaluate_model(truths, dets, cfg.classes)
    return {k: v for k, v in res.items() if k != "result"} | {"step": meta.get("step")}


def plot_curves(runs: list[Path], path: Path) -> None:
    """Training loss (smoothed) and validation BEV mAP per step of every run, one PNG."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for run in runs:
        rows = list(csv.DictReader((run / "log.csv").open()))
        step = np.array([float(r["step"]) for r in rows])
        loss = np.array([float(r["loss"]) for r in rows])
        k = max(len(loss) // 50, 1)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        a.plot(step[k - 1 :], smooth, label=run.name)
        vals = [json.loads(x) for x in (run / "val.jsonl").read_text().splitlines() if x.strip()]
        b.plot([v["step"] for v in vals], [v["bev_map"] for v in vals], marker="o", label=run.name)
    a.set_xlabel("step (2 frames each)")
    a.set_ylabel("training loss (all layers, smoothed)")
    b.set_xlabel("step")
    b.set_ylabel("validation BEV mAP_R40, %")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    sys.path.insert(0, str(ROOT))
    import numpy as np
    import torch

    from perception.detection.checkpoint import export_weights, read_weights
    from perception.detection.detector import Detector
    from simval.bench.common import cpu_model
    from simval.detection_eval import EvalFrames, open_runs

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--fusion", type=Path, nargs="+", required=True, help="fusion runs; the first is shipped")
    p.add_argument("--lidar", type=Path, nargs="*", default=[], help="LiDAR-only runs of the same budget")
    p.add_argument("--test", type=Path, default=ROOT / "data/detection/test")
    p.add_argument("--out", type=Path, default=ROOT / "weights/unimt/wheelchair_cpu.pt")
    args = p.parse_args()
    torch.set_num_threads(1)
    frames = EvalFrames(open_runs(args.test), 1)
    table: dict[str, dict] = {}
    for run in [*args.fusion, *args.lidar]:
        table[str(run)] = evaluate_run(run, frames)
        print(run, {k: round(v, 1) for k, v in table[str(run)]["overall"].items() if k.endswith(("map", "bev_ap"))})

    def spread(runs):
        m = [table[str(r)]["overall"]["bev_map"] for r in runs]
        return {"bev_map": m, "mean": float(np.mean(m)) if m else None, "range": float(np.ptp(m)) if m else None}

    shipped = args.fusion[0]
    cfg, state, meta = read_weights(shipped / "best.pt")
    det = Detector(cfg)
    det.model.load_state_dict(state)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    info = _run_info(shipped)
    card_path = args.out.with_suffix(".json")
    previous = json.loads(card_path.read_text()) if card_path.exists() else None
    warm = info["summary"].get("init_weights")  # a warm restart: the card of the weights it started from is kept
    chain = lineage(shipped)  # the runs that led to the shipped one, each with its command and cost
    card = {
        "model": "UniMT " + cfg.name,
        "file": str(args.out.relative_to(ROOT)) if args.out.is_relative_to(ROOT) else str(args.out),
        "commit": commit,
        "produced_by": [
            "scripts/make_detection_data.sh",
            *training_lines(chain, previous),
            "scripts/ship_unimt.py --fusion "
            + " ".join(map(str, args.fusion))
            + (" --lidar " + " ".join(map(str, args.lidar)) if args.lidar else ""),
        ],
        "data": {
            "train": _manifest(ROOT / "data/detection/train"),
            "val": _manifest(ROOT / "data/detection/val"),
            "test": _manifest(args.test),
        },
        "lineage": [
            {
                "run": str(r),
                "command": train_command(r),
                "steps": json.loads((r / "summary.json").read_text())["result"]["steps"],
                "wall_s": json.loads((r / "summary.json").read_text())["result"]["wall_s"],
                "best": json.loads((r / "summary.json").read_text())["result"]["best"],
            }
            for r in chain
        ],
        "training": {
            "steps": info["summary"]["result"]["steps"],
            "best_step": meta.get("step"),
            "wall_s": info["summary"]["result"]["wall_s"],
            "train_config": info["summary"]["train_config"],
            "hardware": info["summary"]["hardware"],
            "val_history": info["val_history"],
        },
        "warm_start": None
        if warm is None
        else {
            "from": warm,
            "training": {k: v for k, v in (previous or {}).get("training", {}).items() if k != "val_history"},
            "test": (previous or {}).get("test"),
            "commit": (previous or {}).get("commit"),
        },
        "test": table[str(shipped)]["overall"],
        "test_detail": table[str(shipped)],
        "comparison": {
            "fusion": spread(args.fusion),
            "lidar_only": spread(args.lidar),
            "runs": {k: v["overall"] for k, v in table.items()},
        }
        if args.lidar or previous is None
        else {  # no LiDAR-only run of this budget: the comparison of the weights it started from stays, marked
            "note": "LiDAR-only runs of this budget were not trained; the comparison is that of the starting weights",
            **previous.get("comparison", {}),
        },
        "evaluated_on": {"cpu": cpu_model(), "frames": sum(1 for _ in frames.items())},
    }
    export_weights(args.out, cfg, det.model, {"step": meta.get("step"), "test": card["test"], "commit": commit})
    card_path.write_text(json.dumps(card, indent=2, default=float) + "\n")
    curves = "unimt_training_warm.png" if warm else "unimt_training.png"
    if info["summary"].get("init_lidar"):
        curves = "unimt_training_lidar_warmup.png"
    plot_curves([*chain[:-1], *args.fusion, *args.lidar], ROOT / "docs/images" / curves)
    size = args.out.stat().st_size / 2**20
    print(f"wrote {args.out} ({size:.1f} MB) and {card_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
