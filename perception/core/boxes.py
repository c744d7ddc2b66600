"""The one box convention of the project, and the geometry every module shares.

A box is a float array ``(N, 7) [x, y, z, l, w, h, yaw]``: centre (z is the box centre, not its bottom), length along
the heading, width, height, and yaw about +z from +x, wrapped to (-pi, pi]. Frames are right-handed with z up; the
ego / LiDAR frame has x forward and y left.

Functions accept numpy arrays (and, where noted, torch tensors) and never modify their inputs.
"""

from __future__ import annotations

import numpy as np

BOX_DIM = 7


def wrap_angle(a):
    """Wrap angles to (-pi, pi]. Works for numpy arrays, scalars and torch tensors."""
    two_pi = 2.0 * np.pi
    wrapped = a - two_pi * np.floor((a + np.pi) / two_pi)  # in [-pi, pi)
    # map -pi to +pi so the interval is (-pi, pi]
    return wrapped + two_pi * (wrapped <= -np.pi)


def check_boxes(boxes: np.ndarray, name: str = "boxes") -> np.ndarray:
    """Validate a box array: shape (N, 7), finite, positive sizes. Returns it as float64. Raises ValueError."""
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != BOX_DIM:
        raise ValueError(f"{name}: expected shape (N, 7) [x, y, z, l, w, h, yaw], got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name}: row {bad} is not finite: {arr[bad].tolist()}")
    if np.any(arr[:, 3:6] <= 0):
        bad = int(np.argwhere(arr[:, 3:6] <= 0)[0, 0])
        raise ValueError(f"{name}: row {bad} has a non-positive size (l, w, h) = {arr[bad, 3:6].tolist()}")
    return arr


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) -> (N, 4, 2) BEV corners, counter-clockwise starting at front-left."""
    boxes = np.asarray(boxes, dtype=np.float64)
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    hl, hw = boxes[:, 3] / 2.0, boxes[:, 4] / 2.0
    # local corners: front-left, rear-left, rear-right, front-right (counter-clockwise)
    lx = np.stack([hl, -hl, -hl, hl], axis=1)
    ly = np.stack([hw, hw, -hw, -hw], axis=1)
    x = boxes[:, 0:1] + c[:, None] * lx - s[:, None] * ly
    y = boxes[:, 1:2] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], axis=2)


def corners_3d(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) -> (N, 8, 3) corners: the 4 BEV corners at the bottom, then the same 4 at the top."""
    boxes = np.asarray(boxes, dtype=np.float64)
    bev = bev_corners(boxes)
    z0 = (boxes[:, 2] - boxes[:, 5] / 2.0)[:, None, None]
    z1 = (boxes[:, 2] + boxes[:, 5] / 2.0)[:, None, None]
    bottom = np.concatenate([bev, np.broadcast_to(z0, bev.shape[:2] + (1,))], axis=2)
    top = np.concatenate([bev, np.broadcast_to(z1, bev.shape[:2] + (1,))], axis=2)
    return np.concatenate([bottom, top], axis=1)


def transform_boxes(boxes: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Express boxes in another frame. ``T`` (4, 4) maps points of the boxes' frame into the target frame.

    The rotation of ``T`` is assumed to be a rotation about z (both frames z up), as between ego and world frames.
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    out = boxes.copy()
    out[:, :3] = boxes[:, :3] @ T[:3, :3].T + T[:3, 3]
    out[:, 6] = wrap_angle(boxes[:, 6] + np.arctan2(T[1, 0], T[0, 0]))
    return out


def points_in_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(P, >=3) points, (N, 7) boxes -> (P, N) bool mask of points inside each box (boundary included)."""
    pts = np.asarray(points, dtype=np.float64)[:, :3]
    boxes = np.asarray(boxes, dtype=np.float64)
    d = pts[:, None, :] - boxes[None, :, :3]  # (P, N, 3)
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    lx = d[..., 0] * c + d[..., 1] * s
    ly = -d[..., 0] * s + d[..., 1] * c
    eps = 1e-9
    return (
        (np.abs(lx) <= boxes[:, 3] / 2 + eps)
        & (np.abs(ly) <= boxes[:, 4] / 2 + eps)
        & (np.abs(d[..., 2]) <= boxes[:, 5] / 2 + eps)
    )


def pose_matrix(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """4x4 homogeneous transform for a translation and a rotation about +z."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, z]
    return T
