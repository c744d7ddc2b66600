"""What a closed loop scores of its records as it runs: the prediction, detection and tracking scores, record by
record in order (``RunScoring.add``), so that a scored record can let go of its truth and outputs.

A record is added once the ground-truth history covers its prediction horizon (``ready``); detection and tracking
need nothing later than the record's own frame, so they are added with it. ``simval.report.scores`` adds the
records still unscored at the end and reads the figures; they equal those of scoring the full records at the end
(``tests/loop/test_memory.py``).
"""

from __future__ import annotations

import numpy as np

from simval.report.detection_scoring import DetectionScoring
from simval.report.prediction_scoring import PredictionScoring
from simval.report.tracking_scoring import TrackingScoring

TRACK_MIN_IOU = 0.25  # 3D IoU of a track-truth match (AB3DMOT's KITTI setting)


class RunScoring:
    """Scores records in order; ``cursor`` is the index of the next record to score."""

    def __init__(self, max_range: float, sensors: bool, match_distance: float = 1.0):
        self.prediction = PredictionScoring(match_distance)
        self.detection = DetectionScoring(max_range, sensors)
        self.tracking = TrackingScoring(max_range, TRACK_MIN_IOU)

    @property
    def cursor(self) -> int:
        return self.prediction.cursor

    def ready(self, record, last_sample_time: float) -> bool:
        return self.prediction.ready(record, last_sample_time)

    def add(self, record, keep: np.ndarray, ground_truth) -> None:
        """Score record ``cursor``: ``keep`` (N,) its scored truth (``simval.loop.seen_truth``), ``ground_truth``
        the world's ``GroundTruth``."""
        self.prediction.add(record, keep, ground_truth)
        self.detection.add(record.truth, record.output.detections)
        self.tracking.add(record.truth, record.output.tracks, keep)
