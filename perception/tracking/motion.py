"""Constant-velocity Kalman filter on ``[x, y, z, l, w, h, yaw, vx, vy, vz]``, batched over all tracks.

The measurement is the box ``[x, y, z, l, w, h, yaw]`` (H selects the first 7 components), velocities are in m/s and
the prediction advances the centre by ``v * dt``. With the diagonal initial covariance, process and measurement noise
of ``KalmanConfig``, the covariance keeps a fixed sparsity: each centre coordinate correlates only with its own
velocity, and l, w, h, yaw with nothing. The filter therefore stores, per track, the 13 numbers that can be non-zero,

    cov (T, 13) = [var(x, y, z, l, w, h, yaw) (7) | cov(x, vx), cov(y, vy), cov(z, vz) (3) | var(vx, vy, vz) (3)]

and runs the exact Kalman equations on them as elementwise tensor ops (no batched 10 x 10 matrix products or
solves). ``full_covariance`` rebuilds the 10 x 10 matrices; ``perception.tracking.reference.ReferenceKalman`` is the
textbook per-object filter with full matrices, and the tests check both give the same states and covariances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from perception.tracking.config import KalmanConfig

STATE_DIM = 10
MEAS_DIM = 7
COV_DIM = 13
YAW = 6


def noise_tables(kalman: Sequence[KalmanConfig], dtype=torch.float64, device=None) -> dict[str, torch.Tensor]:
    """Per-class tables: ``cov0`` (C, 13) initial covariance, ``q`` (C, 13) process noise, ``r`` (C, 7)."""
    cov0 = [[k.init_var] * MEAS_DIM + [0.0] * 3 + [k.init_vel_var] * 3 for k in kalman]
    q = [[k.process_var] * MEAS_DIM + [0.0] * 3 + [k.process_vel_var] * 3 for k in kalman]
    r = [[k.measurement_var] * MEAS_DIM for k in kalman]
    return {name: torch.tensor(v, dtype=dtype, device=device) for name, v in (("cov0", cov0), ("q", q), ("r", r))}


def full_covariance(cov: torch.Tensor) -> torch.Tensor:
    """(T, 13) -> (T, 10, 10) covariance matrices."""
    P = torch.diag_embed(torch.cat([cov[:, :MEAS_DIM], cov[:, 10:13]], dim=1))
    i = torch.arange(3, device=cov.device)
    P[:, i, i + 7] = cov[:, 7:10]
    P[:, i + 7, i] = cov[:, 7:10]
    return P


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap to (-pi, pi]."""
    wrapped = torch.remainder(a + math.pi, 2 * math.pi) - math.pi  # [-pi, pi)
    return torch.where(wrapped <= -math.pi, wrapped + 2 * math.pi, wrapped)


def to_filter(boxes: torch.Tensor, bottom: torch.Tensor) -> torch.Tensor:
    """Boxes (K, 7) -> measured components (K, 7): z lowered by h / 2 where ``bottom`` (K,) is set
    (``KalmanConfig.bottom_anchor``: the filter tracks the centre of the bottom face)."""
    z = boxes[:, 2] - torch.where(bottom, boxes[:, 5] * 0.5, 0.0)
    return torch.cat([boxes[:, :2], z[:, None], boxes[:, 3:7]], dim=1)


def from_filter(x7: torch.Tensor, bottom: torch.Tensor) -> torch.Tensor:
    """Inverse of ``to_filter``: measured components (K, 7) -> boxes (K, 7) with z at the box centre."""
    z = x7[:, 2] + torch.where(bottom, x7[:, 5] * 0.5, 0.0)
    return torch.cat([x7[:, :2], z[:, None], x7[:, 3:7]], dim=1)


def kf_init(boxes: torch.Tensor, cov0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """boxes (N, 7), initial covariances cov0 (N, 13) -> state (N, 10) with zero velocity, covariance (N, 13)."""
    return torch.cat([boxes, boxes.new_zeros((boxes.shape[0], 3))], dim=1), cov0


def kf_predict(x: torch.Tensor, cov: torch.Tensor, q: torch.Tensor, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """x (T, 10), cov (T, 13), process noise q (T, 13), dt seconds -> predicted (x, cov).

    ``x' = F x``, ``P' = F P F^T + Q`` with F moving the centre by ``dt`` times the velocity (the yaw is untouched).
    Per axis: ``pp' = pp + 2 dt pv + dt^2 vv``, ``pv' = pv + dt vv``, ``vv' = vv``, plus Q.
    """
    x_new = torch.cat([x[:, :3] + dt * x[:, 7:10], x[:, 3:]], dim=1)  # (T, 10)
    pp, pv, vv = cov[:, :3], cov[:, 7:10], cov[:, 10:13]
    centre = pp + (2 * dt) * pv + (dt * dt) * vv
    cov_new = torch.cat([centre, cov[:, 3:7], pv + dt * vv, vv], dim=1) + q
    return x_new, cov_new


def kf_update(
    x: torch.Tensor, cov: torch.Tensor, z: torch.Tensor, r: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Correct (x (K, 10), cov (K, 13)) with measurements z (K, 7), noise r (K, 7) -> posterior (x, cov).

    With the covariance's sparsity, ``S = H P H^T + R`` is diagonal and the gain of component i is
    ``K_i = P_ii / S_i`` (and ``cov(i, v_i) / S_i`` for the velocity of a centre coordinate); ``P' = (I - K H) P``.
    Yaw flips, as AB3DMOT: where the detection points against the track (|wrapped difference| > pi/2) the track is
    turned by pi first (a detector often confuses front and back; the box is the same, and without this the filter
    would average the two headings), so its yaw innovation is the wrapped difference minus pi towards zero.
    """
    diff = wrap_angle(z[:, YAW] - x[:, YAW])  # (K,)
    flip = (diff.abs() > math.pi / 2).to(x.dtype)
    innovation = torch.cat([z[:, :YAW] - x[:, :YAW], (diff - math.pi * torch.sign(diff) * flip)[:, None]], dim=1)
    pp, pv, vv = cov[:, :MEAS_DIM], cov[:, 7:10], cov[:, 10:13]
    s = pp + r  # (K, 7) innovation variances
    gain_p, gain_v = pp / s, pv / s[:, :3]  # (K, 7), (K, 3)
    meas = x[:, :MEAS_DIM] + gain_p * innovation
    yaw = wrap_angle(meas[:, YAW] + math.pi * flip)
    x_new = torch.cat([meas[:, :YAW], yaw[:, None], x[:, 7:10] + gain_v * innovation[:, :3]], dim=1)
    cov_new = torch.cat([pp - gain_p * pp, pv - gain_p[:, :3] * pv, vv - gain_v * pv], dim=1)
    return x_new, cov_new
