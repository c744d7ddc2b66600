"""Training and validation steps of RTMCT (the loop itself is ``scripts/train_rtmct.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from perception.prediction.baselines import constant_velocity
from perception.prediction.data import TrajectorySamples, class_balanced_indices, mirror, truncate_histories
from perception.prediction.metrics import score_calibration, summarize
from perception.prediction.model import RTMCT, rtmct_loss


def train_step(
    model: RTMCT,
    opt: torch.optim.Optimizer,
    batch: tuple[torch.Tensor, ...],
    augment: bool,
    gen,
    truncate_prob: float = 0.0,
) -> dict:
    """One optimiser step on (obs, cls, nbr, nbr_cls, nbr_mask, fut). Returns the loss parts.

    augment: mirror half of the batch; truncate_prob: fraction of samples whose history is cut to a random length in
    [T_min, T_obs - 1] (:func:`~perception.prediction.data.truncate_histories`).
    """
    obs, cls, nbr, nbr_cls, nbr_mask, fut = batch
    if augment:  # mirror half of the batch
        flip = torch.rand(len(obs), generator=gen) < 0.5
        mo, mn, mf = mirror(obs[flip], nbr[flip], fut[flip])
        obs, nbr, fut = obs.clone(), nbr.clone(), fut.clone()
        obs[flip], nbr[flip], fut[flip] = mo, mn, mf
    if truncate_prob > 0:
        T, lo = obs.shape[1], model.cfg.min_obs
        cut = torch.rand(len(obs), generator=gen) < truncate_prob
        length = torch.randint(lo, T, (len(obs),), generator=gen)
        length = torch.where(cut, length, torch.full_like(length, T))
        obs, nbr, fut = truncate_histories(obs, nbr, fut, length, model.cfg.sentinel)
    model.train()
    trajs, scores = model(obs, cls, nbr, nbr_cls, nbr_mask)
    loss, parts = rtmct_loss(model, trajs, scores, cls, fut, obs)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
    opt.step()
    return {"loss": float(loss.detach()), **parts}


def epoch_batches(samples: TrajectorySamples, batch_size: int, rng: np.random.Generator, max_steps: int | None = None):
    """Class-balanced, shuffled index batches of one epoch."""
    idx = class_balanced_indices(samples.cls, rng)
    batches = [idx[i : i + batch_size] for i in range(0, len(idx), batch_size)]
    return batches[:max_steps] if max_steps else batches


@torch.inference_mode()
def predict_samples(model: RTMCT, samples: TrajectorySamples, batch_size: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Normalised-frame predictions for every sample: trajs (N, 49, T, 2), scores (N, 49)."""
    model.eval()
    trajs, scores = [], []
    for i in range(0, len(samples), batch_size):
        obs, cls, nbr, nbr_cls, nbr_mask, _ = samples.tensors(slice(i, i + batch_size))
        t, s = model(obs, cls, nbr, nbr_cls, nbr_mask)
        trajs.append(t.numpy())
        scores.append(s.numpy())
    return np.concatenate(trajs), np.concatenate(scores)


def evaluate(model: RTMCT, samples: TrajectorySamples, ks=(1, 5, 20)) -> dict:
    """minADE_K / minFDE_K / miss rate of RTMCT and of constant velocity, per K and class ("all": every sample), and
    the calibration of RTMCT's scores (:func:`~perception.prediction.metrics.score_calibration`)."""
    trajs, scores = predict_samples(model, samples)
    cv = constant_velocity(samples.obs, model.cfg.pred_len)
    out: dict = {}
    groups = {"all": np.ones(len(samples), dtype=bool)}
    for slot, c in enumerate(model.cfg.classes):
        if model.cfg.num_classes > 1:
            groups[c.name.lower()] = samples.cls == slot
    for name, sel in groups.items():
        if not sel.any():
            continue
        out[name] = {f"K{k}": summarize(trajs[sel], scores[sel], samples.fut[sel], k) for k in ks}
        out[name]["cv"] = summarize(cv[sel], np.ones((int(sel.sum()), 1)), samples.fut[sel], 1)
        out[name]["calibration"] = score_calibration(trajs[sel], scores[sel], samples.fut[sel])
    return out


def save_checkpoint(path: Path, model: RTMCT, opt, sched, epoch: int, best: float, rng, gen, history: list) -> None:
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    torch.save(
        {
            "config": model.cfg.to_dict(),
            "model": model.state_dict(),
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "epoch": epoch,
            "best": best,
            "numpy_rng": rng.bit_generator.state,
            "torch_gen": gen.get_state(),
            "history": history,
        },
        tmp,
    )
    tmp.replace(path)  # atomic: an interrupted save never leaves a broken checkpoint


def export_weights(path: Path, model: RTMCT, meta: dict) -> None:
    """Small shipped file: config + float16 weights (+ metadata)."""
    state = {k: v.detach().half() if v.is_floating_point() else v for k, v in model.state_dict().items()}
    torch.save({"config": model.cfg.to_dict(), "model": state, "meta": meta}, path)
