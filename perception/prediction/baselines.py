"""Baselines in RTMCT's harness: constant velocity, and constant velocity with sampled headings (best-of-K)."""

from __future__ import annotations

import numpy as np


def constant_velocity(obs: np.ndarray, pred_len: int) -> np.ndarray:
    """(M, T_obs, 2) filled histories -> (M, 1, pred_len, 2): the last observed displacement repeated."""
    obs = np.asarray(obs, dtype=np.float64)
    v = obs[:, -1] - obs[:, -2]  # (M, 2) per frame
    steps = np.arange(1, pred_len + 1)[None, :, None]
    return (obs[:, -1][:, None] + steps * v[:, None])[:, None]


def constant_velocity_sampled(
    obs: np.ndarray, pred_len: int, k: int, rng: np.random.Generator, heading_std: float = 0.25
) -> tuple[np.ndarray, np.ndarray]:
    """Best-of-K constant velocity: mode 0 is the plain CV prediction, the others rotate the velocity by a heading drawn
    from N(0, heading_std) [rad] and scale the speed by a factor drawn from U(0.5, 1.5). Scores: uniform.

    Returns trajs (M, k, pred_len, 2) and scores (M, k).
    """
    obs = np.asarray(obs, dtype=np.float64)
    M = obs.shape[0]
    v = obs[:, -1] - obs[:, -2]  # (M, 2)
    dth = rng.normal(0.0, heading_std, size=(M, k))
    speed = rng.uniform(0.5, 1.5, size=(M, k))
    dth[:, 0], speed[:, 0] = 0.0, 1.0
    c, s = np.cos(dth), np.sin(dth)
    vk = np.stack([c * v[:, None, 0] - s * v[:, None, 1], s * v[:, None, 0] + c * v[:, None, 1]], axis=-1)
    vk = vk * speed[..., None]  # (M, k, 2)
    steps = np.arange(1, pred_len + 1)[None, None, :, None]
    trajs = obs[:, -1][:, None, None] + steps * vk[:, :, None]
    return trajs, np.full((M, k), 1.0 / k)
