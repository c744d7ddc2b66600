"""Tracking scores of a closed loop (CLEAR MOT / IDF1, HOTA, id switches by cause), kept frame by frame.

HOTA aligns the truth and track ids over the whole run before it matches any frame, so the frames cannot be scored
as they come; what the scores read of a frame is small, though, and that is what is kept: the ids of the scored
truth and of the tracks, the 3D IoU of their overlapping pairs (sparse) and the ids of the agents in range that no
sensor saw (``switches.UNSEEN``; the scored truth is ``SEEN``, every other agent ``OUT_OF_RANGE``). ``frames()``
rebuilds the per-frame inputs of ``simval.metrics.tracking`` from them, equal to those ``frames_from_boxes`` builds
from the whole run's boxes, so the scores are the same (tested bit for bit) and a frame's truth and tracks can be
let go once it has been added (~0.3 kB a frame kept instead of their boxes).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perception.core.types import Tracks, Truth
from simval.metrics.overlap import frame_pair_iou
from simval.metrics.tracking import FrameMatchInput
from simval.report import switches
from simval.report.columns import FrameColumns


class FrameStates(Sequence):
    """``states[f]``: agent track id -> ``switches.SEEN`` / ``UNSEEN`` of frame ``f`` (``switch_causes``' input;
    agents missing count as out of range), built when read."""

    def __init__(self, columns: FrameColumns):
        self.columns = columns

    def __len__(self) -> int:
        return len(self.columns)

    def __getitem__(self, f: int) -> dict[int, int]:
        fr = self.columns.frame(f)
        out = dict.fromkeys(fr["gt_ids"].tolist(), switches.SEEN)
        out.update(dict.fromkeys(fr["unseen_ids"].tolist(), switches.UNSEEN))
        return out


class TrackingScoring:
    """Adds frames in order (``add``); ``frames()`` gives what ``simval.report.scores.track_scores`` scores."""

    def __init__(self, max_range: float, min_iou: float):
        self.max_range, self.min_iou = max_range, min_iou
        self._frames = FrameColumns(
            {
                "gt_ids": np.int64,  # (G,) the scored truth (seen_truth)
                "hyp_ids": np.int64,  # (H,) the tracks
                "pair_gt": np.int32,  # (P,) pairs with IoU > 0: truth index in the frame
                "pair_hyp": np.int32,  # (P,) track index in the frame
                "iou": np.float64,  # (P,) their 3D IoU (world frame)
                "unseen_ids": np.int64,  # (U,) agents in range that no sensor saw
            }
        )

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, truth: Truth, tracks: Tracks, keep: np.ndarray) -> None:
        """One frame: ``keep`` (N,) its scored truth (``simval.loop.seen_truth``), ``tracks`` in the world frame."""
        in_range = np.hypot(truth.boxes[:, 0], truth.boxes[:, 1]) <= self.max_range
        gt_boxes = truth.boxes_world[keep]
        ia, ib, iou = frame_pair_iou(
            np.zeros(len(gt_boxes), np.int64), gt_boxes, np.zeros(len(tracks), np.int64), tracks.boxes, "3d"
        )
        self._frames.append(
            gt_ids=truth.track_ids[keep],
            hyp_ids=tracks.track_ids,
            pair_gt=ia,
            pair_hyp=ib,
            iou=iou,
            unseen_ids=truth.track_ids[in_range & ~keep],
        )

    def frames(self) -> tuple[list[FrameMatchInput], list[FrameMatchInput], np.ndarray, FrameStates]:
        """(``clear_mot`` inputs (distance 1 - IoU, nan below ``min_iou``), ``hota`` inputs (IoU), the frame index of
        each (the frames with truth or tracks, as ``frames_from_boxes``), the agents' states of every frame)."""
        mot, sim, frame_of = [], [], []
        for f in range(len(self._frames)):
            fr = self._frames.frame(f)
            gt_ids, hyp_ids = fr["gt_ids"], fr["hyp_ids"]
            if not len(gt_ids) and not len(hyp_ids):
                continue
            s = np.zeros((len(gt_ids), len(hyp_ids)))
            s[fr["pair_gt"], fr["pair_hyp"]] = fr["iou"]
            mot.append(FrameMatchInput(gt_ids, hyp_ids, np.where(s >= self.min_iou, 1.0 - s, np.nan)))
            sim.append(FrameMatchInput(gt_ids, hyp_ids, s))
            frame_of.append(f)
        return mot, sim, np.array(frame_of, np.int64), FrameStates(self._frames)
