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
from dataclasses import dataclass

import numpy as np
import torch

from perception.core.boxes import transform_boxes
from perception.core.types import Detections, Tracks
from perception.tracking import lifecycle
from perception.tracking.association import affinity_matrix, gain_matrix, match, match_then_threshold
from perception.tracking.config import EgoMotion, Matching, TrackerConfig, paper_diou_config
from perception.tracking.inputs import check_relative_motion, check_update_inputs
from perception.tracking.motion import (
    COV_DIM,
    from_filter,
    full_covariance,
    kf_init,
    kf_predict,
    kf_update,
    noise_tables,
    to_filter,
)
from perception.tracking.nms import nms_keep


@dataclass(frozen=True)
class _Candidates:
    """The K detections of one frame that either stage may match, in detection order."""

    boxes: torch.Tensor  # (K, 7) world frame (ego frame with EgoMotion.POSITIONS)
    labels_t: torch.Tensor  # (K,) on the device
    labels: np.ndarray  # (K,)
    scores: np.ndarray  # (K,)
    serial: np.ndarray  # (K,) serial numbers since the reset
    first: np.ndarray  # (K,) bool: confident enough for stage 1
    thr: np.ndarray  # (K,) the match threshold each must exceed (of its stage)


class Tracker:
    """Multi-class 3D tracker. ``update(detections, ego_pose, timestamp) -> Tracks`` (world frame).

    The Kalman state (``x``, ``P``) and the association run in torch on ``device``; ids, counters and scores are
    small host arrays (the matching is on the CPU anyway).
    """

    def __init__(self, config: TrackerConfig | None = None, device: str | torch.device = "cpu", dtype=torch.float64):
        self.config = config or paper_diou_config()
        self.device = torch.device(device)
        self.dtype = dtype
        cls = self.config.classes
        self._affinities = tuple(c.affinity for c in cls)
        self._matchings = tuple(c.matching for c in cls)
        self._score1 = np.array([c.score_threshold for c in cls])  # (C,)
        # no detection reaches an infinite stage-2 score: the second stage is off
        self._score2 = np.array([math.inf if c.second_stage_score is None else c.second_stage_score for c in cls])
        self._thr1 = np.array([c.match_threshold for c in cls])
        self._thr2 = np.array([c.second_stage_threshold for c in cls])
        self._decay = np.array([c.score_decay for c in cls])
        self._nms = torch.tensor([math.nan if c.nms_threshold is None else c.nms_threshold for c in cls], dtype=dtype)
        self._use_nms = any(c.nms_threshold is not None for c in cls)
        self._max_age = np.array([c.max_age for c in cls])
        self._min_hits = np.array([c.min_hits for c in cls])
        self._out_ext = np.array([c.output_extended for c in cls])
        self._out_coast = np.array([c.output_coasted for c in cls])
        self._use_low = np.array([c.second_stage_update for c in cls])
        # (C,) AB3DMOT's matching rule, needed for Hungarian only: greedy matching on the raw affinities makes the
        # same matches as on the thresholded gains (``association.match_then_threshold``; the reference runs it raw)
        self._raw = np.array([c.threshold_after_matching and c.matching is Matching.HUNGARIAN for c in cls])
        self._bottom = torch.tensor([c.kalman.bottom_anchor for c in cls], device=self.device)  # (C,)
        self._any_bottom = any(c.kalman.bottom_anchor for c in cls)
        noise = noise_tables([c.kalman for c in cls], dtype=dtype, device=self.device)
        self._cov0, self._q, self._r = noise["cov0"], noise["q"], noise["r"]  # (C, 13), (C, 13), (C, 7)
        # one noise setting for every class (the presets but AB3DMOT's): the tables' first rows broadcast over the
        # tracks, without a per-track gather
        self._same_noise = all(bool((v == v[:1]).all()) for v in noise.values())
        self._any_low = bool(self._use_low.any())
        self._any_raw = bool(self._raw.any())
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new sequence)."""
        t = {"dtype": self.dtype, "device": self.device}
        self.x = torch.zeros((0, 10), **t)  # (T, 10) [x, y, z, l, w, h, yaw, vx, vy, vz] world frame
        self.cov = torch.zeros((0, COV_DIM), **t)  # (T, 13) non-zero covariance entries (see motion)
        self.labels_t = torch.zeros(0, dtype=torch.long, device=self.device)  # (T,) on device
        self.labels = np.zeros(0, dtype=np.int64)  # (T,)
        self.ids = np.zeros(0, dtype=np.int64)  # (T,)
        self.hits = np.zeros(0, dtype=np.int64)  # (T,)
        self.misses = np.zeros(0, dtype=np.int64)  # (T,)
        self.scores = np.zeros(0)  # (T,)
        self.sources = np.zeros(0, dtype=np.int64)  # (T,) serial number of the last stage-1 detection of each track
        self.last_sources = np.zeros(0, dtype=np.int64)  # (M,) ``sources`` of the tracks the last update returned
        self.detections_seen = 0  # detections given to ``update`` since the reset (serial numbers count them)
        self.next_id = 0
        self.frame_count = 0
        self.last_timestamp: float | None = None
        self.last_pose: np.ndarray | None = None  # (4, 4) world-from-ego of the previous frame

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def P(self) -> torch.Tensor:
        """(T, 10, 10) covariance matrices of the tracks."""
        return full_covariance(self.cov)

    def _tensor(self, array: np.ndarray, dtype=None) -> torch.Tensor:
        return torch.as_tensor(array, dtype=dtype or self.dtype, device=self.device)

    def _index(self, idx: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(idx, dtype=torch.long, device=self.device)

    def _noise(self, table: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Per-class noise ``table`` (C, D) -> rows of tracks of ``labels`` (K,): (K, D), or (1, D) to broadcast when
        every class has the same."""
        return table[:1] if self._same_noise else table.index_select(0, labels)

    def update(self, detections: Detections, ego_pose, timestamp: float, relative_motion=None) -> Tracks:
        """One frame: detections in the ego frame, ``ego_pose`` (4, 4) world-from-ego, ``timestamp`` (s) -> Tracks
        in the world frame. ``relative_motion`` (4, 4), used with ``EgoMotion.POSITIONS`` only: this-frame-from-
        previous-frame motion of the sensor, if not that of the two poses (a caller reproducing another system's
        ego-motion estimate)."""
        in_world = self.config.ego_motion is EgoMotion.WORLD
        boxes, scores, labels, pose = check_update_inputs(
            detections, ego_pose, timestamp, self.last_timestamp, to_world=in_world
        )
        if relative_motion is not None:
            relative_motion = check_relative_motion(relative_motion)
        dt = 0.0 if self.last_timestamp is None else timestamp - self.last_timestamp
        self.last_timestamp = float(timestamp)
        last_pose, self.last_pose = self.last_pose, pose
        self.frame_count += 1
        cand = self._candidates(boxes, scores, labels)
        x, cov, track_scores = self._predict(dt, pose, last_pose, relative_motion, in_world)
        pred = self._boxes(x[:, :7], self.labels_t)  # (T, 7) predicted boxes
        d1, t1, d2, t2 = self._associate(cand, pred)
        n_trk = len(self.labels)
        matched, extended = np.zeros(n_trk, dtype=bool), np.zeros(n_trk, dtype=bool)
        matched[t1] = True
        extended[t2] = True
        x, cov, track_scores = self._correct(x, cov, track_scores, cand, d1, t1, d2, t2)
        sources = self.sources.copy()
        sources[t1] = cand.serial[d1]
        hits, misses = lifecycle.advance(self.hits, self.misses, matched, extended)
        extended = self._deaths_and_births(x, cov, cand, d1, track_scores, sources, hits, misses, extended)
        return self._report(extended, pose, in_world)

    def _candidates(self, boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray) -> _Candidates:
        """Serial numbers for this frame's detections, the optional same-class NMS, and the detections of either
        stage with the threshold each must exceed."""
        serial = self.detections_seen + np.arange(len(boxes))  # (N,) serial numbers of this frame's detections
        self.detections_seen += len(boxes)
        if self._use_nms and len(boxes) > 1:
            # on the host, where the detections arrive: a handful of boxes per class
            keep = nms_keep(torch.as_tensor(boxes), torch.as_tensor(scores), torch.as_tensor(labels), self._nms).numpy()
            boxes, scores, labels, serial = boxes[keep], scores[keep], labels[keep], serial[keep]
        first = scores >= self._score1[labels]  # (N,)
        rows = np.flatnonzero(first | (scores >= self._score2[labels]))
        is_first = first[rows]
        return _Candidates(
            boxes=self._tensor(boxes[rows]),
            labels_t=self._index(labels[rows]),
            labels=labels[rows],
            scores=scores[rows],
            serial=serial[rows],
            first=is_first,
            thr=np.where(is_first, self._thr1[labels[rows]], self._thr2[labels[rows]]),
        )

    def _predict(self, dt: float, pose, last_pose, relative_motion, in_world: bool):
        """Kalman prediction of every track (the constant-velocity step moves the centre only) and score decay;
        with ``EgoMotion.POSITIONS`` the positions move into this frame. -> (x, cov, track scores)."""
        x, cov, track_scores = self.x, self.cov, self.scores
        if len(self.labels):
            x, cov = kf_predict(x, cov, self._noise(self._q, self.labels_t), dt)
            track_scores = track_scores * self._decay[self.labels]
            if not in_world and last_pose is not None:  # AB3DMOT: positions into this frame, nothing else
                rel = np.linalg.solve(pose, last_pose) if relative_motion is None else relative_motion
                rel = self._tensor(rel)  # (4, 4) this-frame-from-previous
                x = torch.cat([x[:, :3] @ rel[:3, :3].T + rel[:3, 3], x[:, 3:]], dim=1)
        return x, cov, track_scores

    def _associate(self, cand: _Candidates, pred: torch.Tensor) -> tuple[np.ndarray, ...]:
        """Stage 1: confident detections against every track; stage 2: the others against the tracks left unmatched.
        -> (d1, t1, d2, t2): candidate and track indices of the matches of each stage."""
        n_trk = len(self.labels)
        gain = gain_matrix(cand.boxes, cand.labels_t, pred, self.labels_t, self._affinities, self._tensor(cand.thr))
        gain = gain.cpu().numpy()  # (K, T)
        r1, r2 = np.flatnonzero(cand.first), np.flatnonzero(~cand.first)
        d1, t1 = self._match(gain, r1, np.arange(n_trk), cand.labels, cand.thr, cand.boxes, pred)
        matched = np.zeros(n_trk, dtype=bool)
        matched[t1] = True
        free = np.flatnonzero(~matched)
        t2 = free[:0]
        d2 = r2[:0]
        if r2.size and free.size:
            d2, t2 = self._match(gain, r2, free, cand.labels, cand.thr, cand.boxes, pred)
        return d1, t1, d2, t2

    def _correct(self, x, cov, track_scores, cand: _Candidates, d1, t1, d2, t2):
        """Kalman update: stage-1 matches with their detection, stage-2 matches with their own prediction (the
        low-score box is not trusted) or, where the class says so, with the low-score box. -> (x, cov, scores)."""
        upd = np.concatenate([t1, t2])
        if not upd.size:
            return x, cov, track_scores
        upd_t = self._index(upd)
        x_upd = x.index_select(0, upd_t)  # (U, 10) stage-1 matches, then stage-2 ones
        det_z = self._measurements(cand.boxes, cand.labels_t)  # (K, 7) detections as measurements
        z2 = x_upd[t1.size :, :7]  # (U2, 7) the stage-2 matches' own predictions
        if self._any_low and t2.size:
            low = torch.as_tensor(self._use_low[self.labels[t2]], device=self.device)[:, None]  # (U2, 1)
            z2 = torch.where(low, det_z.index_select(0, self._index(d2)), z2)
        z = torch.cat([det_z.index_select(0, self._index(d1)), z2])  # (U, 7)
        r = self._r[:1] if self._same_noise else self._r.index_select(0, self.labels_t.index_select(0, upd_t))
        x_u, cov_u = kf_update(x_upd, cov.index_select(0, upd_t), z, r)
        x = x.index_copy(0, upd_t, x_u)
        cov = cov.index_copy(0, upd_t, cov_u)
        track_scores = track_scores.copy()
        track_scores[t1] = cand.scores[d1]
        return x, cov, track_scores

    def _deaths_and_births(self, x, cov, cand: _Candidates, d1, track_scores, sources, hits, misses, extended):
        """Drop the tracks that missed too often, append one per unmatched confident detection (in detection
        order), and store the new state. -> (T',) the ``extended`` flags of the tracks kept (births: False)."""
        n_trk = len(self.labels)
        alive = np.flatnonzero(lifecycle.survives(misses, self._max_age[self.labels]))
        unmatched = cand.first.copy()
        unmatched[d1] = False
        born = np.flatnonzero(unmatched)  # indices into the candidates
        n_born = born.size
        if alive.size < n_trk:
            alive_t = self._index(alive)
            x, cov, labels_t = x.index_select(0, alive_t), cov.index_select(0, alive_t), self.labels_t[alive_t]
        else:
            labels_t = self.labels_t
        if n_born:
            born_t = self._index(born)
            born_labels_t = cand.labels_t.index_select(0, born_t)
            cov0 = self._noise(self._cov0, born_labels_t).expand(n_born, -1)  # (B, 13)
            bx, bcov = kf_init(self._measurements(cand.boxes.index_select(0, born_t), born_labels_t), cov0)
            x, cov, labels_t = torch.cat([x, bx]), torch.cat([cov, bcov]), torch.cat([labels_t, born_labels_t])
        self.x, self.cov, self.labels_t = x, cov, labels_t
        self.labels = np.concatenate([self.labels[alive], cand.labels[born]])
        self.ids = np.concatenate([self.ids[alive], np.arange(n_born) + self.next_id])
        self.next_id += n_born
        self.hits = np.concatenate([hits[alive], np.ones(n_born, dtype=np.int64)])
        self.misses = np.concatenate([misses[alive], np.zeros(n_born, dtype=np.int64)])
        self.scores = np.concatenate([track_scores[alive], cand.scores[born]])
        self.sources = np.concatenate([sources[alive], cand.serial[born]])
        return np.concatenate([extended[alive], np.zeros(n_born, dtype=bool)])

    def _report(self, extended: np.ndarray, pose: np.ndarray, in_world: bool) -> Tracks:
        """The tracks the life cycle reports this frame, in the world frame."""
        out = lifecycle.reported(
            self.hits,
            self.misses,
            extended,
            self._min_hits[self.labels],
            self._out_ext[self.labels],
            self._out_coast[self.labels],
            self.frame_count,
        )
        out_idx = np.flatnonzero(out)
        self.last_sources = self.sources[out_idx]
        out_t = self._index(out_idx)
        state = self.x.index_select(0, out_t)  # (R, 10)
        if self._any_bottom:
            state = torch.cat([self._boxes(state[:, :7], self.labels_t.index_select(0, out_t)), state[:, 7:]], dim=1)
        state = state.cpu().numpy()  # the frame's one copy to the host of the output
        out_boxes, velocities = state[:, :7], state[:, 7:10]
        if not in_world:  # reported in the world frame all the same
            out_boxes, velocities = transform_boxes(out_boxes, pose), velocities @ pose[:3, :3].T
        return Tracks(
            boxes=out_boxes,
            track_ids=self.ids[out_idx],
            labels=self.labels[out_idx],
            scores=self.scores[out_idx],
            velocities=velocities,
        )

    def _boxes(self, x7: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Filter states (K, 7) of tracks of ``labels`` (K,) -> boxes (K, 7) (``KalmanConfig.bottom_anchor``)."""
        return from_filter(x7, self._bottom[labels]) if self._any_bottom else x7

    def _measurements(self, boxes: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Boxes (K, 7) of ``labels`` (K,) -> the filter's measured components (K, 7)."""
        return to_filter(boxes, self._bottom[labels]) if self._any_bottom else boxes

    def _match(self, gain, det_rows, trk_cols, det_labels, thr, det_boxes, pred) -> tuple[np.ndarray, np.ndarray]:
        """Matches among detections ``det_rows`` and tracks ``trk_cols`` (indices into the gain matrix (K, T)).

        Classes with ``threshold_after_matching`` are matched on the raw affinities of their pairs (AB3DMOT's rule,
        ``association.match_then_threshold``); the others on the thresholded gains. -> (det index, track index).
        """
        sub = gain[np.ix_(det_rows, trk_cols)]
        if not self._any_raw:
            d, t = match(sub, self.labels[trk_cols], self._matchings)
            return det_rows[d], trk_cols[t]
        raw_cols = self._raw[self.labels[trk_cols]]  # (M,)
        if raw_cols.any():
            sub = np.where(raw_cols[None, :], 0.0, sub)
        d, t = match(sub, self.labels[trk_cols], self._matchings)
        d_out, t_out = [det_rows[d]], [trk_cols[t]]
        for c in np.flatnonzero(self._raw):
            rows_c = det_rows[det_labels[det_rows] == c]
            cols_c = trk_cols[self.labels[trk_cols] == c]
            if rows_c.size == 0 or cols_c.size == 0:
                continue
            aff = affinity_matrix(self._affinities[c], det_boxes[self._index(rows_c)], pred[self._index(cols_c)])
            dc, tc = match_then_threshold(aff.cpu().numpy(), thr[rows_c], self._matchings[c])
            d_out.append(rows_c[dc])
            t_out.append(cols_c[tc])
        return np.concatenate(d_out), np.concatenate(t_out)


def empty_detections() -> Detections:
    """A frame without detections."""
    return Detections(boxes=np.zeros((0, 7)), scores=np.zeros(0), labels=np.zeros(0, dtype=np.int64))
