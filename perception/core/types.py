"""Data passed between the sensors, the perception stack and the scoring harness.

Arrays are numpy; the models convert to torch internally. Shapes are in the comments; boxes follow
``perception.core.boxes`` (``[x, y, z, l, w, h, yaw]``). ``Truth`` lives here rather than in simval because real-data
loaders (KITTI) produce it too.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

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
    # OpenCV radial-tangential lens distortion [k1, k2, p1, p2, k3] of the image as delivered (zeros: a pinhole image)
    distortion: np.ndarray = field(default_factory=lambda: _empty((5,)))
    time_offset: float = 0.0  # s, this image's capture time minus Frame.timestamp, as the sensor driver stamps it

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


# Truth fields with one row per box
TRUTH_ROWS = (
    "boxes",
    "labels",
    "track_ids",
    "boxes_world",
    "velocities",
    "num_points",
    "visible",
    "occlusion",
    "truncation",
    "lidar_visible",
    "lidar_rays",
    "bbox2d",
)
# Truth fields that may be absent (older data, readers that cannot tell): their "unknown" value, dtype, trailing shape
TRUTH_UNKNOWN: dict[str, tuple[float, type, tuple[int, ...]]] = {
    "truncation": (np.nan, np.float64, ()),
    "lidar_visible": (np.nan, np.float64, ()),
    "lidar_rays": (-1, np.int64, ()),
    "bbox2d": (np.nan, np.float64, (4,)),
}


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
    # Fields added later: left out, they read as "unknown" (NaN, -1), never as a measured value (docs/sensors.md).
    truncation: np.ndarray = field(default_factory=lambda: _empty((0,)))  # (N,) share of the box outside camera 0's
    # image (KITTI's definition, 0 inside .. 1 outside or behind the camera); NaN unknown
    lidar_visible: np.ndarray = field(default_factory=lambda: _empty((0,)))  # (N,) share of the LiDAR rays that would
    # hit the agent alone which return from it (0 when none would: see lidar_rays); NaN unknown
    lidar_rays: np.ndarray = field(default_factory=lambda: _empty((0,), np.int64))  # (N,) rays that would hit the
    # agent alone (lidar_visible's denominator; 0: no ray reaches it); -1 unknown
    bbox2d: np.ndarray = field(default_factory=lambda: _empty((0, 4)))  # (N, 4) [u0, v0, u1, v1] tight extent of the
    # agent's visible pixels in camera 0's image (the segmentation render; pixel indices, as KITTI's 2-D boxes), the
    # pinhole image before lens distortion; NaN when no pixel of it is visible, or unknown
    camera_time_offset: float = 0.0  # s, camera 0's true capture time minus `timestamp` (<= 0)

    def __post_init__(self) -> None:
        n = len(self.boxes)
        for name, (unknown, dtype, trail) in TRUTH_UNKNOWN.items():
            if n and len(getattr(self, name)) == 0:  # not given: unknown for every box
                setattr(self, name, np.full((n, *trail), unknown, dtype=dtype))

    def __len__(self) -> int:
        return len(self.boxes)

    def select(self, keep: np.ndarray) -> Truth:
        """The boxes ``keep`` ((N,) bool mask or indices) with every per-box field (``TRUTH_ROWS``)."""
        n = len(self)
        rows = {}
        for name in TRUTH_ROWS:
            v = np.asarray(getattr(self, name))
            if len(v) not in (0, n):
                raise ValueError(f"Truth.{name}: has {len(v)} entries for {n} boxes")
            rows[name] = v[keep] if len(v) == n else v
        return replace(self, **rows)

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
