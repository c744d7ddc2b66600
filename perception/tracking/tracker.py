"""SimpleTrack, batched: every track's state lives in tensors and each step is a handful of tensor ops.

One ``update`` per frame:
1. checks the inputs and moves the detections to the world frame with the ego pose;
2. optional same-class NMS;
3. Kalman prediction of every track (``motion``);
4. stage 1: detections with score >= ``score_threshold`` against all tracks (``association``);
5. stage 2: lower-score detections (>= ``second_stage_score``) against the tracks left unmatched; a match keeps the
   track alive and updates its filter with its own prediction (the low-score box is not trusted);
6. Kalman update of the matched tracks, life cycle (``lifecycle``), births from unmatched stage-1 detections.

Classes are tracked independently (pairs of different classes never match) but in the same tensors. The state stays
on ``device``; only the Hungarian step copies its (small) gain matrix to the CPU. ``ReferenceTracker`` in
``reference.py`` is the same algorithm one object at a time.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from perception.core.types import Detections, Tracks
from perception.tracking import lifecycle
from perception.tracking.association import gain_matrix, match
from perception.tracking.config import TrackerConfig, paper_diou_config
from perception.tracking.inputs import check_update_inputs
from perception.tracking.motion import kf_init, kf_predict, kf_update, noise_tables
from perception.tracking.nms import nms_keep


class Tracker:
    """Multi-class 3D tracker. ``update(detections, ego_pose, timestamp) -> Tracks`` (world frame)."""

    def __init__(self, config: TrackerConfig | None = None, device: str | torch.device = "cpu", dtype=torch.float64):
        self.config = config or paper_diou_config()
        self.device = torch.device(device)
        self.dtype = dtype
        cls = self.config.classes
        t = {"dtype": dtype, "device": self.device}
        self._affinities = tuple(c.affinity for c in cls)
        self._matchings = tuple(c.matching for c in cls)
        self._score1 = torch.tensor([c.score_threshold for c in cls], **t)  # (C,)
        off = math.inf  # no detection reaches an infinite stage-2 score
        self._score2 = torch.tensor([off if c.second_stage_score is None else c.second_stage_score for c in cls], **t)
        self._thr1 = torch.tensor([c.match_threshold for c in cls], **t)
        self._thr2 = torch.tensor([c.second_stage_threshold for c in cls], **t)
        self._decay = torch.tensor([c.score_decay for c in cls], **t)
        self._nms = torch.tensor([math.nan if c.nms_threshold is None else c.nms_threshold for c in cls], **t)
        self._use_nms = any(c.nms_threshold is not None for c in cls)
        self._max_age = torch.tensor([c.max_age for c in cls], device=self.device)
        self._min_hits = torch.tensor([c.min_hits for c in cls], device=self.device)
        self._out_ext = torch.tensor([c.output_extended for c in cls], device=self.device)
        self._noise = noise_tables([c.kalman for c in cls], **t)
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new sequence)."""
        t = {"dtype": self.dtype, "device": self.device}
        self.x = torch.zeros((0, 10), **t)  # (T, 10) [x, y, z, l, w, h, yaw, vx, vy, vz] world frame
        self.P = torch.zeros((0, 10, 10), **t)  # (T, 10, 10)
        self.labels = torch.zeros(0, dtype=torch.long, device=self.device)  # (T,)
        self.ids = torch.zeros(0, dtype=torch.long, device=self.device)  # (T,)
        self.hits = torch.zeros(0, dtype=torch.long, device=self.device)  # (T,)
        self.misses = torch.zeros(0, dtype=torch.long, device=self.device)  # (T,)
        self.scores = torch.zeros(0, **t)  # (T,)
        self.next_id = 0
        self.frame_count = 0
        self.last_timestamp: float | None = None

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def update(self, detections: Detections, ego_pose, timestamp: float) -> Tracks:
        boxes_np, scores_np, labels_np, _ = check_update_inputs(detections, ego_pose, timestamp, self.last_timestamp)
        dt = 0.0 if self.last_timestamp is None else timestamp - self.last_timestamp
        self.last_timestamp = float(timestamp)
        self.frame_count += 1
        t = {"dtype": self.dtype, "device": self.device}
        det_boxes = torch.as_tensor(boxes_np, **t)  # (N, 7) world frame
        det_scores = torch.as_tensor(scores_np, **t)  # (N,)
        det_labels = torch.as_tensor(labels_np, device=self.device)  # (N,)
        if self._use_nms and det_boxes.shape[0] > 1:
            keep = nms_keep(det_boxes, det_scores, det_labels, self._nms)
            det_boxes, det_scores, det_labels = det_boxes[keep], det_scores[keep], det_labels[keep]

        # 3. predict
        x, P, labels, scores = self.x, self.P, self.labels, self.scores
        n_trk = x.shape[0]
        if n_trk:
            x, P = kf_predict(x, P, self._noise["q"][labels], dt)
            scores = scores * self._decay[labels]

        # 4. stage 1: confident detections against every track
        first = det_scores >= self._score1[det_labels]  # (N,)
        idx1 = first.nonzero(as_tuple=True)[0]
        gain1 = gain_matrix(det_boxes[idx1], det_labels[idx1], x[:, :7], labels, self._affinities, self._thr1)
        d1, t1 = match(gain1, labels, self._matchings)
        d1 = idx1[d1]
        matched = torch.zeros(n_trk, dtype=torch.bool, device=self.device)
        matched[t1] = True

        # 5. stage 2: low-score detections extend tracks left unmatched
        second = (det_scores >= self._score2[det_labels]) & ~first
        idx2 = second.nonzero(as_tuple=True)[0]
        free = (~matched).nonzero(as_tuple=True)[0]
        extended = torch.zeros(n_trk, dtype=torch.bool, device=self.device)
        t2 = free[:0]
        if idx2.numel() and free.numel():
            gain2 = gain_matrix(
                det_boxes[idx2], det_labels[idx2], x[free, :7], labels[free], self._affinities, self._thr2
            )
            _, t2 = match(gain2, labels[free], self._matchings)
            t2 = free[t2]
            extended[t2] = True

        # 6. Kalman update: stage-1 matches with their detection, stage-2 matches with their own prediction
        upd = torch.cat([t1, t2])
        if upd.numel():
            z = torch.cat([det_boxes[d1], x[t2, :7]])  # (K, 7)
            x_u, P_u = kf_update(x[upd], P[upd], z, self._noise["r"][labels[upd]])
            x = x.index_copy(0, upd, x_u)
            P = P.index_copy(0, upd, P_u)
            scores = scores.index_copy(0, t1, det_scores[d1])
        hits, misses = lifecycle.advance(self.hits, self.misses, matched, extended)

        # deaths, then births from the unmatched confident detections (appended in detection order)
        alive = lifecycle.survives(misses, self._max_age[labels])
        unmatched = first.clone()
        unmatched[d1] = False
        born = unmatched.nonzero(as_tuple=True)[0]
        bx, bP = kf_init(det_boxes[born], self._noise["p0"][det_labels[born]])
        n_born = born.numel()
        self.x = torch.cat([x[alive], bx])
        self.P = torch.cat([P[alive], bP])
        self.labels = torch.cat([labels[alive], det_labels[born]])
        self.ids = torch.cat([self.ids[alive], torch.arange(n_born, device=self.device) + self.next_id])
        self.next_id += n_born
        self.hits = torch.cat([hits[alive], torch.ones(n_born, dtype=torch.long, device=self.device)])
        self.misses = torch.cat([misses[alive], torch.zeros(n_born, dtype=torch.long, device=self.device)])
        self.scores = torch.cat([scores[alive], det_scores[born]])
        ext = torch.cat([extended[alive], torch.zeros(n_born, dtype=torch.bool, device=self.device)])

        out = lifecycle.reported(
            self.hits,
            self.misses,
            ext,
            self._min_hits[self.labels],
            self._out_ext[self.labels],
            self.frame_count,
        )
        return self._tracks(out)

    def _tracks(self, mask: torch.Tensor) -> Tracks:
        x = self.x[mask].cpu().numpy()
        return Tracks(
            boxes=x[:, :7].copy(),
            track_ids=self.ids[mask].cpu().numpy(),
            labels=self.labels[mask].cpu().numpy(),
            scores=self.scores[mask].cpu().numpy(),
            velocities=x[:, 7:10].copy(),
        )


def empty_detections() -> Detections:
    """A frame without detections."""
    return Detections(boxes=np.zeros((0, 7)), scores=np.zeros(0), labels=np.zeros(0, dtype=np.int64))
