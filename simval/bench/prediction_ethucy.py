"""``simval bench prediction-ethucy``: RTMCT on the ETH/UCY leave-one-scene-out test scenes (Social-GAN protocol,
8 observed / 12 predicted steps at 2.5 Hz), best-of-K ADE/FDE per scene and averaged, with constant velocity and the
sampled-heading constant velocity (the same number of modes) computed in the same run, the calibration of RTMCT's
scores (expected calibration error of the top mode's probability of being the closest mode, NLL of the closest mode),
and the published Social-GAN and constant-velocity figures beside. A progress bar per scene follows the loading, the
predicted windows (most of the time) and the scoring."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

NAME = "prediction-ethucy"
HELP = "RTMCT vs constant velocity and Social-GAN on ETH/UCY (best-of-K ADE/FDE per scene)"
KS = (1, 3, 5, 10, 20)
TABLE_KS = (1, 5, 20)  # the columns of the printed table (the JSON has every K of KS)
PREDICT_CHUNK = 512  # windows per progress step (predict_samples' own batch size: the same batches, the same results)

# Published best-of-20 ADE/FDE (m): Social-GAN 20V-20 (sgan MODEL_ZOO.md); deterministic CV under the same protocol.
SOCIAL_GAN = {
    "eth": (0.71, 1.29),
    "hotel": (0.48, 1.02),
    "univ": (0.56, 1.18),
    "zara1": (0.34, 0.69),
    "zara2": (0.31, 0.64),
}
CV_PUBLISHED = {
    "eth": (1.00, 2.23),
    "hotel": (0.32, 0.62),
    "univ": (0.52, 1.17),
    "zara1": (0.43, 0.96),
    "zara2": (0.33, 0.73),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simval.paths import WEIGHTS_DIR

    p.add_argument("--weights-dir", default=WEIGHTS_DIR / "rtmct", help="folder with SPLIT.pt files")
    p.add_argument("--splits", nargs="+", default=["eth", "hotel", "univ", "zara1", "zara2"])
    p.add_argument("--max-samples", type=int, default=0, help="evaluate a fixed random subset per scene (0: all)")
    p.add_argument("--seed", type=int, default=0, help="subset and sampled-heading baseline")
    p.add_argument("--threads", type=int, default=1)


def evaluate_split(split: str, weights, max_samples: int, rng: np.random.Generator, progress=None) -> dict:
    """Best-of-K ADE/FDE of RTMCT and the baselines on one test scene; ``progress``: a ``rich.progress.Progress``
    that gets a task for the scene (loading, then the predicted windows, then scoring)."""
    from perception.prediction.baselines import constant_velocity, constant_velocity_sampled
    from perception.prediction.ethucy import load_split
    from perception.prediction.metrics import score_calibration
    from perception.prediction.predictor import load_model
    from perception.prediction.train import predict_samples
    from simval.metrics.prediction import PredictionEvaluator
    from simval.paths import shared_data_dir

    task = progress.add_task(f"{split}: loading", total=None) if progress is not None else None
    model = load_model(weights)
    samples = load_split(model.cfg, shared_data_dir() / "eth_ucy", split, "test")
    if max_samples and len(samples) > max_samples:
        samples = samples.subset(np.sort(rng.permutation(len(samples))[:max_samples]))
    T = model.cfg.pred_len
    parts = []
    if task is not None:
        progress.update(task, description=f"{split}: RTMCT", total=len(samples), completed=0)
    for i in range(0, len(samples), PREDICT_CHUNK):  # normalised frame: errors are frame-independent
        chunk = samples.subset(np.arange(i, min(i + PREDICT_CHUNK, len(samples))))
        parts.append(predict_samples(model, chunk))
        if task is not None:
            progress.advance(task, len(chunk))
    trajs, scores = (np.concatenate([p[k] for p in parts]) for k in (0, 1))
    if task is not None:
        progress.update(task, description=f"{split}: baselines and scores")
    cv = constant_velocity(samples.obs, T)
    cvs, cvs_scores = constant_velocity_sampled(samples.obs, T, 20, rng)
    labels = np.zeros(len(samples), dtype=np.int64)
    out = {"samples": len(samples)}
    for name, (t, s) in {
        "rtmct": (trajs, scores),
        "cv": (cv, np.ones((len(samples), 1))),
        "cv_sampled": (cvs, cvs_scores),
    }.items():
        ev = PredictionEvaluator(ks=KS, horizons=(T,))
        ev.add(t, s, samples.fut, labels, dt=model.cfg.dt)
        res = ev.result()
        out[name] = {k: [res.get("all", T, k).min_ade, res.get("all", T, k).min_fde] for k in KS}
    out["calibration"] = score_calibration(trajs, scores, samples.fut)
    if task is not None:
        progress.update(task, description=f"{split}: done")
    return out


def main(args) -> int:
    import torch
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from simval.bench.common import machine_info, print_table, write_json

    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    results = {}
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("windows"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, transient=False) as progress:
        for split in args.splits:
            path = Path(args.weights_dir) / f"{split}.pt"
            results[split] = evaluate_split(split, path, args.max_samples, rng, progress)
    avg = {
        name: {k: np.mean([results[s][name][k] for s in args.splits], axis=0).tolist() for k in KS}
        for name in ("rtmct", "cv", "cv_sampled")
    }
    avg["calibration"] = {
        key: float(np.mean([results[s]["calibration"][key] for s in args.splits])) for key in ("ece", "nll")
    }

    def fmt(v):
        return f"{v[0]:.2f}/{v[1]:.2f}"

    def row(name, samples, r, cal, sg, cvp):
        return (
            [name, samples]
            + [fmt(r["rtmct"][k]) for k in TABLE_KS]
            + [fmt(r["cv"][1]), fmt(r["cv_sampled"][5]), fmt(r["cv_sampled"][20])]
            + [f"{cal['ece']:.3f}", f"{cal['nll']:.2f}", fmt(sg), fmt(cvp)]
        )

    rows = [
        row(s, results[s]["samples"], results[s], results[s]["calibration"], SOCIAL_GAN[s], CV_PUBLISHED[s])
        for s in args.splits
    ]
    sg = np.mean([SOCIAL_GAN[s] for s in args.splits], axis=0)
    cvp = np.mean([CV_PUBLISHED[s] for s in args.splits], axis=0)
    rows.append(row("average", sum(results[s]["samples"] for s in args.splits), avg, avg["calibration"], sg, cvp))
    cols = (
        ["scene", "samples"]
        + [f"RTMCT K={k}" for k in TABLE_KS]
        + ["CV", "CV-sampled K=5", "CV-sampled K=20", "top-mode ECE", "mode NLL", "S-GAN K=20 (pub.)", "CV (pub.)"]
    )
    print_table("ETH/UCY ADE/FDE in m (best of K)", cols, rows, width=200)

    def below(a, b):
        return bool(a[0] < b[0] and a[1] < b[1])

    a20 = avg["rtmct"][20]
    goal = {
        "beats_social_gan": below(a20, sg),
        "beats_cv": below(a20, avg["cv"][1]),
        "best_of_1_below_cv": {s: below(results[s]["rtmct"][1], results[s]["cv"][1]) for s in args.splits},
        "best_of_20_below_sampled_cv_on_average": below(a20, avg["cv_sampled"][20]),
    }
    print(
        f"average best-of-20 {fmt(a20)}: below Social-GAN {fmt(sg)}: {goal['beats_social_gan']}; "
        f"below CV {fmt(avg['cv'][1])}: {goal['beats_cv']}; "
        f"below sampled-heading CV {fmt(avg['cv_sampled'][20])}: {goal['best_of_20_below_sampled_cv_on_average']}"
    )
    print("best-of-1 below CV (ADE and FDE): " + ", ".join(f"{s} {ok}" for s, ok in goal["best_of_1_below_cv"].items()))
    write_json(
        args.json,
        {
            "benchmark": NAME,
            "machine": machine_info(),
            "max_samples": args.max_samples,
            "per_scene": {
                s: {**results[s], "social_gan_published": SOCIAL_GAN[s], "cv_published": CV_PUBLISHED[s]}
                for s in args.splits
            },
            "average": {**avg, "social_gan_published": sg.tolist(), "cv_published": cvp.tolist()},
            "goal": goal,
        },
    )
    return 0
