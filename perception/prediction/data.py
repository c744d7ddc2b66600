"""Trajectory samples as arrays for training and evaluation, built from per-frame agent tracks.

A :class:`TrajectorySamples` holds normalised inputs (as :class:`~perception.prediction.preprocess.AgentBatch`) and
the normalised ground-truth futures of many agents, from any source (ETH/UCY windows, simulator truth). Sample rule
(seed facts): an agent is a sample at a frame when its current position, the one before (T_min = 2) and all
``pred_len`` future positions are known.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from perception.prediction.config import RTMCTConfig
from perception.prediction.preprocess import build_agent_batch, to_local

MAX_JUMP = 2.0  # metres per frame: tracks jumping more are dropped (seed facts)


@dataclass
class TrajectorySamples:
    obs: np.ndarray  # (N, T_obs, 2) float32, normalised
    fut: np.ndarray  # (N, T_pred, 2) float32, normalised ground truth
    cls: np.ndarray  # (N,) int64 class slot
    nbr: np.ndarray  # (N, K, T_obs, 2) float32, normalised, sentinel where missing
    nbr_cls: np.ndarray  # (N, K) int64
    nbr_mask: np.ndarray  # (N, K) bool
    origin: np.ndarray  # (N, 2) float64 world xy of the current position
    angle: np.ndarray  # (N,) float64 rad
    scene: np.ndarray  # (N,) int64 index of the source scene / file

    def __len__(self) -> int:
        return len(self.obs)

    def subset(self, idx) -> TrajectorySamples:
        return TrajectorySamples(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    @staticmethod
    def concat(parts: list[TrajectorySamples]) -> TrajectorySamples:
        if not parts:
            raise ValueError("TrajectorySamples.concat: no parts")
        return TrajectorySamples(
            **{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(parts[0])}
        )

    def save(self, path: Path) -> None:
        np.savez_compressed(path, **{f.name: getattr(self, f.name) for f in fields(self)})

    @staticmethod
    def load(path: Path) -> TrajectorySamples:
        with np.load(path) as z:
            missing = [f.name for f in fields(TrajectorySamples) if f.name not in z]
            if missing:
                raise ValueError(f"{path}: not a trajectory sample file (missing arrays {missing})")
            return TrajectorySamples(**{f.name: z[f.name] for f in fields(TrajectorySamples)})

    def tensors(self, idx=None, device: torch.device | str = "cpu") -> tuple[torch.Tensor, ...]:
        """(obs, cls, nbr, nbr_cls, nbr_mask, fut) as torch tensors (optionally a subset)."""
        s = self if idx is None else self.subset(idx)
        return tuple(torch.as_tensor(a, device=device) for a in (s.obs, s.cls, s.nbr, s.nbr_cls, s.nbr_mask, s.fut))


def samples_from_window(
    cfg: RTMCTConfig,
    window: np.ndarray,
    cls: np.ndarray,
    targets: np.ndarray,
    robot: np.ndarray | None = None,
    scene: int = 0,
) -> TrajectorySamples | None:
    """Samples of one window of ``obs_len + pred_len`` frames.

    window (A, T_obs + T_pred, 2) world xy with NaN where unknown, cls (A,) class slots, targets (A,) bool: which
    agents become samples (the others only serve as neighbours); robot (T_obs + T_pred, 2) or None.
    Returns None when there is no target.
    """
    To = cfg.obs_len
    targets = np.asarray(targets, dtype=bool)
    if not targets.any():
        return None
    obs_all = window[:, :To]
    seen = np.isfinite(obs_all).all(-1).any(-1)  # (A,) present in the observed part
    others = seen & ~targets
    extra = obs_all[others]
    extra_cls = cls[others]
    if robot is not None:
        extra = np.concatenate([extra, robot[None, :To]], axis=0)
        extra_cls = np.concatenate([extra_cls, [cfg.robot_slot]])
    b = build_agent_batch(cfg, obs_all[targets], cls[targets], extra, extra_cls)
    fut = to_local(window[targets, To:], b.origin, b.angle)
    n = len(b)
    return TrajectorySamples(
        obs=b.obs,
        fut=fut.astype(np.float32),
        cls=b.cls,
        nbr=b.nbr,
        nbr_cls=b.nbr_cls,
        nbr_mask=b.nbr_mask,
        origin=b.origin,
        angle=b.angle,
        scene=np.full(n, scene, dtype=np.int64),
    )


def sample_targets(window: np.ndarray, obs_len: int) -> np.ndarray:
    """(A, T_obs + T_pred, 2) -> (A,) bool: current, previous and every future position known, no jump > MAX_JUMP."""
    valid = np.isfinite(window).all(-1)  # (A, T)
    ok = valid[:, obs_len - 1] & valid[:, obs_len - 2] & valid[:, obs_len:].all(-1)
    step = np.linalg.norm(np.diff(window, axis=1), axis=-1)  # (A, T-1), NaN across gaps
    jump = np.nan_to_num(step, nan=0.0).max(axis=1, initial=0.0) > MAX_JUMP
    return ok & ~jump


def class_balanced_indices(cls: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One epoch of class-balanced oversampling: every class drawn as often as the largest one, shuffled.

    The largest class appears once per sample (a permutation); smaller classes are repeated whole and topped up
    without replacement.
    """
    cls = np.asarray(cls)
    classes, counts = np.unique(cls, return_counts=True)
    target = counts.max() if len(counts) else 0
    out = []
    for c in classes:
        idx = np.flatnonzero(cls == c)
        reps, rest = divmod(target, len(idx))
        out.append(np.concatenate([np.tile(idx, reps), rng.choice(idx, size=rest, replace=False)]))
    out = np.concatenate(out) if out else np.zeros(0, dtype=np.int64)
    return out[rng.permutation(len(out))]


def mirror(obs, nbr, fut):
    """Augmentation: reflect the normalised frame about the x axis (the earliest point stays on +x). Torch tensors.

    Sentinel neighbour slots stay sentinels (1e9 -> -1e9, which the reciprocal also maps to ~0).
    """
    flip = obs.new_tensor([1.0, -1.0])
    return obs * flip, nbr * flip, fut * flip


def samples_from_tracks(
    cfg: RTMCTConfig,
    xy: np.ndarray,
    labels: np.ndarray,
    robot_xy: np.ndarray | None = None,
    stride: int = 1,
    scene: int = 0,
    min_motion: float = 0.0,
) -> TrajectorySamples | None:
    """Samples of every window of a recorded sequence (e.g. simulator truth).

    xy (N, F, 2) world xy per agent and frame (NaN where absent), labels (N,) ``ObjectClass`` values, robot_xy (F, 2);
    windows start every ``stride`` frames. Agents of a class the config does not predict are dropped. Agents that move
    less than ``min_motion`` metres over a window (parked cars, waiting pedestrians) are neighbours only.
    """
    xy = np.asarray(xy, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.int64)
    if xy.ndim != 3 or xy.shape[-1] != 2 or len(labels) != len(xy):
        raise ValueError(f"samples_from_tracks: xy {xy.shape} / labels {labels.shape} are not (N, F, 2) / (N,)")
    known = np.isin(labels, [int(c) for c in cfg.classes])
    xy, labels = xy[known], labels[known]
    cls = np.array([cfg.class_slot(int(c)) for c in labels], dtype=np.int64)
    seq_len = cfg.obs_len + cfg.pred_len
    parts = []
    for s in range(0, xy.shape[1] - seq_len + 1, stride):
        win = xy[:, s : s + seq_len]
        targets = sample_targets(win, cfg.obs_len)
        if min_motion > 0:
            span = np.nanmax(win, axis=1) - np.nanmin(win, axis=1) if len(win) else np.zeros((0, 2))
            targets &= np.nan_to_num(np.hypot(span[:, 0], span[:, 1])) >= min_motion
        robot = None if robot_xy is None else robot_xy[s : s + seq_len]
        part = samples_from_window(cfg, win, cls, targets, robot, scene)
        if part is not None:
            parts.append(part)
    return TrajectorySamples.concat(parts) if parts else None


def truncate_histories(obs, nbr, fut, length, sentinel: float):
    """Augmentation for flexible-length histories (torch): keep only the last ``length[i]`` observed positions of
    sample ``i``, pad with the earliest kept one (as the pre-processing pads a short track) and re-normalise: rotate
    sample, neighbours and future so the new earliest point lies on +x. obs (B, T, 2), nbr (B, K, T, 2),
    fut (B, Tp, 2), length (B,) in [1, T]. Neighbour sentinels stay sentinels.
    """
    B, T = obs.shape[:2]
    first = (T - length).clamp(0, T - 1)  # (B,) index of the earliest kept slot
    t = torch.arange(T, device=obs.device)[None, :]  # (1, T)
    src = torch.maximum(t, first[:, None])  # (B, T): slots before `first` take its value
    obs = torch.gather(obs, 1, src[..., None].expand(-1, -1, 2))
    head = obs[:, 0]  # (B, 2) the new earliest point (the last one is still the origin)
    angle = torch.where(head.norm(dim=-1) > 1e-9, torch.atan2(head[:, 1], head[:, 0]), torch.zeros_like(head[:, 0]))
    c, s_ = torch.cos(angle), torch.sin(angle)
    rot = torch.stack([torch.stack([c, s_], -1), torch.stack([-s_, c], -1)], -2)  # (B, 2, 2) rotation by -angle

    def turn(x):  # (B, ..., 2)
        flat = x.reshape(B, -1, 2)
        return torch.einsum("bij,bnj->bni", rot, flat).reshape(x.shape)

    missing = nbr.abs() >= sentinel / 2  # (B, K, T, 2)
    nbr = torch.where(missing, nbr.new_tensor(sentinel), turn(torch.where(missing, torch.zeros_like(nbr), nbr)))
    return turn(obs), nbr, turn(fut)
