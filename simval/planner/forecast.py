"""What the planner knows of the other agents: their current boxes and predicted positions with mode scores."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.core.types import Predictions, Tracks


@dataclass(frozen=True)
class AgentForecast:
    """Agents in world xy. Positions include the current one at t = 0: ``trajs[:, :, 0]`` is the present."""

    trajs: np.ndarray  # (M, K, T + 1, 2) world xy, m; step 0 = now
    scores: np.ndarray  # (M, K) mode probabilities, rows sum to 1
    half_sizes: np.ndarray  # (M, 2) half length, half width, m
    yaws: np.ndarray  # (M,) current heading, rad (used while an agent stands still)
    labels: np.ndarray  # (M,) ObjectClass
    dt: float  # s between steps

    def __len__(self) -> int:
        return len(self.trajs)

    @classmethod
    def empty(cls, dt: float = 0.1) -> AgentForecast:
        return cls(np.zeros((0, 1, 1, 2)), np.zeros((0, 1)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64), dt)

    def positions_at(self, times: np.ndarray) -> np.ndarray:
        """(S,) times (s, from now) -> (M, K, S, 2) positions, linearly interpolated, held after the last step."""
        steps = self.trajs.shape[2]
        u = np.clip(np.asarray(times, dtype=np.float64) / self.dt, 0.0, steps - 1)
        i0 = np.floor(u).astype(np.int64)
        i1 = np.minimum(i0 + 1, steps - 1)
        w = (u - i0)[None, None, :, None]
        return self.trajs[:, :, i0] * (1.0 - w) + self.trajs[:, :, i1] * w

    def headings_at(self, times: np.ndarray, min_step: float = 0.05) -> np.ndarray:
        """(S,) times -> (M, K, S) heading of motion (rad); the current yaw where an agent moves less than ``min_step``
        metres per step."""
        d = np.diff(self.trajs, axis=2)  # (M, K, T, 2)
        moving = np.linalg.norm(d, axis=-1) > min_step
        h = np.where(moving, np.arctan2(d[..., 1], d[..., 0]), self.yaws[:, None, None])
        h = np.concatenate([h[:, :, :1], h], axis=2)  # (M, K, T + 1, 2): step 0 takes the first motion's heading
        steps = self.trajs.shape[2]
        idx = np.clip(np.round(np.asarray(times) / self.dt).astype(np.int64), 0, steps - 1)
        return h[:, :, idx]


def forecast_from(tracks: Tracks, predictions: Predictions, horizon_steps: int | None = None) -> AgentForecast:
    """Join tracks (current boxes, world frame) with their predictions by track id. Tracks without a prediction are
    held where they are (one mode)."""
    M = len(tracks)
    if M == 0:
        return AgentForecast.empty(predictions.dt)
    pred_index = {int(t): i for i, t in enumerate(predictions.track_ids)}
    K = predictions.trajs.shape[1] if len(predictions) else 1
    T = predictions.trajs.shape[2] if len(predictions) else 1
    if horizon_steps is not None:
        T = min(T, horizon_steps)
    now = tracks.boxes[:, :2]
    trajs = np.repeat(np.repeat(now[:, None, None, :], K, axis=1), T + 1, axis=2)  # (M, K, T + 1, 2)
    scores = np.zeros((M, K))
    scores[:, 0] = 1.0
    for m, tid in enumerate(tracks.track_ids):
        i = pred_index.get(int(tid))
        if i is None:
            continue
        trajs[m, :, 1:] = predictions.trajs[i, :, :T]
        scores[m] = predictions.scores[i]
    return AgentForecast(
        trajs=trajs,
        scores=scores,
        half_sizes=tracks.boxes[:, 3:5] / 2.0,
        yaws=tracks.boxes[:, 6].copy(),
        labels=np.asarray(tracks.labels, dtype=np.int64),
        dt=float(predictions.dt),
    )
