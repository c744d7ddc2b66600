"""The analytic reference trajectories of RTMCT (before learning moves them).

Each of the ``7 x 7 = 49`` references has two stages of ``pred_len / 2`` steps, each stage one motion mode
``(speed, turn)``. A reference starts at the origin heading ``pi`` (the normalised agent moves toward -x) and per step
turns by ``pi / (2 * pred_len) * turn`` and then advances ``scale * speed`` along its heading. Index ``a * 7 + b`` is
the pair (first-half mode ``a``, second-half mode ``b``). With ``cfg.anchor`` the scale is 1 for every class (the model
multiplies by each agent's own speed).
"""

from __future__ import annotations

import numpy as np

from perception.prediction.config import MOTION_MODES, RTMCTConfig


def reference_trajectories(cfg: RTMCTConfig) -> np.ndarray:
    """(C, 49, pred_len, 2) float32 references for every class of ``cfg``, in the normalised frame (metres)."""
    modes = np.asarray(MOTION_MODES, dtype=np.float64)  # (7, 2)
    m, half, T = len(modes), cfg.pred_len // 2, cfg.pred_len
    first = np.repeat(np.arange(m), m)  # (49,) first-stage mode
    second = np.tile(np.arange(m), m)  # (49,) second-stage mode
    stage = (np.arange(T) >= half).astype(int)  # (T,) 0 then 1
    mode_per_step = np.where(stage[None, :] == 0, first[:, None], second[:, None])  # (49, T)
    speed = modes[mode_per_step, 0]  # (49, T)
    turn = modes[mode_per_step, 1]
    heading = np.pi + np.cumsum(np.pi / (2.0 * T) * turn, axis=1)  # (49, T), heading after each step's turn
    step = np.stack([np.cos(heading), np.sin(heading)], axis=-1) * speed[..., None]  # (49, T, 2) per unit scale
    unit = np.cumsum(step, axis=1)  # (49, T, 2)
    scales = _scales(cfg)  # (C,)
    return (scales[:, None, None, None] * unit[None]).astype(np.float32)


def reference_trajectories_loop(cfg: RTMCTConfig) -> np.ndarray:
    """Readable step-by-step version of :func:`reference_trajectories` (used by the tests)."""
    T, half = cfg.pred_len, cfg.pred_len // 2
    out = np.zeros((cfg.num_classes, len(MOTION_MODES) ** 2, T, 2), dtype=np.float32)
    for c, scale in enumerate(_scales(cfg)):
        for a, mode_a in enumerate(MOTION_MODES):
            for b, mode_b in enumerate(MOTION_MODES):
                x, y, heading = 0.0, 0.0, np.pi
                for t in range(T):
                    speed, turn = mode_a if t < half else mode_b
                    heading += np.pi / (2 * T) * turn
                    x += scale * speed * np.cos(heading)
                    y += scale * speed * np.sin(heading)
                    out[c, a * len(MOTION_MODES) + b, t] = (x, y)
    return out


def _scales(cfg: RTMCTConfig) -> np.ndarray:
    """(C,) metres per frame at speed factor 1: the class speed scales, or 1 for anchored references."""
    return np.ones(cfg.num_classes) if cfg.anchor else np.asarray(cfg.speed_scale, dtype=np.float64)
