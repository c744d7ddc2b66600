"""UniMT training loop: the paper's recipe at our scale, resumable, one seed passed down.

Read top to bottom: ``TrainConfig`` (every knob with its unit), the learning-rate schedule, the parameter groups,
the data order, then :func:`train` (step loop, logging, validation, checkpoints) and :func:`train_step`.

Recipe (``../shared/reference/seed_code_facts.md``), and where it deviates for training from scratch on 2 CPU cores:

- AdamW (weight decay 0.01), gradient clipping at 35, every decoder layer supervised, denoising groups switched off
  for the last third of the steps, CBGS class-balanced epochs, the 3-D global augmentation (``lidar2img`` kept
  consistent) and GridMask (p 0.7, ratio 0.5) on the images.
- Cyclic cosine schedule: the learning rate rises from ``lr`` to ``peak_mult x lr`` over the first ``warmup``
  fraction of the steps (the original: 6x over 4 of 30 epochs), then falls to ``final_mult x lr`` (1e-3x).
- Deviation: the image backbone's learning rate factor is 0.1, not the original's 0.01: the original fine-tunes an
  ImageNet-pretrained ConvNeXtV2, ours is trained from scratch (no weights can be downloaded) and barely moves at
  0.01.
- Deviation: base learning rate 1e-4 at batch 2 (the original 7e-5 at batch 16 over 2 GPUs); a larger rate at our
  small batch converged faster in the overfit probes.
- Deviation (convergence aid, ``init_refs_from_data``): the decoder's learned reference points start at truth centres
  drawn from the training set (jittered) instead of U(0, 1) over the whole range; they remain learned parameters.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from perception.data.detection import (
    DetectionDataset,
    class_balanced_indices,
    collate_detection,
    frame_classes,
    select_targets,
)
from perception.detection.checkpoint import export_weights, load_checkpoint, save_checkpoint
from perception.detection.detector import Detector

CHECKPOINT = "checkpoint.pt"  # latest state (resume from it)
BEST = "best.pt"  # weights of the best validation score so far
LOG = "log.csv"  # one row per logged step: every loss term, the learning rates, timings
EVAL_LOG = "val.jsonl"  # one JSON object per validation


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 6000  # optimiser steps
    batch_size: int = 2  # frames per step
    lr: float = 1e-4  # base learning rate (AdamW); the schedule multiplies it
    image_backbone_lr_mult: float = 0.1  # the image backbone's factor (see the module docstring)
    weight_decay: float = 0.01
    grad_clip: float = 35.0  # max gradient norm
    warmup: float = 4 / 30  # fraction of the steps over which the lr rises to its peak
    peak_mult: float = 6.0  # peak lr / lr
    final_mult: float = 1e-3  # final lr / lr
    dn_off: float = 1 / 3  # fraction of the steps at the end trained without denoising queries
    class_balanced: bool = True  # CBGS epochs (else plain shuffles)
    init_refs_from_data: bool = True  # reference points from training-set truth centres
    eval_every: int = 1000  # steps between validations (0: only at the end)
    checkpoint_every: int = 200  # steps between checkpoints
    log_every: int = 10  # steps between CSV rows
    seed: int = 0  # the one seed: parameters, data order, augmentation, denoising, dropout
    threads: int = 1  # torch intra-op threads
    select_metric: str = "bev_map"  # key of the evaluator's result that picks best.pt (higher is better)

    def validate(self) -> TrainConfig:
        for name in ("steps", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "peak_mult", "final_mult", "image_backbone_lr_mult"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TrainConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("warmup", "dn_off"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be in [0, 1), got {getattr(self, name)}")
        return self


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Cyclic cosine: 1 -> peak_mult over the warm-up fraction, then peak_mult -> final_mult (cosine both ways)."""
    t = min(max(step / max(cfg.steps, 1), 0.0), 1.0)
    if t < cfg.warmup:
        u = t / cfg.warmup
        return 1.0 + (cfg.peak_mult - 1.0) * (1.0 - math.cos(math.pi * u)) / 2.0
    u = (t - cfg.warmup) / max(1.0 - cfg.warmup, 1e-12)
    return cfg.final_mult + (cfg.peak_mult - cfg.final_mult) * (1.0 + math.cos(math.pi * u)) / 2.0


def param_groups(model: torch.nn.Module, cfg: TrainConfig) -> list[dict]:
    """Two AdamW groups: the image backbone at ``image_backbone_lr_mult`` x lr, everything else at lr. Norms and
    biases carry no weight decay."""
    groups = {(b, d): [] for b in (True, False) for d in (True, False)}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        backbone = name.startswith("image.") and not name.startswith("image.fpn")
        decay = p.ndim > 1 and "norm" not in name
        groups[(backbone, decay)].append(p)
    out = []
    for (backbone, decay), params in groups.items():
        if params:
            mult = cfg.image_backbone_lr_mult if backbone else 1.0
            out.append(
                {
                    "params": params,
                    "lr_mult": mult,
                    "weight_decay": cfg.weight_decay if decay else 0.0,
                    "name": ("backbone" if backbone else "main") + ("" if decay else "_no_decay"),
                }
            )
    return out


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig, fused: bool = True) -> torch.optim.AdamW:
    """AdamW over :func:`param_groups`. ``fused``: torch's single-kernel AdamW (28 -> 7 ms per step for
    ``wheelchair_cpu`` on one CPU thread, the same update as the per-tensor loop; tested against it)."""
    return torch.optim.AdamW(param_groups(model, cfg), lr=cfg.lr, fused=fused)


def epoch_order(dataset: DetectionDataset, classes: list[np.ndarray], epoch: int, cfg: TrainConfig) -> np.ndarray:
    """Item indices of one epoch, a function of (seed, epoch) only (so a resumed run continues the same order)."""
    rng = np.random.default_rng([cfg.seed, 7, epoch])
    if cfg.class_balanced:
        return class_balanced_indices(classes, rng)
    return rng.permutation(len(dataset))


def init_reference_points(detector: Detector, dataset: DetectionDataset, seed: int, jitter: float = 0.5) -> int:
    """Set the decoder's reference points to training truth centres (normalised, jittered by ``jitter`` m); queries
    beyond the number of centres keep their U(0, 1) start. Returns the number of points set."""
    cfg = detector.cfg
    r = np.asarray(cfg.voxel.point_range)
    centres = []
    for k in range(len(dataset)):
        truth = dataset.truth(k)
        b = np.asarray(truth.boxes).reshape(-1, 7)[select_targets(truth, dataset.cfg)]
        inside = (b[:, 0] >= r[0]) & (b[:, 0] < r[3]) & (b[:, 1] >= r[1]) & (b[:, 1] < r[4])
        centres.append(b[inside, :3])
    pts = np.concatenate(centres) if centres else np.zeros((0, 3))
    if len(pts) == 0:
        return 0
    rng = np.random.default_rng([seed, 11])
    n = min(cfg.decoder.num_queries, len(pts))
    pick = pts[rng.choice(len(pts), size=n, replace=False)]
    pick[:, :2] += rng.uniform(-jitter, jitter, size=(n, 2))
    ref = np.clip((pick - r[:3]) / (r[3:] - r[:3]), 0.01, 0.99)
    with torch.no_grad():
        detector.model.decoder.ref_points.weight[:n] = torch.as_tensor(ref, dtype=torch.float32)
    return n


def train_step(detector: Detector, opt, batch, cfg: TrainConfig, step: int, generator) -> dict[str, float]:
    """One optimiser step; returns every loss term, the gradient norm and the learning rate."""
    factor = lr_factor(step, cfg)
    for g in opt.param_groups:
        g["lr"] = cfg.lr * factor * g["lr_mult"]
    denoising = step < cfg.steps * (1.0 - cfg.dn_off)
    losses = detector.forward_train(batch, generator, denoising=denoising)
    opt.zero_grad(set_to_none=True)
    losses["loss"].backward()
    gnorm = torch.nn.utils.clip_grad_norm_(detector.model.parameters(), cfg.grad_clip)
    opt.step()
    out = {k: float(v.detach()) for k, v in losses.items()}
    out["grad_norm"] = float(gnorm)
    out["lr"] = cfg.lr * factor
    out["denoising"] = float(denoising)
    return out


def _rng_state(gen: torch.Generator) -> dict:
    return {"torch": torch.get_rng_state(), "generator": gen.get_state()}


def _set_rng_state(state: dict, gen: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    gen.set_state(state["generator"])


def train(
    detector: Detector,
    train_set: DetectionDataset,
    out: Path,
    cfg: TrainConfig,
    evaluate: Callable[[Detector], dict[str, float]] | None = None,
    resume: bool = False,
    progress: bool = True,
    meta: dict | None = None,
) -> dict:
    """Train ``detector`` on ``train_set``; write checkpoints, logs and ``best.pt`` under ``out``.

    ``evaluate(detector) -> {name: value}`` runs every ``eval_every`` steps and at the end (its
    ``cfg.select_metric`` picks ``best.pt``). With ``resume`` the run continues from ``out/checkpoint.pt``: the
    same config is required, and model, optimiser, step, data position and RNG states are restored. Returns a summary.
    """
    cfg = cfg.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    ckpt_path = out / CHECKPOINT
    if not resume and ckpt_path.exists():
        raise ValueError(f"{ckpt_path}: a run is already there; pass resume to continue it or choose another --out")
    gen = torch.Generator().manual_seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    opt = make_optimizer(detector.model, cfg)
    classes = frame_classes(train_set)
    step, epoch, pos, best, wall_before = 0, 0, 0, {"value": -math.inf, "step": -1}, 0.0
    if resume and ckpt_path.exists():
        blob = load_checkpoint(ckpt_path, detector.cfg)
        saved_cfg = blob.get("train_config", {})
        if saved_cfg != dataclasses.asdict(cfg):
            diff = [
                k
                for k in sorted(set(saved_cfg) | set(dataclasses.asdict(cfg)))
                if saved_cfg.get(k) != dataclasses.asdict(cfg).get(k)
            ]
            raise ValueError(f"{ckpt_path}: trained with another TrainConfig (differs in {', '.join(diff)})")
        detector.model.load_state_dict(blob["model"])
        opt.load_state_dict(blob["optimizer"])
        step, epoch, pos, best = blob["step"], blob["epoch"], blob["position"], blob["best"]
        wall_before = blob.get("wall_s", 0.0)
        _set_rng_state(blob["rng"], gen)
    elif cfg.init_refs_from_data:
        init_reference_points(detector, train_set, cfg.seed)
    order = epoch_order(train_set, classes, epoch, cfg)
    log_fields: list[str] | None = None
    log_file = open(out / LOG, "a", newline="")  # noqa: SIM115 (closed in finally)
    writer = None
    t_start = time.perf_counter()

    def wall() -> float:
        return wall_before + time.perf_counter() - t_start

    def save(at_step: int) -> None:
        save_checkpoint(
            ckpt_path,
            detector.cfg,
            {
                "model": detector.model.state_dict(),
                "optimizer": opt.state_dict(),
                "step": at_step,
                "epoch": epoch,
                "position": pos,
                "best": best,
                "rng": _rng_state(gen),
                "train_config": dataclasses.asdict(cfg),
                "wall_s": wall(),
            },
        )

    def validate(at_step: int) -> dict:
        nonlocal best
        t0 = time.perf_counter()
        result = evaluate(detector)
        record = {"step": at_step, "wall_s": round(wall(), 1), "eval_s": round(time.perf_counter() - t0, 1), **result}
        with open(out / EVAL_LOG, "a") as fh:
            fh.write(json.dumps(record) + "\n")
        value = float(result.get(cfg.select_metric, -math.inf))
        if value > best["value"]:
            best = {"value": value, "step": at_step}
            export_weights(
                out / BEST,
                detector.cfg,
                detector.model,
                {**(meta or {}), "step": at_step, "val": result, "train_config": dataclasses.asdict(cfg)},
            )
        return record

    bar = None
    if progress:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        bar = Progress(
            TextColumn("train UniMT"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        bar.start()
        task = bar.add_task("train", total=cfg.steps, completed=step, info="")
    last_eval: dict = {}
    smooth = None
    try:
        while step < cfg.steps:
            if pos + cfg.batch_size > len(order):
                epoch, pos = epoch + 1, 0
                order = epoch_order(train_set, classes, epoch, cfg)
            train_set.set_epoch(epoch)
            t0 = time.perf_counter()
            samples = [train_set[int(k)] for k in order[pos : pos + cfg.batch_size]]
            batch = collate_detection(samples)
            t1 = time.perf_counter()
            row = train_step(detector, opt, batch, cfg, step, gen)
            t2 = time.perf_counter()
            pos += cfg.batch_size
            step += 1
            smooth = row["loss"] if smooth is None else 0.98 * smooth + 0.02 * row["loss"]
            if step % cfg.log_every == 0 or step == cfg.steps:
                row = {
                    "step": step,
                    "epoch": epoch,
                    "wall_s": round(wall(), 2),
                    "data_s": round(t1 - t0, 4),
                    "step_s": round(t2 - t1, 4),
                    **row,
                }
                if writer is None:
                    log_fields = list(row)
                    writer = csv.DictWriter(log_file, fieldnames=log_fields, extrasaction="ignore")
                    if log_file.tell() == 0:
                        writer.writeheader()
                writer.writerow(row)
                log_file.flush()
            if cfg.eval_every and evaluate is not None and step % cfg.eval_every == 0 and step < cfg.steps:
                last_eval = validate(step)
            if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                save(step)
            if bar is not None:
                shown = f"loss {smooth:.3f}" + (
                    f"  val {cfg.select_metric} {last_eval.get(cfg.select_metric, float('nan')):.3f}"
                    if last_eval
                    else ""
                )
                bar.update(task, completed=step, info=shown)
        if evaluate is not None:
            last_eval = validate(step)
            save(step)
    finally:
        if bar is not None:
            bar.stop()
        log_file.close()
    if evaluate is None:  # no validation: the last weights are the ones shipped
        export_weights(
            out / BEST,
            detector.cfg,
            detector.model,
            {**(meta or {}), "step": step, "train_config": dataclasses.asdict(cfg)},
        )
    return {"steps": step, "epochs": epoch + 1, "wall_s": wall(), "best": best, "last_eval": last_eval}
