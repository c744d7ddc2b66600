"""Trajectory samples for RTMCT from sequences of ground truth (native sequences or any list of ``Truth``).

Tracks are the world-frame box centres of every track id; a window of ``obs_len + pred_len`` frames is cut at every
``stride``-th frame, and the RTMCT sampling rules (``perception.prediction.data``: current and previous slot and every
future slot known, no jump > 2 m, neighbours within the class radii, the robot as a neighbour class) turn it into
samples. Agents of classes the config does not predict are left out (they are not one of its neighbour classes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from perception.core.types import Truth
from perception.prediction.config import RTMCTConfig
from perception.prediction.data import TrajectorySamples, sample_targets, samples_from_window


@dataclass(frozen=True)
class TrackTable:
    """Positions of every agent of a sequence at every frame."""

    track_ids: np.ndarray  # (A,)
    labels: np.ndarray  # (A,) ObjectClass
    xy: np.ndarray  # (A, F, 2) world xy, m; NaN where the agent is absent (or not observed)
    robot_xy: np.ndarray  # (F, 2) world xy of the ego (LiDAR) frame, m
    timestamps: np.ndarray  # (F,) s


def track_table(truths: Sequence[Truth], min_points: int = 0) -> TrackTable:
    """Collect the world positions of every track id; with ``min_points`` > 0 a position counts as known only in
    frames where the agent has that many LiDAR hits (a perception-like view of the truth)."""
    ids = sorted({int(t) for tr in truths for t in tr.track_ids})
    col = {t: a for a, t in enumerate(ids)}
    F, A = len(truths), len(ids)
    xy = np.full((A, F, 2), np.nan)
    labels = np.full(A, -1, dtype=np.int64)
    for f, tr in enumerate(truths):
        seen = np.asarray(tr.num_points) >= min_points if min_points > 0 else np.ones(len(tr), dtype=bool)
        for k, tid in enumerate(np.asarray(tr.track_ids)):
            a = col[int(tid)]
            labels[a] = int(tr.labels[k])
            if seen[k]:
                xy[a, f] = tr.boxes_world[k, :2]
    robot = np.array([np.asarray(tr.ego_pose)[:2, 3] for tr in truths]).reshape(F, 2)
    ts = np.array([tr.timestamp for tr in truths], dtype=np.float64)
    return TrackTable(np.asarray(ids, dtype=np.int64), labels, xy, robot, ts)


def frame_step(timestamps: np.ndarray, dt: float, where: str = "sequence") -> int:
    """Frames between consecutive samples at the model's ``dt``; ValueError if the rates do not divide."""
    if len(timestamps) < 2:
        return 1
    frame_dt = float(np.median(np.diff(timestamps)))
    ratio = dt / frame_dt
    if frame_dt <= 0 or abs(ratio - round(ratio)) > 1e-3 or round(ratio) < 1:
        raise ValueError(f"{where}: frames every {frame_dt:.4f} s cannot be sampled at the model's dt = {dt} s")
    return int(round(ratio))


def trajectory_samples(
    truths: Sequence[Truth],
    cfg: RTMCTConfig,
    stride: int = 1,
    min_points: int = 0,
    scene: int = 0,
    with_robot: bool = True,
    where: str = "sequence",
) -> TrajectorySamples | None:
    """Samples of one sequence (None if no window has a valid target)."""
    table = track_table(truths, min_points)
    step = frame_step(table.timestamps, cfg.dt, where)
    keep = np.isin(table.labels, [int(c) for c in cfg.classes])
    xy, labels = table.xy[keep][:, ::step], table.labels[keep]
    robot = table.robot_xy[::step]
    if len(labels) == 0:
        return None
    cls = np.array([cfg.class_slot(int(lb)) for lb in labels], dtype=np.int64)
    span = cfg.obs_len + cfg.pred_len
    parts = []
    for t0 in range(0, xy.shape[1] - span + 1, stride):
        window = xy[:, t0 : t0 + span]  # (A, T, 2)
        targets = sample_targets(window, cfg.obs_len)
        s = samples_from_window(cfg, window, cls, targets, robot[t0 : t0 + span] if with_robot else None, scene)
        if s is not None:
            parts.append(s)
    return TrajectorySamples.concat(parts) if parts else None


def samples_from_sequences(
    sequences: Sequence, cfg: RTMCTConfig, stride: int = 1, min_points: int = 0
) -> TrajectorySamples:
    """Samples of many sequences (objects with ``truths()`` such as NativeSequence, or lists of Truth); ``scene`` is
    the sequence's position in the list."""
    parts = []
    for k, seq in enumerate(sequences):
        truths = seq.truths() if hasattr(seq, "truths") else list(seq)
        s = trajectory_samples(truths, cfg, stride, min_points, scene=k, where=str(getattr(seq, "path", k)))
        if s is not None:
            parts.append(s)
    if not parts:
        raise ValueError(
            f"no trajectory sample in {len(sequences)} sequences: every track is shorter than "
            f"obs_len + pred_len = {cfg.obs_len + cfg.pred_len} frames at dt = {cfg.dt} s"
        )
    return TrajectorySamples.concat(parts)


class TrajectoryDataset(torch.utils.data.Dataset):
    """Item ``i`` -> (obs, cls, nbr, nbr_cls, nbr_mask, fut) tensors of one sample (the RTMCT training inputs)."""

    def __init__(self, samples: TrajectorySamples):
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int):
        s = self.samples
        return tuple(torch.as_tensor(a[i]) for a in (s.obs, s.cls, s.nbr, s.nbr_cls, s.nbr_mask, s.fut))
