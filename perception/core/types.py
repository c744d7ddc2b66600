"""Data passed between the sensors, the perception stack and the scoring harness.

Arrays are numpy; the models convert to torch internally. Shapes are in the comments; boxes follow
``perception.core.boxes`` (``[x, y, z, l, w, h, yaw]``). ``Truth`` lives here rather than in simval because real-data
loaders (KITTI) produce it too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POINT_FIELDS = ("x", "y", "z", "intensity", "t_offset")


def _empty(shape, dtype=np.float64):
    return np.zeros(shape, dtype=dtype)


@dataclass
class CameraCalib:
    """Calibration of one camera relative to the LiDAR."""

    intrinsics: np.ndarray  # (3, 3) pixels
    lidar2cam: np.ndarray  # (4, 4) camera-from-LiDAR; camera frame x right, y down, z forward (OpenCV)
    width: int  # pixels
    height: int  # pixels

    @property
    def lidar2img(self) -> np.ndarray:
        """(4, 4) image-from-LiDAR: [u*d, v*d, d, 1] = lidar2img @ [x, y, z, 1]."""
        K = np.eye(4)
        K[:3, :3] = self.intrinsics
        return K @ self.lidar2cam


@dataclass
class Frame:
    """One synchronised sensor frame, simulated or real."""

    points: np.ndarray  # (N, 5) float32 [x, y, z, intensity, t_offset] in the LiDAR frame at `timestamp`
    images: list[np.ndarray] = field(default_factory=list)  # per camera (H, W, 3) uint8 RGB
    cameras: list[CameraCalib] = field(default_factory=list)  # per camera, same order as images
    ego_pose: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4) world-from-ego (ego = LiDAR frame)
    timestamp: float = 0.0  # seconds
    frame_index: int = 0
    sequence: str = ""

    @property
    def lidar2img(self) -> np.ndarray:
        """(C, 4, 4) stacked image-from-LiDAR matrices."""
        if not self.cameras:
            return np.zeros((0, 4, 4))
        return np.stack([c.lidar2img for c in self.cameras])


@dataclass
class Truth:
    """Ground truth of one frame. Boxes of agents that no sensor sees are kept and flagged, never dropped."""

    boxes: np.ndarray = field(default_factory=lambda: _empty((0, 7)))  # (N, 7) LiDAR/ego frame
    labels: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (N,) ObjectClass
    track_ids: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (N,)
    boxes_world: np.ndarray = field(default_factory=lambda: _empty((0, 7)))  # (N, 7) world frame
    velocities: np.ndarray = field(default_factory=lambda: _empty((0, 3)))  # (N, 3) world frame, m/s
    num_points: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (N,) LiDAR hits on the agent
    visible: np.ndarray = field(default_factory=lambda: _empty((0,)))  # (N,) camera visibility fraction in [0, 1]
    occlusion: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (N,) 0 visible .. 2 mostly hidden
    ego_pose: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4) world-from-ego
    timestamp: float = 0.0

    def __len__(self) -> int:
        return len(self.boxes)

    @property
    def unseen(self) -> np.ndarray:
        """(N,) bool: no LiDAR point and no camera visibility."""
        return (self.num_points == 0) & (self.visible <= 0)


@dataclass
class Detections:
    """Detector output in the ego/LiDAR frame."""

    boxes: np.ndarray = field(default_factory=lambda: _empty((0, 7)))  # (N, 7)
    scores: np.ndarray = field(default_factory=lambda: _empty((0,)))  # (N,) in [0, 1]
    labels: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (N,) ObjectClass

    def __len__(self) -> int:
        return len(self.boxes)


@dataclass
class Tracks:
    """Confirmed tracks of one frame, in the world frame."""

    boxes: np.ndarray = field(default_factory=lambda: _empty((0, 7)))  # (M, 7) world frame
    track_ids: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (M,)
    labels: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (M,)
    scores: np.ndarray = field(default_factory=lambda: _empty((0,)))  # (M,)
    velocities: np.ndarray = field(default_factory=lambda: _empty((0, 3)))  # (M, 3) world frame, m/s

    def __len__(self) -> int:
        return len(self.boxes)


@dataclass
class Predictions:
    """Predicted futures of tracked agents, world xy."""

    track_ids: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (M,)
    labels: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (M,)
    trajs: np.ndarray = field(default_factory=lambda: _empty((0, 0, 0, 2)))  # (M, K, T, 2) world xy, metres
    scores: np.ndarray = field(default_factory=lambda: _empty((0, 0)))  # (M, K), each row sums to 1
    dt: float = 0.1  # seconds between predicted steps

    def __len__(self) -> int:
        return len(self.track_ids)
