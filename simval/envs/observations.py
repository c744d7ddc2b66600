"""Observation types of the wheelchair environments. Each is two methods, as in HighwayEnv: ``space()`` gives the
gymnasium space, ``observe(env)`` fills it from the environment's current state. Positions are in the robot's base
frame (x forward, y left), metres."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces

from perception.core.classes import NUM_CLASSES

if TYPE_CHECKING:
    from simval.envs.wheelchair import WheelchairEnv


def to_robot_frame(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(..., 2) world xy, pose (x, y, yaw) -> (..., 2) in the robot frame."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(xy, dtype=np.float64) - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


class RobotObservation:
    """``robot`` (5,) [x m, y m, yaw rad, v m/s, omega rad/s] in the world frame; ``goal`` (3,) [dx, dy, distance] m
    in the robot frame."""

    def space(self) -> dict[str, spaces.Space]:
        return {
            "robot": spaces.Box(-np.inf, np.inf, (5,), np.float32),
            "goal": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        }

    def observe(self, env: WheelchairEnv) -> dict[str, np.ndarray]:
        r = env.loop.world.robot
        pose = np.array([r.x, r.y, r.yaw])
        g = to_robot_frame(env.loop.goal, pose)
        return {
            "robot": np.array([r.x, r.y, r.yaw, r.v, r.omega], dtype=np.float32),
            "goal": np.array([g[0], g[1], np.hypot(*g)], dtype=np.float32),
        }


class PredictionObservation:
    """The ``max_agents`` nearest tracked agents: ``trajs`` (M, K, T, 2) predicted positions (robot frame),
    ``scores`` (M, K) mode probabilities, ``classes`` (M,) ObjectClass, ``mask`` (M,) 1 where a slot holds an agent."""

    def __init__(self, max_agents: int, num_modes: int, pred_len: int):
        self.M, self.K, self.T = max_agents, num_modes, pred_len

    def space(self) -> dict[str, spaces.Space]:
        M, K, T = self.M, self.K, self.T
        return {
            "trajs": spaces.Box(-np.inf, np.inf, (M, K, T, 2), np.float32),
            "scores": spaces.Box(0.0, 1.0, (M, K), np.float32),
            "classes": spaces.Box(0, NUM_CLASSES - 1, (M,), np.int64),
            "mask": spaces.MultiBinary(M),
        }

    def observe(self, env: WheelchairEnv) -> dict[str, np.ndarray]:
        M, K, T = self.M, self.K, self.T
        out = {
            "trajs": np.zeros((M, K, T, 2), np.float32),
            "scores": np.zeros((M, K), np.float32),
            "classes": np.zeros(M, np.int64),
            "mask": np.zeros(M, np.int8),
        }
        pred, tracks = env.output.predictions, env.output.tracks
        if len(pred) == 0:
            return out
        r = env.loop.world.robot
        pose = np.array([r.x, r.y, r.yaw])
        order = np.argsort(np.hypot(tracks.boxes[:, 0] - r.x, tracks.boxes[:, 1] - r.y), kind="stable")[:M]
        n, k, t = len(order), min(K, pred.trajs.shape[1]), min(T, pred.trajs.shape[2])
        out["trajs"][:n, :k, :t] = to_robot_frame(pred.trajs[order, :k, :t], pose)
        out["scores"][:n, :k] = np.clip(pred.scores[order, :k], 0.0, 1.0)
        out["classes"][:n] = pred.labels[order]
        out["mask"][:n] = 1
        return out


class LidarObservation:
    """``lidar`` (P, 4) [x, y, z, intensity] of the last sweep in the LiDAR frame, the first ``max_points`` after a
    seeded shuffle, zero-padded; ``lidar_mask`` (P,) 1 for real points."""

    def __init__(self, max_points: int):
        self.P = max_points

    def space(self) -> dict[str, spaces.Space]:
        return {
            "lidar": spaces.Box(-np.inf, np.inf, (self.P, 4), np.float32),
            "lidar_mask": spaces.MultiBinary(self.P),
        }

    def observe(self, env: WheelchairEnv) -> dict[str, np.ndarray]:
        pts = env.frame.points
        lidar = np.zeros((self.P, 4), np.float32)
        mask = np.zeros(self.P, np.int8)
        if len(pts) > self.P:
            idx = np.random.default_rng([env.world_seed, env.steps]).choice(len(pts), self.P, replace=False)
            pts = pts[np.sort(idx)]
        lidar[: len(pts)] = pts[:, :4]
        mask[: len(pts)] = 1
        return {"lidar": lidar, "lidar_mask": mask}


class CameraObservation:
    """``camera`` (H, W, 3) uint8 RGB of the front camera (rendered every step)."""

    def __init__(self, height: int, width: int):
        self.H, self.W = height, width

    def space(self) -> dict[str, spaces.Space]:
        return {"camera": spaces.Box(0, 255, (self.H, self.W, 3), np.uint8)}

    def observe(self, env: WheelchairEnv) -> dict[str, np.ndarray]:
        images = env.frame.images
        if not images:
            return {"camera": np.zeros((self.H, self.W, 3), np.uint8)}
        return {"camera": np.ascontiguousarray(images[0], dtype=np.uint8)}
