"""Train RTMCT on ETH/UCY (one leave-one-out split) or on simulator trajectories, on the CPU.

    python scripts/train_rtmct.py --config eth_ucy --split zara1 --epochs 12 --out runs/rtmct_zara1 \
        --export weights/rtmct/zara1.pt
    python scripts/train_rtmct.py --config sim --train-data runs/sim_traj/train.npz --val-data runs/sim_traj/val.npz ...
    ... add --resume to continue from runs/.../last.pt

Validation by minADE_5 + minFDE_5 (lower is better; ``--select-by k1k5`` adds ADE/FDE of the top-scored mode) after
every epoch; the best epoch is kept in ``best.pt`` and exported. Deviation from the paper (Adam lr 1e-4, batch 128,
100 epochs on a GPU): a budget of minutes on a shared CPU, so Adam at lr 1e-3 with a cosine decay to 1e-5 over a few
epochs, batch 128; mirror augmentation.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from perception.prediction.config import CONFIGS  # noqa: E402
from perception.prediction.data import TrajectorySamples  # noqa: E402
from perception.prediction.ethucy import SPLITS, load_split  # noqa: E402
from perception.prediction.model import RTMCT  # noqa: E402
from perception.prediction.train import epoch_batches, evaluate, export_weights, save_checkpoint, train_step  # noqa: E402

CONFIG_BY_NAME = {c.name: c for c in CONFIGS}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", choices=sorted(CONFIG_BY_NAME), default="eth_ucy")
    p.add_argument("--split", choices=SPLITS, help="ETH/UCY split (the left-out test scene)")
    p.add_argument("--data-root", type=Path, default=REPO.parent / "shared" / "data" / "eth_ucy")
    p.add_argument("--train-data", type=Path, help="TrajectorySamples .npz (simulator config)")
    p.add_argument("--val-data", type=Path, help="TrajectorySamples .npz (simulator config)")
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--steps-per-epoch", type=int, default=0, help="cap on optimiser steps per epoch (0: a full epoch)")
    p.add_argument("--val-max", type=int, default=4000, help="validation samples used (a fixed random subset)")
    p.add_argument("--truncate-prob", type=float, default=0.0, help="fraction of histories cut short (augmentation)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--d-model", type=int, default=0, help="decoder width (0: the config's)")
    p.add_argument("--num-heads", type=int, default=0, help="attention heads (0: the config's)")
    p.add_argument("--ffn-dim", type=int, default=0, help="feed-forward width (0: the config's)")
    p.add_argument("--smooth-l1-beta", type=float, default=0.0, help="metres, SmoothL1 transition (0: the config's)")
    p.add_argument(
        "--anchor",
        type=float,
        nargs="+",
        default=None,
        metavar="FLOOR",
        help="anchor the references to each agent (cfg.anchor) with this speed floor per class, metres per frame",
    )
    p.add_argument(
        "--score-by-prediction",
        action="store_true",
        help="train the score of the mode whose prediction is closest to the truth (cfg.score_by_prediction)",
    )
    p.add_argument(
        "--zero-init-offsets",
        action="store_true",
        help="start every mode at its reference (zero trajectory head; cfg.zero_init_offsets)",
    )
    p.add_argument(
        "--select-by",
        choices=("k5", "k1k5"),
        default="k5",
        help="epoch kept: lowest val minADE5 + minFDE5 (k5), or that plus ADE1 + FDE1 of the top-scored mode (k1k5)",
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, required=True, help="run folder: log, last.pt, best.pt")
    p.add_argument("--export", type=Path, help="write the best weights here (+ .json beside)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument(
        "--stop-after", type=int, default=0, help="stop after this epoch (the schedule still spans --epochs; 0: never)"
    )
    return p.parse_args(argv)


def load_data(args, cfg):
    if args.config == "eth_ucy":
        if args.split is None:
            raise SystemExit("--split is required for --config eth_ucy")
        train = load_split(cfg, args.data_root, args.split, "train", social_gan=False)
        val = load_split(cfg, args.data_root, args.split, "val", social_gan=True)
        desc = f"ETH/UCY {args.split}: train/ (RTMCT sample rule), val/ (Social-GAN windows)"
    else:
        if args.train_data is None or args.val_data is None:
            raise SystemExit("--train-data and --val-data are required for this config")
        train, val = TrajectorySamples.load(args.train_data), TrajectorySamples.load(args.val_data)
        desc = f"{args.train_data} / {args.val_data}"
    return train, val, desc


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = CONFIG_BY_NAME[args.config]
    cfg = replace(
        cfg,
        d_model=args.d_model or cfg.d_model,
        num_heads=args.num_heads or cfg.num_heads,
        ffn_dim=args.ffn_dim or cfg.ffn_dim,
        smooth_l1_beta=args.smooth_l1_beta or cfg.smooth_l1_beta,
        score_by_prediction=args.score_by_prediction or cfg.score_by_prediction,
        zero_init_offsets=args.zero_init_offsets or cfg.zero_init_offsets,
    )
    if args.anchor is not None:
        cfg = replace(cfg, anchor=True, scale_inputs=False, speed_floor=tuple(args.anchor))
    args.out.mkdir(parents=True, exist_ok=True)
    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(message)s",
        handlers=[logging.FileHandler(args.out / "train.log"), logging.StreamHandler()],
    )
    log = logging.getLogger("train_rtmct")
    log.info("command: %s", " ".join(sys.argv))

    # Data
    train, val, data_desc = load_data(args, cfg)
    rng = np.random.default_rng(args.seed)
    val = val.subset(np.sort(rng.permutation(len(val))[: args.val_max]))
    log.info("data: %s; %d train samples, %d val samples", data_desc, len(train), len(val))

    # Model, optimiser, schedule
    torch.manual_seed(args.seed)  # parameter initialisation only; batches use `rng` and `gen`
    gen = torch.Generator().manual_seed(args.seed)
    model = RTMCT(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    steps = len(epoch_batches(train, args.batch_size, np.random.default_rng(0), args.steps_per_epoch or None))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps * args.epochs, eta_min=args.lr * 1e-2)
    start, best, history = 0, float("inf"), []
    if args.resume and (args.out / "last.pt").is_file():
        ck = torch.load(args.out / "last.pt", weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start, best, history = ck["epoch"], ck["best"], ck["history"]
        rng.bit_generator.state = ck["numpy_rng"]
        gen.set_state(ck["torch_gen"])
        log.info("resumed at epoch %d (best %.4f)", start, best)
    log.info("model: %d parameters", sum(p.numel() for p in model.parameters()))

    # Loop
    t0 = time.time()
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()]
    with Progress(*columns, TextColumn("{task.fields[info]}")) as progress:
        task = progress.add_task("train", total=steps * args.epochs, completed=steps * start, info="")
        last_epoch = min(args.epochs, args.stop_after) if args.stop_after else args.epochs
        for epoch in range(start, last_epoch):
            losses = []
            for idx in epoch_batches(train, args.batch_size, rng, args.steps_per_epoch or None):
                parts = train_step(model, opt, train.tensors(idx), True, gen, args.truncate_prob)
                sched.step()
                losses.append(parts["loss"])
                progress.update(task, advance=1, info=f"epoch {epoch + 1} loss {np.mean(losses[-50:]):.4f}")
            per_class = evaluate(model, val, ks=(1, 5, 20))
            metrics = per_class["all"]
            score = metrics["K5"]["minADE"] + metrics["K5"]["minFDE"]
            if args.select_by == "k1k5":
                score += metrics["K1"]["minADE"] + metrics["K1"]["minFDE"]
            history.append({"epoch": epoch + 1, "loss": float(np.mean(losses)), "val": metrics})
            log.info(
                "epoch %d loss %.4f | val ADE/FDE K1 %.3f/%.3f K5 %.3f/%.3f K20 %.3f/%.3f | CV %.3f/%.3f"
                " | top mode ECE %.3f, NLL %.3f",
                epoch + 1,
                np.mean(losses),
                metrics["K1"]["minADE"],
                metrics["K1"]["minFDE"],
                metrics["K5"]["minADE"],
                metrics["K5"]["minFDE"],
                metrics["K20"]["minADE"],
                metrics["K20"]["minFDE"],
                metrics["cv"]["minADE"],
                metrics["cv"]["minFDE"],
                metrics["calibration"]["ece"],
                metrics["calibration"]["nll"],
            )
            for name, m in per_class.items():
                if name != "all":
                    ratio = m["K5"]["minADE"] / m["cv"]["minADE"] - 1.0
                    log.info(
                        "  %s: minADE_5 %.4f vs CV %.4f (%+.0f %%)",
                        name,
                        m["K5"]["minADE"],
                        m["cv"]["minADE"],
                        100 * ratio,
                    )
            if score < best:
                best = score
                torch.save(
                    {"config": cfg.to_dict(), "model": model.state_dict(), "epoch": epoch + 1}, args.out / "best.pt"
                )
            save_checkpoint(args.out / "last.pt", model, opt, sched, epoch + 1, best, rng, gen, history)
    log.info("done in %.0f s; best val selection score %.4f", time.time() - t0, best)

    # Export the best epoch
    if args.export:
        ck = torch.load(args.out / "best.pt", weights_only=True)
        model.load_state_dict(ck["model"])
        best_epoch = ck["epoch"]
        meta = {
            # the from-scratch command (a resumed run continues exactly where the checkpoint left it)
            "command": "python scripts/train_rtmct.py "
            + " ".join(a for a in (argv if argv is not None else sys.argv[1:]) if a != "--resume"),
            "resumed": args.resume,
            "config": cfg.to_dict(),
            "seed": args.seed,
            "epochs": args.epochs,
            "epochs_trained": len(history),
            "best_epoch": best_epoch,
            "data": data_desc,
            "train_samples": len(train),
            "val_samples": len(val),
            "val": history[best_epoch - 1]["val"],
            "seconds_this_invocation": round(time.time() - t0),
        }
        args.export.parent.mkdir(parents=True, exist_ok=True)
        export_weights(args.export, model, meta)
        args.export.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
        log.info("exported %s (epoch %d)", args.export, best_epoch)
    return 0


if __name__ == "__main__":
    sys.exit(main())
