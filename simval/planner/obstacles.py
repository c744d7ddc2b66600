"""Distances to the map's static obstacles (``simval.world.social_force.Obstacles``, the world's own footprints of its
solid geoms and parked cars) and to oriented rectangles, vectorised over any leading shape."""

from __future__ import annotations

import numpy as np

from simval.world.social_force import Obstacles


def obstacle_distance(obstacles: Obstacles, points: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """(..., 2) world xy -> (...,) distance to the nearest obstacle surface (0 inside; inf with no obstacles).

    Distances only (``Obstacles.nearest`` also computes the push-out directions the social force needs), in chunks of
    ``chunk`` points to bound memory; tested against ``Obstacles.nearest``."""
    p = np.asarray(points, dtype=np.float64)
    flat = p.reshape(-1, 2)
    out = np.full(len(flat), np.inf)
    for s in range(0, len(flat), chunk):
        q = flat[s : s + chunk]
        if len(obstacles.boxes):
            out[s : s + chunk] = rect_distance(q, obstacles.boxes).min(axis=1)
        if len(obstacles.circles):
            c = obstacles.circles
            dc = np.hypot(q[:, None, 0] - c[:, 0], q[:, None, 1] - c[:, 1]) - c[:, 2]
            out[s : s + chunk] = np.minimum(out[s : s + chunk], np.maximum(dc, 0.0).min(axis=1))
    return out.reshape(p.shape[:-1])


def rect_distance(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """(..., 2) points, (..., R, 5) or (R, 5) rectangles [x, y, half_x, half_y, yaw] -> (..., R) distance (0 inside)."""
    d = points[..., None, :] - rects[..., :2]  # (..., R, 2)
    c, s = np.cos(rects[..., 4]), np.sin(rects[..., 4])
    lx = np.abs(d[..., 0] * c + d[..., 1] * s) - rects[..., 2]
    ly = np.abs(-d[..., 0] * s + d[..., 1] * c) - rects[..., 3]
    return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
