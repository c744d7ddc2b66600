"""Distances to the map's static obstacles (``simval.world.social_force.Obstacles``, the world's own footprints of its
solid geoms and parked cars) and to oriented rectangles, vectorised over any leading shape."""

from __future__ import annotations

import numpy as np

from simval.world.social_force import Obstacles


def obstacle_distance(obstacles: Obstacles, points: np.ndarray) -> np.ndarray:
    """(..., 2) world xy -> (...,) distance to the nearest obstacle surface (0 inside; inf with no obstacles)."""
    p = np.asarray(points, dtype=np.float64)
    flat = p.reshape(-1, 2)
    if len(obstacles.boxes) + len(obstacles.circles) == 0 or len(flat) == 0:
        return np.full(p.shape[:-1], np.inf)
    dist, _ = obstacles.nearest(flat)  # (N, K + C)
    return dist.min(axis=1).reshape(p.shape[:-1])


def rect_distance(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """(..., 2) points, (..., R, 5) or (R, 5) rectangles [x, y, half_x, half_y, yaw] -> (..., R) distance (0 inside)."""
    d = points[..., None, :] - rects[..., :2]  # (..., R, 2)
    c, s = np.cos(rects[..., 4]), np.sin(rects[..., 4])
    lx = np.abs(d[..., 0] * c + d[..., 1] * s) - rects[..., 2]
    ly = np.abs(-d[..., 0] * s + d[..., 1] * c) - rects[..., 3]
    return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
