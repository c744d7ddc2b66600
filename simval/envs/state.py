"""What the observation types read: a snapshot of the environment after a reset or a step, and the robot-frame
transform. Below both ``observations`` and ``wheelchair`` (neither imports the other's module for it)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from perception.core.types import Frame
    from perception.pipeline import PipelineOutput


@dataclass(frozen=True)
class EnvState:
    robot: np.ndarray  # (5,) [x m, y m, yaw rad, v m/s, omega rad/s], world frame
    goal: np.ndarray  # (2,) goal xy, m, world frame
    frame: Frame  # the sensor frame of this step (no points or images without sensors)
    output: PipelineOutput  # tracks and predictions of this step
    world_seed: int  # the episode's world seed (drawn from the environment's np_random at reset)
    step: int  # steps since the reset


def to_robot_frame(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(..., 2) world xy, pose (x, y, yaw) -> (..., 2) in the robot frame (x forward, y left)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(xy, dtype=np.float64) - pose[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)
