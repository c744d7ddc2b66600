"""SimpleTrack: batched 3D multi-object tracking by detection (motion model, association, life cycle).

``Tracker`` is the batched tracker of the pipeline; ``ReferenceTracker`` the per-object version it is tested against.
"""

from perception.tracking.config import (
    Affinity,
    ClassConfig,
    EgoMotion,
    KalmanConfig,
    Matching,
    TrackerConfig,
    ab3dmot_kitti_config,
    kitti_config,
    paper_diou_config,
    per_frame_velocity_var,
    released_simpletrack_kalman,
    simpletrack_config,
)
from perception.tracking.reference import ReferenceTracker
from perception.tracking.tracker import Tracker

__all__ = [
    "Affinity",
    "ClassConfig",
    "EgoMotion",
    "KalmanConfig",
    "Matching",
    "ReferenceTracker",
    "Tracker",
    "TrackerConfig",
    "ab3dmot_kitti_config",
    "kitti_config",
    "paper_diou_config",
    "per_frame_velocity_var",
    "released_simpletrack_kalman",
    "simpletrack_config",
]
