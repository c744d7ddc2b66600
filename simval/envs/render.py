"""A top-down RGB raster of the scene around the robot (numpy only, no OpenGL): static obstacles, true agent boxes,
tracked agents' most likely predicted trajectories, the robot and its goal."""

from __future__ import annotations

import numpy as np

from perception.core.types import Predictions, Truth
from simval.world.social_force import Obstacles

BACKGROUND = (235, 235, 230)
OBSTACLE = (120, 120, 120)
CLASS_COLOURS = ((220, 120, 40), (60, 90, 200), (40, 160, 80))  # Pedestrian, Car, Cyclist
PREDICTION = (200, 40, 160)
ROBOT = (20, 20, 20)
GOAL = (230, 30, 30)


def _fill_rects(img, gx, gy, rects, colour) -> None:
    """rects (R, 5) [x, y, half_x, half_y, yaw] world; gx, gy (H, W) world coordinates of the pixel centres."""
    for x, y, hx, hy, yaw in rects:
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = gx - x, gy - y
        inside = (np.abs(dx * c + dy * s) <= hx) & (np.abs(-dx * s + dy * c) <= hy)
        img[inside] = colour


def _fill_circles(img, gx, gy, circles, colour) -> None:
    for x, y, r in circles:
        img[(gx - x) ** 2 + (gy - y) ** 2 <= r * r] = colour


def bev_image(
    robot: np.ndarray,
    goal: np.ndarray,
    obstacles: Obstacles,
    truth: Truth,
    predictions: Predictions,
    size: int = 256,
    extent: float = 24.0,
    robot_radius: float = 0.6,
) -> np.ndarray:
    """(size, size, 3) uint8, north up, centred on ``robot`` (x, y, yaw), ``extent`` metres across."""
    res = extent / size
    cx, cy = float(robot[0]), float(robot[1])
    u = cx - extent / 2 + (np.arange(size) + 0.5) * res
    v = cy + extent / 2 - (np.arange(size) + 0.5) * res
    gx, gy = np.meshgrid(u, v)  # (H, W), row 0 at the top (north)
    img = np.empty((size, size, 3), np.uint8)
    img[:] = BACKGROUND
    _fill_rects(img, gx, gy, obstacles.boxes, OBSTACLE)
    _fill_circles(img, gx, gy, obstacles.circles, OBSTACLE)
    bw = truth.boxes_world
    for cls, colour in enumerate(CLASS_COLOURS):
        sel = bw[truth.labels == cls]
        rects = np.stack([sel[:, 0], sel[:, 1], sel[:, 3] / 2, sel[:, 4] / 2, sel[:, 6]], 1) if len(sel) else []
        _fill_rects(img, gx, gy, rects, colour)
    if len(predictions):
        best = predictions.scores.argmax(axis=1)
        pts = predictions.trajs[np.arange(len(best)), best].reshape(-1, 2)  # (M * T, 2)
        col = ((pts[:, 0] - (cx - extent / 2)) / res).astype(int)
        row = (((cy + extent / 2) - pts[:, 1]) / res).astype(int)
        ok = (col >= 0) & (col < size) & (row >= 0) & (row < size)
        img[row[ok], col[ok]] = PREDICTION
    _fill_circles(img, gx, gy, [(goal[0], goal[1], 0.3)], GOAL)
    _fill_circles(img, gx, gy, [(cx, cy, robot_radius)], ROBOT)
    nose = np.array([cx, cy]) + robot_radius * np.array([np.cos(robot[2]), np.sin(robot[2])])
    _fill_circles(img, gx, gy, [(nose[0], nose[1], 0.15)], GOAL)
    return img
