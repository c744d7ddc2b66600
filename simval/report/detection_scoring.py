"""Detection AP of a closed loop, matched frame by frame.

The greedy matching of ``simval.metrics.detection`` pairs a detection only with truth of its own frame, so each
frame is matched on its own (``detection_rows``) and only its rows are kept: per detection its score and its
true-positive / ignored flags for every curve (packed bits), per class the truth counted by every curve. The curves
of the rows concatenated in frame order (``detection_result``) are those of ``evaluate_detection`` over the whole
run (tested bit for bit), and a frame's truth and detections can be let go once it has been added.
"""

from __future__ import annotations

import numpy as np

from perception.core.classes import CLASS_NAMES
from perception.core.types import Detections, Truth
from simval.metrics.detection import (
    ClassRows,
    DetectionResult,
    DetectionSet,
    MatchRows,
    RangeFilter,
    detection_result,
    detection_rows,
)
from simval.report.columns import FrameColumns


def scored_truth(truth: Truth, sensors: bool) -> Truth:
    """The truth as the run's detection AP scores it: without sensors there are no LiDAR counts, so every box in
    range counts as seen by all of them."""
    if sensors:
        return truth
    return Truth(**{**vars(truth), "num_points": np.full(len(truth), 10**6), "visible": np.ones(len(truth))})


class DetectionScoring:
    """Adds frames in order (``add``); ``result()`` is ``evaluate_detection`` of every frame added."""

    def __init__(self, max_range: float, sensors: bool):
        self.max_range, self.sensors = max_range, sensors
        self.frames = 0
        self._rows = {name: FrameColumns({"score": np.float64, "flags": np.uint8}) for name in CLASS_NAMES}
        self._num_gt: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # class -> (iou curves (K,), centre (C,))
        self._curves: dict[str, tuple[int, int]] = {}  # class -> (iou curves K, centre curves C)

    @property
    def range_filter(self) -> RangeFilter:
        return RangeFilter(max_distance=self.max_range)

    def add(self, truth: Truth, detections: Detections) -> None:
        data = DetectionSet.from_frames([scored_truth(truth, self.sensors)], [detections])
        for name, r in detection_rows(data, range_filter=self.range_filter).items():
            k, c = len(r.iou.num_gt), len(r.centre.num_gt)
            self._curves[name] = (k, c)
            flags = np.concatenate([r.iou.tp, r.iou.ignored, r.centre.tp, r.centre.ignored])  # (2K + 2C, D)
            self._rows[name].append(score=r.iou.scores, flags=np.packbits(flags, axis=0).T)
            if name in self._num_gt:
                iou, centre = self._num_gt[name]
                self._num_gt[name] = (iou + r.iou.num_gt, centre + r.centre.num_gt)
            else:
                self._num_gt[name] = (r.iou.num_gt, r.centre.num_gt)
        self.frames += 1

    def rows(self) -> dict[str, ClassRows]:
        """The rows of every frame added, concatenated per class."""
        out = {}
        for name, (k, c) in self._curves.items():
            scores = self._rows[name].column("score")
            packed = self._rows[name].column("flags").reshape(len(scores), (2 * (k + c) + 7) // 8)
            flags = np.unpackbits(packed.T, axis=0, count=2 * (k + c)).astype(bool)  # (2K + 2C, D)
            iou_gt, centre_gt = self._num_gt[name]
            out[name] = ClassRows(
                MatchRows(scores, flags[:k], flags[k : 2 * k], iou_gt),
                MatchRows(scores, flags[2 * k : 2 * k + c], flags[2 * k + c :], centre_gt),
            )
        return out

    def result(self) -> DetectionResult:
        return detection_result(self.rows())
