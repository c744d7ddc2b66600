"""Prediction metric kernels: minADE_K / minFDE_K over the K most confident modes, miss rate, and the calibration of
the scores.

minADE_K and minFDE_K pick their best mode independently among the top-K by score (as in the released evaluation);
a miss is a sample whose every top-K mode has a maximum pointwise error above ``miss_threshold`` metres.
Calibration (:func:`score_calibration`): the scores read as the probability of each mode being the closest one (lowest
ADE to the truth); the expected calibration error of the top mode's probability and the NLL of the closest mode.
"""

from __future__ import annotations

import numpy as np


def top_k_modes(trajs: np.ndarray, scores: np.ndarray, k: int) -> np.ndarray:
    """(M, N, T, 2), (M, N) -> (M, min(k, N), T, 2): the modes of highest score, best first (stable for ties)."""
    order = np.argsort(-np.asarray(scores), axis=1, kind="stable")[:, :k]  # (M, k)
    return np.take_along_axis(np.asarray(trajs), order[:, :, None, None], axis=1)


def displacement_errors(trajs: np.ndarray, scores: np.ndarray, gt: np.ndarray, k: int, miss_threshold: float = 2.0):
    """Per-sample errors of the top-k modes. trajs (M, N, T, 2), scores (M, N), gt (M, T, 2).

    Returns (min_ade (M,), min_fde (M,), miss (M,) bool) in metres.
    """
    trajs, gt = np.asarray(trajs, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    if trajs.ndim != 4 or gt.ndim != 3 or trajs.shape[0] != gt.shape[0] or trajs.shape[2:] != gt.shape[1:]:
        raise ValueError(
            f"displacement_errors: trajs {trajs.shape} and gt {gt.shape} do not match (M, N, T, 2)/(M, T, 2)"
        )
    top = top_k_modes(trajs, scores, k)  # (M, k, T, 2)
    err = np.linalg.norm(top - gt[:, None], axis=-1)  # (M, k, T)
    min_ade = err.mean(axis=-1).min(axis=-1)
    min_fde = err[..., -1].min(axis=-1)
    miss = (err.max(axis=-1) > miss_threshold).all(axis=-1)
    return min_ade, min_fde, miss


def summarize(trajs: np.ndarray, scores: np.ndarray, gt: np.ndarray, k: int, miss_threshold: float = 2.0) -> dict:
    """Means over samples: {"minADE": .., "minFDE": .., "miss_rate": .., "count": M}."""
    if len(gt) == 0:
        return {"minADE": float("nan"), "minFDE": float("nan"), "miss_rate": float("nan"), "count": 0}
    ade, fde, miss = displacement_errors(trajs, scores, gt, k, miss_threshold)
    return {"minADE": float(ade.mean()), "minFDE": float(fde.mean()), "miss_rate": float(miss.mean()), "count": len(gt)}


def score_calibration(trajs: np.ndarray, scores: np.ndarray, gt: np.ndarray, bins: int = 10) -> dict:
    """How well the scores (M, N) of the modes trajs (M, N, T, 2) predict which mode is closest to gt (M, T, 2).

    "ece": expected calibration error of the top mode's probability against the event "the top mode is the closest
    mode" (``bins`` equal-width confidence bins, weighted by their share of samples); "accuracy": the frequency of that
    event; "confidence": the mean top probability; "nll": mean -log(score of the closest mode), natural log, scores
    floored at 1e-12. Ties of the closest mode go to the lowest index.
    """
    trajs, gt, scores = (np.asarray(a, dtype=np.float64) for a in (trajs, gt, scores))
    if len(gt) == 0:
        return {"ece": float("nan"), "accuracy": float("nan"), "confidence": float("nan"), "nll": float("nan")}
    if trajs.ndim != 4 or scores.shape != trajs.shape[:2] or gt.shape != (trajs.shape[0], *trajs.shape[2:]):
        raise ValueError(f"score_calibration: trajs {trajs.shape}, scores {scores.shape}, gt {gt.shape} do not match")
    closest = np.linalg.norm(trajs - gt[:, None], axis=-1).mean(axis=-1).argmin(axis=1)  # (M,)
    top = np.argmax(scores, axis=1)  # (M,) first of ties, as top_k_modes' stable order
    conf = scores[np.arange(len(gt)), top]
    hit = (top == closest).astype(np.float64)
    which = np.clip((conf * bins).astype(np.int64), 0, bins - 1)  # bin b holds [b / bins, (b + 1) / bins)
    ece = 0.0
    for b in range(bins):
        sel = which == b
        if sel.any():
            ece += sel.mean() * abs(conf[sel].mean() - hit[sel].mean())
    nll = -np.log(np.maximum(scores[np.arange(len(gt)), closest], 1e-12)).mean()
    return {"ece": float(ece), "accuracy": float(hit.mean()), "confidence": float(conf.mean()), "nll": float(nll)}
