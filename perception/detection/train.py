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
- Convergence aid (``init_lidar_weights``, a LiDAR-only warm-up before fusion): the fusion model starts from the
  weights of its LiDAR-only ablation (``load_lidar_weights``), which trains ~4x faster a step on the CPU; the image
  backbone and the MME start fresh, and the decoder's fused output projection reads the LiDAR half as trained and
  the image half from zero.
"""

from __future__ import annotations

import contextlib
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
from perception.detection.checkpoint import export_weights, load_checkpoint, read_weights, save_checkpoint
from perception.detection.config import ablation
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
    # exponential moving average of the weights (0: off): validated and exported instead of the raw weights; the
    # decay ramps up as min(ema, (1 + step) / (10 + step)) so that the average forgets the initialisation early
    ema: float = 0.0

    def validate(self) -> TrainConfig:
        for name in ("steps", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "peak_mult", "final_mult", "image_backbone_lr_mult"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TrainConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("warmup", "dn_off", "ema"):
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


@dataclass
class _Position:
    """Where a run stands: what a checkpoint restores."""

    step: int = 0
    epoch: int = 0
    position: int = 0  # index into the epoch's order
    best: dict = dataclasses.field(default_factory=lambda: {"value": -math.inf, "step": -1})
    wall_before: float = 0.0  # seconds spent by earlier sessions of the run


def _restore(
    ckpt_path: Path, detector: Detector, opt, cfg: TrainConfig, gen: torch.Generator, ema: WeightAverage | None
) -> _Position:
    """Model, optimiser, RNG and position of ``ckpt_path``; refused when it was trained with another config."""
    blob = load_checkpoint(ckpt_path, detector.cfg)
    now = dataclasses.asdict(cfg)
    # fields added after the checkpoint was written: it was trained with their defaults
    saved = {**dataclasses.asdict(TrainConfig()), **blob.get("train_config", {})}
    if saved != now:
        diff = [k for k in sorted(set(saved) | set(now)) if saved.get(k) != now.get(k)]
        raise ValueError(f"{ckpt_path}: trained with another TrainConfig (differs in {', '.join(diff)})")
    detector.model.load_state_dict(blob["model"])
    opt.load_state_dict(blob["optimizer"])
    if ema is not None:
        ema.load(blob["ema"])
    _set_rng_state(blob["rng"], gen)
    return _Position(blob["step"], blob["epoch"], blob["position"], blob["best"], blob.get("wall_s", 0.0))


class _StepLog:
    """``log.csv``: one row per logged step, appended (a resumed run continues the file)."""

    def __init__(self, path: Path) -> None:
        self.file = open(path, "a", newline="")  # noqa: SIM115 (closed by close())
        self.writer: csv.DictWriter | None = None

    def write(self, row: dict) -> None:
        if self.writer is None:
            self.writer = csv.DictWriter(self.file, fieldnames=list(row), extrasaction="ignore")
            if self.file.tell() == 0:
                self.writer.writeheader()
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()


class _Bar:
    """The rich progress bar of a run (nothing when ``enabled`` is false)."""

    def __init__(self, enabled: bool, total: int, completed: int) -> None:
        self.progress = None
        if not enabled:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("train UniMT"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        self.progress.start()
        self.task = self.progress.add_task("train", total=total, completed=completed, info="")

    def update(self, step: int, loss: float, metric: str, last_eval: dict) -> None:
        if self.progress is None:
            return
        shown = f"loss {loss:.3f}"
        if last_eval:
            shown += f"  val {metric} {last_eval.get(metric, float('nan')):.3f}"
        self.progress.update(self.task, completed=step, info=shown)

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


class WeightAverage:
    """Exponential moving average of a model's floating-point state (parameters and normalisation statistics);
    integer buffers are copied. ``swapped()`` puts the average into the model for a validation or an export."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.model, self.decay = model, decay
        self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}

    def update(self, step: int) -> None:
        """After optimiser step ``step`` (1-based)."""
        d = min(self.decay, (1.0 + step) / (10.0 + step))
        with torch.no_grad():
            for k, v in self.model.state_dict().items():
                avg = self.state[k]
                if avg.is_floating_point():
                    avg.mul_(d).add_(v.detach(), alpha=1.0 - d)
                else:
                    avg.copy_(v)

    def load(self, state: dict[str, torch.Tensor]) -> None:
        for k, v in state.items():
            self.state[k].copy_(v)

    @contextlib.contextmanager
    def swapped(self):
        raw = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        self.model.load_state_dict(self.state)
        try:
            yield
        finally:
            self.model.load_state_dict(raw)


class _Run:
    """One training run's state and its outputs under ``out``: checkpoints, validations, the best weights."""

    def __init__(self, detector: Detector, opt, gen: torch.Generator, out: Path, cfg: TrainConfig, meta: dict | None):
        self.detector, self.opt, self.gen, self.out, self.cfg, self.meta = detector, opt, gen, out, cfg, meta or {}
        self.at = _Position()
        self.t_start = time.perf_counter()
        self.ema = WeightAverage(detector.model, cfg.ema) if cfg.ema > 0 else None

    def averaged(self):
        """The weights validated and exported: the moving average when the run keeps one, else the model's own."""
        return self.ema.swapped() if self.ema is not None else contextlib.nullcontext()

    def wall(self) -> float:
        return self.at.wall_before + time.perf_counter() - self.t_start

    def save(self) -> None:
        at = self.at
        save_checkpoint(
            self.out / CHECKPOINT,
            self.detector.cfg,
            {
                "model": self.detector.model.state_dict(),
                "optimizer": self.opt.state_dict(),
                "step": at.step,
                "epoch": at.epoch,
                "position": at.position,
                "best": at.best,
                "rng": _rng_state(self.gen),
                "train_config": dataclasses.asdict(self.cfg),
                "wall_s": self.wall(),
                **({"ema": self.ema.state} if self.ema is not None else {}),
            },
        )

    def export(self, extra: dict) -> None:
        meta = {**self.meta, "step": self.at.step, **extra, "train_config": dataclasses.asdict(self.cfg)}
        with self.averaged():
            export_weights(self.out / BEST, self.detector.cfg, self.detector.model, meta)

    def validate(self, evaluate: Callable[[Detector], dict[str, float]]) -> dict:
        """Run ``evaluate``, append it to ``val.jsonl``, and export ``best.pt`` when ``select_metric`` improved."""
        t0 = time.perf_counter()
        with self.averaged():
            result = evaluate(self.detector)
        record = {
            "step": self.at.step,
            "wall_s": round(self.wall(), 1),
            "eval_s": round(time.perf_counter() - t0, 1),
            **result,
        }
        with open(self.out / EVAL_LOG, "a") as fh:
            fh.write(json.dumps(record) + "\n")
        value = float(result.get(self.cfg.select_metric, -math.inf))
        if value > self.at.best["value"]:
            self.at.best = {"value": value, "step": self.at.step}
            self.export({"val": result})
        return record


def load_lidar_weights(model: torch.nn.Module, state: dict[str, torch.Tensor]) -> dict[str, int]:
    """Load a LiDAR-only model's ``state`` into the fusion ``model`` of the same base config, in place.

    Every LiDAR-only parameter has its namesake in the fusion model; those of the same shape are copied. MDA's output
    projection reads ``[image, LiDAR]`` features in the fusion model (2d inputs) and LiDAR features alone in the
    LiDAR-only one (d): its LiDAR columns and bias are copied and the image columns set to zero, so that the decoder
    starts from what the LiDAR-only model computes. The rest (image backbone, MME) keeps its initialisation.
    Returns counts of copied, widened and fresh tensors."""
    own = model.state_dict()
    counts = {"copied": 0, "widened": 0, "fresh": 0}
    with torch.no_grad():
        for name, value in state.items():
            if name not in own:
                raise ValueError(f"load_lidar_weights: {name!r} is not a parameter of the fusion model")
            target = own[name]
            if target.shape == value.shape:
                target.copy_(value)
                counts["copied"] += 1
            elif name.endswith("cross.out_proj.weight") and target.shape == (value.shape[0], 2 * value.shape[1]):
                d = value.shape[1]
                target[:, :d] = 0.0  # image features (concatenated first)
                target[:, d:] = value
                counts["widened"] += 1
            else:
                raise ValueError(
                    f"load_lidar_weights: {name!r} has shape {tuple(value.shape)}, the fusion model "
                    f"{tuple(target.shape)}"
                )
    counts["fresh"] = len(own) - counts["copied"] - counts["widened"]
    return counts


def train(
    detector: Detector,
    train_set: DetectionDataset,
    out: Path,
    cfg: TrainConfig,
    evaluate: Callable[[Detector], dict[str, float]] | None = None,
    resume: bool = False,
    progress: bool = True,
    meta: dict | None = None,
    init_weights: Path | None = None,
    init_lidar_weights: Path | None = None,
) -> dict:
    """Train ``detector`` on ``train_set``; write checkpoints, logs and ``best.pt`` under ``out``.

    ``evaluate(detector) -> {name: value}`` runs every ``eval_every`` steps and at the end (its
    ``cfg.select_metric`` picks ``best.pt``). With ``resume`` the run continues from ``out/checkpoint.pt``: the
    same config is required, and model, optimiser, step, data position and RNG states are restored. ``init_weights``
    (a weights file or checkpoint of the same config) warm-starts a new run from its parameters, with a fresh
    optimiser and schedule (a warm restart of the cyclic schedule); its reference points are kept.
    ``init_lidar_weights`` (weights of this config's LiDAR-only ablation) starts a fusion run from them
    (``load_lidar_weights``), reference points included. Returns a summary.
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
    run = _Run(detector, make_optimizer(detector.model, cfg), gen, out, cfg, meta)
    classes = frame_classes(train_set)
    if resume and ckpt_path.exists():
        run.at = _restore(ckpt_path, detector, run.opt, cfg, gen, run.ema)
    elif init_weights is not None:
        _, state, _ = read_weights(init_weights, detector.cfg)
        detector.model.load_state_dict(state)
    elif init_lidar_weights is not None:
        if not detector.cfg.use_camera:
            raise ValueError(
                f"{init_lidar_weights}: a LiDAR-only warm-up initialises a fusion model; this is LiDAR-only"
            )
        _, state, _ = read_weights(init_lidar_weights, ablation(detector.cfg, lidar_only=True))
        load_lidar_weights(detector.model, state)
    elif cfg.init_refs_from_data:
        init_reference_points(detector, train_set, cfg.seed)
    if run.ema is not None and not (resume and ckpt_path.exists()):
        run.ema = WeightAverage(detector.model, cfg.ema)  # the average starts from the initialised weights
    at = run.at
    order = epoch_order(train_set, classes, at.epoch, cfg)
    log = _StepLog(out / LOG)
    bar = _Bar(progress, cfg.steps, at.step)
    last_eval: dict = {}
    smooth = None
    try:
        while at.step < cfg.steps:
            if at.position + cfg.batch_size > len(order):
                at.epoch, at.position = at.epoch + 1, 0
                order = epoch_order(train_set, classes, at.epoch, cfg)
            train_set.set_epoch(at.epoch)
            t0 = time.perf_counter()
            batch = collate_detection([train_set[int(k)] for k in order[at.position : at.position + cfg.batch_size]])
            t1 = time.perf_counter()
            row = train_step(detector, run.opt, batch, cfg, at.step, gen)
            at.position += cfg.batch_size
            at.step += 1
            if run.ema is not None:
                run.ema.update(at.step)
            t2 = time.perf_counter()
            smooth = row["loss"] if smooth is None else 0.98 * smooth + 0.02 * row["loss"]
            if at.step % cfg.log_every == 0 or at.step == cfg.steps:
                timing = {"wall_s": round(run.wall(), 2), "data_s": round(t1 - t0, 4), "step_s": round(t2 - t1, 4)}
                log.write({"step": at.step, "epoch": at.epoch, **timing, **row})
            if cfg.eval_every and evaluate is not None and at.step % cfg.eval_every == 0 and at.step < cfg.steps:
                last_eval = run.validate(evaluate)
            if at.step % cfg.checkpoint_every == 0 or at.step == cfg.steps:
                run.save()
            bar.update(at.step, smooth, cfg.select_metric, last_eval)
        if evaluate is not None:
            last_eval = run.validate(evaluate)
            run.save()
    finally:
        bar.stop()
        log.close()
    if evaluate is None:  # no validation: the last weights are the ones shipped
        run.export({})
    return {"steps": at.step, "epochs": at.epoch + 1, "wall_s": run.wall(), "best": at.best, "last_eval": last_eval}
