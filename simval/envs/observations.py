"""Observation types of the wheelchair environments. Each is two methods, as in HighwayEnv: ``space()`` gives the
gymnasium spaces, ``observe(state)`` fills them from an ``EnvState``. Positions are in the robot's base frame
(x forward, y left), metres, unless noted.

Every space is bounded and float32 (or MultiBinary / uint8), so ``FlattenObservation`` gives one float32 vector.
Values outside a bound are clipped to it; the bounds are the limits of what a map can hold, not typical ranges.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from perception.core.classes import NUM_CLASSES
from simval.envs.state import EnvState, to_robot_frame

WORLD_LIMIT = 100.0  # m, |x| and |y| of world positions (every map lies within +-40 m)
RELATIVE_LIMIT = 2.0 * math.sqrt(2.0) * WORLD_LIMIT  # m, the largest offset between two points within WORLD_LIMIT


def _box(low, high) -> spaces.Box:
    return spaces.Box(np.asarray(low, np.float32), np.asarray(high, np.float32), dtype=np.float32)


def _clip(value: np.ndarray, box: spaces.Box) -> np.ndarray:
    return np.clip(np.asarray(value, np.float32), box.low, box.high)


class RobotObservation:
    """``robot`` (5,) [x m, y m, yaw rad, v m/s, omega rad/s] in the world frame: x, y in +-WORLD_LIMIT, yaw in
    [-pi, pi], v and omega within the wheelchair's limits; ``goal`` (3,) [dx m, dy m, distance m] in the robot frame,
    dx, dy in +-RELATIVE_LIMIT, distance in [0, RELATIVE_LIMIT]."""

    def __init__(self, max_speed: float, max_reverse: float, max_omega: float):
        w, r = WORLD_LIMIT, RELATIVE_LIMIT
        self.robot = _box([-w, -w, -math.pi, -max_reverse, -max_omega], [w, w, math.pi, max_speed, max_omega])
        self.goal = _box([-r, -r, 0.0], [r, r, r])

    def space(self) -> dict[str, spaces.Space]:
        return {"robot": self.robot, "goal": self.goal}

    def observe(self, state: EnvState) -> dict[str, np.ndarray]:
        x, y, yaw, v, omega = state.robot
        g = to_robot_frame(state.goal, state.robot[:3])
        wrapped = math.atan2(math.sin(yaw), math.cos(yaw))
        return {
            "robot": _clip([x, y, wrapped, v, omega], self.robot),
            "goal": _clip([g[0], g[1], math.hypot(g[0], g[1])], self.goal),
        }


class PredictionObservation:
    """The ``max_agents`` (M) tracked agents nearest the robot, nearest first: ``trajs`` (M, K, T, 2) their
    predicted positions (robot frame, +-RELATIVE_LIMIT) at T steps of ``dt`` after now (the shipped predictor:
    12 steps of 0.1 s, 0.1 .. 1.2 s ahead), ``scores`` (M, K) mode probabilities in [0, 1], ``classes`` (M, 3)
    one-hot ObjectClass (Pedestrian, Car, Cyclist), ``mask`` (M,) 1 where a slot holds an agent (empty slots: 0)."""

    def __init__(self, max_agents: int, num_modes: int, pred_len: int):
        self.M, self.K, self.T = max_agents, num_modes, pred_len

    def space(self) -> dict[str, spaces.Space]:
        M, K = self.M, self.K
        return {
            "trajs": spaces.Box(-RELATIVE_LIMIT, RELATIVE_LIMIT, (M, self.K, self.T, 2), np.float32),
            "scores": spaces.Box(0.0, 1.0, (M, K), np.float32),
            "classes": spaces.MultiBinary((M, NUM_CLASSES)),
            "mask": spaces.MultiBinary(M),
        }

    def observe(self, state: EnvState) -> dict[str, np.ndarray]:
        M, K, T = self.M, self.K, self.T
        out = {
            "trajs": np.zeros((M, K, T, 2), np.float32),
            "scores": np.zeros((M, K), np.float32),
            "classes": np.zeros((M, NUM_CLASSES), np.int8),
            "mask": np.zeros(M, np.int8),
        }
        pred, tracks = state.output.predictions, state.output.tracks
        if len(pred) == 0:
            return out
        order = nearest(tracks.boxes[:, :2], state.robot[:2], M)
        n, k, t = len(order), min(K, pred.trajs.shape[1]), min(T, pred.trajs.shape[2])
        xy = to_robot_frame(pred.trajs[order, :k, :t], state.robot[:3])  # (n, k, t, 2)
        out["trajs"][:n, :k, :t] = np.clip(xy, -RELATIVE_LIMIT, RELATIVE_LIMIT)
        out["scores"][:n, :k] = np.clip(pred.scores[order, :k], 0.0, 1.0)
        out["classes"][np.arange(n), pred.labels[order]] = 1
        out["mask"][:n] = 1
        return out


SPEED_LIMIT = 30.0  # m/s, |vx| and |vy| of a tracked agent (a car at 108 km/h)


class TrackObservation:
    """``agents`` (M, 4) [x m, y m, vx m/s, vy m/s] of the ``max_agents`` tracked agents nearest the robot, nearest
    first (the slots of ``PredictionObservation``), position and velocity in the robot frame; empty slots are zeros
    (``mask``). What an agent observes of the others without their predicted futures."""

    def __init__(self, max_agents: int):
        self.M = max_agents
        r, s = RELATIVE_LIMIT, SPEED_LIMIT
        self.box = _box(np.tile([-r, -r, -s, -s], (max_agents, 1)), np.tile([r, r, s, s], (max_agents, 1)))

    def space(self) -> dict[str, spaces.Space]:
        return {"agents": self.box}

    def observe(self, state: EnvState) -> dict[str, np.ndarray]:
        out = np.zeros((self.M, 4), np.float32)
        tracks = state.output.tracks
        if len(tracks) == 0:
            return {"agents": out}
        order = nearest(tracks.boxes[:, :2], state.robot[:2], self.M)
        yaw = state.robot[2]
        c, s = math.cos(yaw), math.sin(yaw)
        v = tracks.velocities[order, :2]
        out[: len(order), :2] = to_robot_frame(tracks.boxes[order, :2], state.robot[:3])
        out[: len(order), 2] = c * v[:, 0] + s * v[:, 1]
        out[: len(order), 3] = -s * v[:, 0] + c * v[:, 1]
        return {"agents": _clip(out, self.box)}


def nearest(xy: np.ndarray, robot_xy: np.ndarray, m: int) -> np.ndarray:
    """Indices of the (at most) ``m`` rows of ``xy`` (N, 2) nearest ``robot_xy``, nearest first (stable on ties)."""
    return np.argsort(np.hypot(xy[:, 0] - robot_xy[0], xy[:, 1] - robot_xy[1]), kind="stable")[:m]


class LidarObservation:
    """``lidar`` (P, 4) [x, y, z, intensity] of the last sweep in the LiDAR frame (x, y, z in +-max_range m,
    intensity in [0, 1]), the first ``max_points`` after a seeded shuffle, zero-padded; ``lidar_mask`` (P,) 1 for real
    points."""

    def __init__(self, max_points: int, max_range: float):
        self.P = max_points
        m = max_range
        self.lidar = _box(np.tile([-m, -m, -m, 0.0], (self.P, 1)), np.tile([m, m, m, 1.0], (self.P, 1)))

    def space(self) -> dict[str, spaces.Space]:
        return {"lidar": self.lidar, "lidar_mask": spaces.MultiBinary(self.P)}

    def observe(self, state: EnvState) -> dict[str, np.ndarray]:
        pts = state.frame.points
        lidar = np.zeros((self.P, 4), np.float32)
        mask = np.zeros(self.P, np.int8)
        if len(pts) > self.P:
            idx = np.random.default_rng([state.world_seed, state.step]).choice(len(pts), self.P, replace=False)
            pts = pts[np.sort(idx)]
        lidar[: len(pts)] = pts[:, :4]
        mask[: len(pts)] = 1
        return {"lidar": _clip(lidar, self.lidar), "lidar_mask": mask}


class CameraObservation:
    """``camera`` (H, W, 3) uint8 RGB of the front camera (rendered every step)."""

    def __init__(self, height: int, width: int):
        self.H, self.W = height, width

    def space(self) -> dict[str, spaces.Space]:
        return {"camera": spaces.Box(0, 255, (self.H, self.W, 3), np.uint8)}

    def observe(self, state: EnvState) -> dict[str, np.ndarray]:
        images = state.frame.images
        if not images:
            return {"camera": np.zeros((self.H, self.W, 3), np.uint8)}
        return {"camera": np.array(images[0], dtype=np.uint8)}
