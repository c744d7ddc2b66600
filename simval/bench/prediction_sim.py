"""``simval bench prediction-sim``: RTMCT (simulator weights) on held-out simulated sequences (seeds never used in
training), per class minADE_K / minFDE_K at K = 3 / 5 / 10 against constant velocity and best-of-K constant velocity
with sampled headings, all in the same run. Goal: minADE_5 at least 25 % below constant velocity for every class."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

NAME = "prediction-sim"
HELP = "RTMCT vs constant velocity per class on held-out simulated sequences"
KS = (3, 5, 10)
GOAL_REDUCTION = 0.25  # minADE_5 at least this much below constant velocity, per class


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simval.paths import REPO_ROOT, WEIGHTS_DIR

    p.add_argument("--weights", type=Path, default=WEIGHTS_DIR / "rtmct" / "sim.pt")
    p.add_argument(
        "--data",
        type=Path,
        default=REPO_ROOT / "runs" / "sim_traj" / "test",
        help="folder of held-out recordings; generated (test seeds) when missing",
    )
    p.add_argument("--sequences", type=int, default=10, help="test sequences to generate when --data is missing")
    p.add_argument("--seed", type=int, default=0, help="sampled-heading baseline")
    p.add_argument("--threads", type=int, default=1)


def ensure_recordings(folder: Path, count: int) -> None:
    from simval.datasets.trajectories import SPLIT_SEED_BASE, record_tracks
    from simval.paths import SCENARIOS_DIR

    if any(folder.glob("*.npz")):
        return
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        seed = SPLIT_SEED_BASE["test"] + i
        record_tracks(SCENARIOS_DIR / "default.toml", seed).save(folder / f"seed_{seed:05d}.npz")


def main(args) -> int:
    import torch

    from perception.prediction.baselines import constant_velocity, constant_velocity_sampled
    from perception.prediction.predictor import load_model
    from perception.prediction.preprocess import to_world
    from perception.prediction.train import predict_samples
    from simval.bench.common import machine_info, print_table, write_json
    from simval.datasets.trajectories import load_samples
    from simval.metrics.prediction import PredictionEvaluator

    torch.set_num_threads(args.threads)
    model = load_model(args.weights)
    cfg = model.cfg
    ensure_recordings(args.data, args.sequences)
    samples = load_samples(cfg, args.data)
    labels = np.asarray(cfg.classes)[samples.cls]
    T = cfg.pred_len
    trajs, scores = predict_samples(model, samples)
    cv = constant_velocity(samples.obs, T)
    cvs, cvs_scores = constant_velocity_sampled(samples.obs, T, max(KS), np.random.default_rng(args.seed))
    gt = to_world(samples.fut.astype(np.float64), samples.origin, samples.angle)
    results = {}
    for name, (t, s) in {
        "rtmct": (trajs, scores),
        "cv": (cv, np.ones((len(samples), 1))),
        "cv_sampled": (cvs, cvs_scores),
    }.items():
        ev = PredictionEvaluator(ks=KS)
        ev.add(to_world(t.astype(np.float64), samples.origin, samples.angle), s, gt, labels, dt=cfg.dt)
        results[name] = ev.result()
    rows, out, goal = [], {}, {}
    for c in [cl.name.title() for cl in cfg.classes] + ["all"]:
        r, b, bs = results["rtmct"], results["cv"], results["cv_sampled"]
        if c not in r.scores:
            continue
        cv5 = b.get(c, T, 5)
        reduction = 1.0 - r.get(c, T, 5).min_ade / cv5.min_ade
        row = [c, cv5.count]
        for k in KS:
            row.append(f"{r.get(c, T, k).min_ade:.3f}/{r.get(c, T, k).min_fde:.3f}")
        row += [f"{cv5.min_ade:.3f}/{cv5.min_fde:.3f}", f"{bs.get(c, T, 5).min_ade:.3f}/{bs.get(c, T, 5).min_fde:.3f}"]
        row.append(f"{100 * reduction:.0f} %")
        rows.append(row)
        if c != "all":
            goal[c] = bool(reduction >= GOAL_REDUCTION)
        out[c] = {"minADE_5_reduction_vs_cv": reduction}
    cols = ["class", "samples"] + [f"RTMCT K={k}" for k in KS] + ["CV", "CV-sampled K=5", "minADE_5 vs CV"]
    print_table(f"Held-out simulated sequences, minADE/minFDE in m over {T * cfg.dt:.1f} s", cols, rows, width=200)
    print(f"minADE_5 >= {GOAL_REDUCTION:.0%} below CV for every class: {all(goal.values())} ({goal})")
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "weights": str(args.weights),
            "data": str(args.data),
            "samples": len(samples),
            "results": {name: res.to_dict() for name, res in results.items()},
            "summary": out,
            "goal": goal,
        },
    )
    return 0
