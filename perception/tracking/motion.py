"""Constant-velocity Kalman filter on ``[x, y, z, l, w, h, yaw, vx, vy, vz]``, batched over all tracks.

The measurement is the box ``[x, y, z, l, w, h, yaw]`` (H selects the first 7 components), velocities are in m/s and
the prediction advances the centre by ``v * dt``. Every function takes and returns tensors of a batch of tracks on any
device; nothing is modified in place. ``perception.tracking.reference.ReferenceKalman`` is the per-object version.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from perception.tracking.config import KalmanConfig

STATE_DIM = 10
MEAS_DIM = 7
YAW = 6


def noise_tables(kalman: Sequence[KalmanConfig], dtype=torch.float64, device=None) -> dict[str, torch.Tensor]:
    """Per-class diagonals: ``p0`` (C, 10), ``q`` (C, 10), ``r`` (C, 7)."""

    def diag(meas: float, vel: float, n_vel: int) -> list[float]:
        return [meas] * MEAS_DIM + [vel] * n_vel

    p0 = [diag(k.init_var, k.init_vel_var, 3) for k in kalman]
    q = [diag(k.process_var, k.process_vel_var, 3) for k in kalman]
    r = [diag(k.measurement_var, 0.0, 0) for k in kalman]
    return {name: torch.tensor(v, dtype=dtype, device=device) for name, v in (("p0", p0), ("q", q), ("r", r))}


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap to (-pi, pi]."""
    wrapped = a - 2 * math.pi * torch.floor((a + math.pi) / (2 * math.pi))
    return torch.where(wrapped <= -math.pi, wrapped + 2 * math.pi, wrapped)


def kf_init(boxes: torch.Tensor, p0_diag: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """boxes (N, 7), p0_diag (N, 10) -> state (N, 10) with zero velocity, covariance (N, 10, 10)."""
    x = torch.cat([boxes, boxes.new_zeros((boxes.shape[0], 3))], dim=1)  # (N, 10)
    return x, torch.diag_embed(p0_diag)


def kf_predict(x: torch.Tensor, P: torch.Tensor, q_diag: torch.Tensor, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """x (T, 10), P (T, 10, 10), q_diag (T, 10), dt seconds -> predicted (x, P)."""
    F = torch.eye(STATE_DIM, dtype=x.dtype, device=x.device)
    F[0:3, 7:10] = torch.eye(3, dtype=x.dtype, device=x.device) * dt
    x_new = x @ F.T  # (T, 10)
    x_new = torch.cat([x_new[:, :YAW], wrap_angle(x_new[:, YAW : YAW + 1]), x_new[:, YAW + 1 :]], dim=1)
    P_new = F @ P @ F.T + torch.diag_embed(q_diag)  # (T, 10, 10)
    return x_new, P_new


def align_yaw(track_yaw: torch.Tensor, det_yaw: torch.Tensor) -> torch.Tensor:
    """Turn the track's yaw by pi where it points against the detection (|difference| > pi/2), as AB3DMOT does.

    A detector often confuses front and back; the box is the same, and without this the filter would average the
    two headings. Returns the corrected track yaw in (-pi, pi].
    """
    flip = wrap_angle(det_yaw - track_yaw).abs() > math.pi / 2
    return wrap_angle(track_yaw + math.pi * flip.to(track_yaw.dtype))


def kf_update(
    x: torch.Tensor, P: torch.Tensor, z: torch.Tensor, r_diag: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Correct (x (K, 10), P (K, 10, 10)) with measurements z (K, 7), noise r_diag (K, 7) -> posterior (x, P)."""
    yaw = align_yaw(x[:, YAW], z[:, YAW])
    x = torch.cat([x[:, :YAW], yaw[:, None], x[:, YAW + 1 :]], dim=1)
    innovation = z - x[:, :MEAS_DIM]  # (K, 7)
    innovation = torch.cat([innovation[:, :YAW], wrap_angle(innovation[:, YAW : YAW + 1])], dim=1)
    S = P[:, :MEAS_DIM, :MEAS_DIM] + torch.diag_embed(r_diag)  # (K, 7, 7)
    PHt = P[:, :, :MEAS_DIM]  # (K, 10, 7)
    gain = torch.linalg.solve(S, PHt.transpose(1, 2)).transpose(1, 2)  # (K, 10, 7) = P H^T S^-1 (S symmetric)
    x_new = x + (gain @ innovation[:, :, None])[:, :, 0]
    x_new = torch.cat([x_new[:, :YAW], wrap_angle(x_new[:, YAW : YAW + 1]), x_new[:, YAW + 1 :]], dim=1)
    P_new = P - gain @ P[:, :MEAS_DIM, :]  # (I - K H) P
    return x_new, P_new
