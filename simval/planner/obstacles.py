"""Static obstacles of a map as oriented rectangles and circles in the world xy plane, with vectorised distances.

Read from a compiled MuJoCo model: the solid geoms of the world body (``conaffinity & 2``, the map convention: solid
geoms are obstacles for pedestrians and collide with the robot; ``ground`` geoms are seen by the sensors only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOLID_CONAFFINITY_BIT = 2  # maps mark their solid geoms with conaffinity 2


@dataclass(frozen=True)
class StaticObstacles:
    """Obstacles in world xy. Rectangles ``(R, 5) [x, y, half_x, half_y, yaw]``; circles ``(C, 3) [x, y, radius]``."""

    rects: np.ndarray  # (R, 5) m, m, m, m, rad
    circles: np.ndarray  # (C, 3) m

    @classmethod
    def empty(cls) -> StaticObstacles:
        return cls(np.zeros((0, 5)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.rects) + len(self.circles)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) world xy -> (...,) distance to the nearest obstacle surface (0 inside; inf with no obstacles)."""
        p = np.asarray(points, dtype=np.float64)
        out = np.full(p.shape[:-1], np.inf)
        if len(self.circles):
            d = p[..., None, :] - self.circles[:, :2]  # (..., C, 2)
            dc = np.linalg.norm(d, axis=-1) - self.circles[:, 2]
            out = np.minimum(out, np.maximum(dc, 0.0).min(axis=-1))
        if len(self.rects):
            out = np.minimum(out, rect_distance(p, self.rects).min(axis=-1))
        return out


def rect_distance(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """(..., 2) points, (..., R, 5) or (R, 5) rectangles [x, y, half_x, half_y, yaw] -> (..., R) distance (0 inside)."""
    d = points[..., None, :] - rects[..., :2]  # (..., R, 2)
    c, s = np.cos(rects[..., 4]), np.sin(rects[..., 4])
    lx = np.abs(d[..., 0] * c + d[..., 1] * s) - rects[..., 2]
    ly = np.abs(-d[..., 0] * s + d[..., 1] * c) - rects[..., 3]
    return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))


def obstacles_from_model(model, data=None, min_top: float = 0.15) -> StaticObstacles:
    """The solid world-body geoms of a MuJoCo model (boxes -> rectangles; cylinders, spheres, capsules -> circles).

    ``min_top`` (m): geoms whose top is below this height (kerbs, markings) are not obstacles. ``data`` gives the
    geom poses after ``mj_forward``; without it the model's ``geom_pos`` / ``geom_quat`` (world body: world frame).
    """
    import mujoco

    rects, circles = [], []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0 or not (int(model.geom_conaffinity[g]) & SOLID_CONAFFINITY_BIT):
            continue
        gtype = int(model.geom_type[g])
        size = model.geom_size[g]
        if data is not None:
            pos, mat = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
        else:
            pos = model.geom_pos[g]
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, model.geom_quat[g])
            mat = mat.reshape(3, 3)
        if gtype == mujoco.mjtGeom.mjGEOM_BOX:
            top = pos[2] + np.abs(mat[2]) @ size
            if top < min_top:
                continue
            rects.append([pos[0], pos[1], size[0], size[1], np.arctan2(mat[1, 0], mat[0, 0])])
        elif gtype in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
            if pos[2] + size[1] < min_top:
                continue
            circles.append([pos[0], pos[1], size[0]])
        elif gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
            if pos[2] + size[0] < min_top:
                continue
            circles.append([pos[0], pos[1], size[0]])
    return StaticObstacles(np.asarray(rects, dtype=np.float64).reshape(-1, 5),
                           np.asarray(circles, dtype=np.float64).reshape(-1, 3))
