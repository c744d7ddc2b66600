"""Checks of the tracker's inputs and their move to the world frame (shared by the batched and reference trackers)."""

from __future__ import annotations

import math

import numpy as np

from perception.core.boxes import check_boxes, transform_boxes
from perception.core.classes import NUM_CLASSES
from perception.core.types import Detections

_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW_TOL = 1e-8 + 1e-5 * _LAST_ROW  # numpy.allclose's default tolerances, without its per-call overhead


def _homogeneous_row(m: np.ndarray) -> bool:
    """Whether the last row of the finite (4, 4) ``m`` is [0, 0, 0, 1] (as ``np.allclose`` with its defaults)."""
    return bool((np.abs(m[3] - _LAST_ROW) <= _LAST_ROW_TOL).all())


def check_update_inputs(
    detections: Detections, ego_pose, timestamp: float, last_timestamp: float | None, to_world: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validate one frame; return (boxes in the world frame (N, 7) (``to_world=False``: as given, in the sensor
    frame), scores (N,), labels (N,) int64, ego_pose (4, 4)).

    Raises ValueError naming the field and the value for wrong shapes, non-finite numbers, unknown labels, a bad pose
    or a timestamp that does not increase.
    """
    boxes = check_boxes(detections.boxes, "detections.boxes")
    n = len(boxes)
    scores = np.asarray(detections.scores, dtype=np.float64)
    if scores.shape != (n,):
        raise ValueError(f"detections.scores: expected shape ({n},) to match the boxes, got {scores.shape}")
    if not np.all(np.isfinite(scores)):
        bad = int(np.flatnonzero(~np.isfinite(scores))[0])
        raise ValueError(f"detections.scores: entry {bad} is not finite: {scores[bad]}")
    labels_in = np.asarray(detections.labels)
    if labels_in.shape != (n,):
        raise ValueError(f"detections.labels: expected shape ({n},) to match the boxes, got {labels_in.shape}")
    if n and not np.issubdtype(labels_in.dtype, np.integer):
        raise ValueError(f"detections.labels: expected integer class ids, got dtype {labels_in.dtype}")
    labels = labels_in.astype(np.int64)
    if n and (labels.min() < 0 or labels.max() >= NUM_CLASSES):
        bad = int(np.flatnonzero((labels < 0) | (labels >= NUM_CLASSES))[0])
        raise ValueError(f"detections.labels: entry {bad} = {labels[bad]} is not a class id in [0, {NUM_CLASSES})")
    pose = np.asarray(ego_pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"ego_pose: expected a (4, 4) world-from-ego matrix, got shape {pose.shape}")
    if not np.all(np.isfinite(pose)) or not _homogeneous_row(pose):
        raise ValueError(f"ego_pose: not a finite homogeneous transform: {pose.tolist()}")
    if not math.isfinite(timestamp):
        raise ValueError(f"timestamp: not finite: {timestamp}")
    if last_timestamp is not None and timestamp <= last_timestamp:
        raise ValueError(f"timestamp: {timestamp} s does not follow the previous frame's {last_timestamp} s")
    return (transform_boxes(boxes, pose) if to_world else boxes), scores, labels, pose


def check_relative_motion(motion) -> np.ndarray:
    """A (4, 4) finite homogeneous transform (this-frame-from-previous sensor motion), else a ValueError."""
    m = np.asarray(motion, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"relative_motion: expected a (4, 4) this-frame-from-previous transform, got shape {m.shape}")
    if not np.all(np.isfinite(m)) or not _homogeneous_row(m):
        raise ValueError(f"relative_motion: not a finite homogeneous transform: {m.tolist()}")
    return m
