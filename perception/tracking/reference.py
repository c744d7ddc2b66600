"""Per-object reference of the tracker in plain numpy, following the original SimpleTrack's structure.

Each track owns its Kalman filter; affinities are computed one pair at a time by polygon clipping, per class, over
every detection-track pair (as the original does); matching and the life cycle are loops over objects. Same rules as
``perception.tracking.tracker.Tracker`` (see ``association`` for the thresholded-gain rule); used by the tests and as
the CPU baseline of ``simval bench tracker``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from perception.core.boxes import bev_corners, transform_boxes, wrap_angle
from perception.core.classes import NUM_CLASSES
from perception.core.iou import reference_bev_intersection, reference_iou
from perception.core.types import Detections, Tracks
from perception.tracking.config import Affinity, ClassConfig, EgoMotion, Matching, TrackerConfig, paper_diou_config
from perception.tracking.inputs import check_relative_motion, check_update_inputs
from perception.tracking.nms import reference_nms_keep


class ReferenceKalman:
    """Constant-velocity Kalman filter of one object: state [x, y, z, l, w, h, yaw, vx, vy, vz]."""

    def __init__(self, box: np.ndarray, cfg: ClassConfig):
        k = cfg.kalman
        self.bottom = k.bottom_anchor  # the state's z is that of the bottom face (AB3DMOT's KITTI boxes)
        self.x = np.concatenate([self.measurement(box), np.zeros(3)])
        self.P = np.diag([k.init_var] * 7 + [k.init_vel_var] * 3)
        self.Q = np.diag([k.process_var] * 7 + [k.process_vel_var] * 3)
        self.R = np.eye(7) * k.measurement_var
        self.H = np.eye(7, 10)

    def measurement(self, box: np.ndarray) -> np.ndarray:
        """A box [x, y, z, l, w, h, yaw] as the filter's measured components."""
        z = np.asarray(box, dtype=np.float64).copy()
        if self.bottom:
            z[2] -= z[5] / 2
        return z

    def box(self) -> np.ndarray:
        """The state's box [x, y, z, l, w, h, yaw], z at the box centre."""
        b = self.x[:7].copy()
        if self.bottom:
            b[2] += b[5] / 2
        return b

    def predict(self, dt: float) -> None:
        F = np.eye(10)
        F[0:3, 7:10] = np.eye(3) * dt
        self.x = F @ self.x
        self.x[6] = wrap_angle(self.x[6])
        self.P = F @ self.P @ F.T + self.Q

    def update(self, z: np.ndarray) -> None:
        """Correct with measured components ``z`` (7,) (``measurement`` of a box)."""
        # orientation correction: if the detection points the other way, turn the track by pi first
        if abs(wrap_angle(z[6] - self.x[6])) > math.pi / 2:
            self.x[6] = wrap_angle(self.x[6] + math.pi)
        y = z - self.H @ self.x
        y[6] = wrap_angle(y[6])
        S = self.H @ self.P @ self.H.T + self.R
        K = self.P @ self.H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        self.x[6] = wrap_angle(self.x[6])
        self.P = (np.eye(10) - K @ self.H) @ self.P


@dataclass
class ReferenceTrack:
    track_id: int
    label: int
    kf: ReferenceKalman
    score: float
    source: int  # serial number of the last stage-1 detection
    hits: int = 1
    misses: int = 0
    extended: bool = False


def _hull_area(points: np.ndarray) -> float:
    """Convex hull area of (P, 2) points (monotone chain)."""
    pts = sorted(map(tuple, points))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = np.asarray(lower[:-1] + upper[:-1])
    if len(hull) < 3:
        return 0.0
    return 0.5 * abs(float(np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - hull[:, 1] * np.roll(hull[:, 0], -1))))


def _z_range(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(overlap, enclosing) heights of two boxes."""
    overlap = min(a[2] + a[5] / 2, b[2] + b[5] / 2) - max(a[2] - a[5] / 2, b[2] - b[5] / 2)
    enclosing = max(a[2] + a[5] / 2, b[2] + b[5] / 2) - min(a[2] - a[5] / 2, b[2] - b[5] / 2)
    return max(overlap, 0.0), enclosing


def reference_affinity(det: np.ndarray, trk: np.ndarray, metric: Affinity) -> float:
    """Affinity of one detection-track pair."""
    if metric is Affinity.IOU_BEV:
        return reference_iou(det, trk, "bev")
    if metric is Affinity.IOU_3D:
        return reference_iou(det, trk, "3d")
    if metric is Affinity.CENTRE_DISTANCE:
        return -float(np.linalg.norm(det[:3] - trk[:3]))
    corners = np.concatenate([bev_corners(det[None])[0], bev_corners(trk[None])[0]])  # (8, 2)
    if metric is Affinity.DIOU_3D:
        _, height = _z_range(det, trk)
        span = corners.max(axis=0) - corners.min(axis=0)
        diag2 = float(span @ span) + height**2
        return reference_iou(det, trk, "3d") - float(np.sum((det[:3] - trk[:3]) ** 2)) / diag2
    inter = reference_bev_intersection(det, trk)
    hull = _hull_area(corners)
    if metric is Affinity.GIOU_BEV:
        union = det[3] * det[4] + trk[3] * trk[4] - inter
        return inter / union - (hull - union) / hull
    overlap, height = _z_range(det, trk)
    inter *= overlap
    union = np.prod(det[3:6]) + np.prod(trk[3:6]) - inter
    enclosing = hull * height
    return inter / union - (enclosing - union) / enclosing


def reference_match(gain: np.ndarray, matching: Matching) -> list[tuple[int, int]]:
    """Pairs (det, trk) of positive gain: Hungarian (max total gain) or greedy (largest first)."""
    if gain.size == 0:
        return []
    if matching is Matching.HUNGARIAN:
        rows, cols = linear_sum_assignment(gain, maximize=True)
        return [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if gain[r, c] > 0]
    pairs = sorted(
        ((gain[i, j], i, j) for i in range(gain.shape[0]) for j in range(gain.shape[1]) if gain[i, j] > 0),
        key=lambda p: -p[0],
    )
    used_d, used_t, out = set(), set(), []
    for _, i, j in pairs:
        if i not in used_d and j not in used_t:
            used_d.add(i)
            used_t.add(j)
            out.append((i, j))
    return out


class ReferenceTracker:
    """One object at a time; same API and results as ``Tracker``."""

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or paper_diou_config()
        self.reset()

    def reset(self) -> None:
        self.tracks: list[ReferenceTrack] = []
        self.next_id = 0
        self.frame_count = 0
        self.last_timestamp: float | None = None
        self.last_pose: np.ndarray | None = None
        self.detections_seen = 0
        self.last_sources = np.zeros(0, dtype=np.int64)

    def _associate(self, boxes, labels, det_idx, tracks, stage: int) -> list[tuple[int, int]]:
        """Matches (detection index, track position in ``tracks``) class by class."""
        out = []
        for c in range(NUM_CLASSES):
            cfg = self.config.for_class(c)
            thr = cfg.match_threshold if stage == 1 else cfg.second_stage_threshold
            dets = [i for i in det_idx if labels[i] == c]
            trks = [k for k, trk in enumerate(tracks) if trk.label == c]
            aff = np.zeros((len(dets), len(trks)))
            for a, i in enumerate(dets):
                for b, k in enumerate(trks):
                    aff[a, b] = reference_affinity(boxes[i], tracks[k].kf.box(), cfg.affinity)
            if cfg.threshold_after_matching:  # AB3DMOT: assignment on the raw affinities, then the threshold
                pairs = reference_match(aff - aff.min() + 1.0 if aff.size else aff, cfg.matching)
                out += [(dets[a], trks[b]) for a, b in pairs if aff[a, b] > thr]
            else:
                gain = np.maximum(aff - thr, 0.0)
                out += [(dets[a], trks[b]) for a, b in reference_match(gain, cfg.matching)]
        return out

    def update(self, detections: Detections, ego_pose, timestamp: float, relative_motion=None) -> Tracks:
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
        cfgs = self.config.classes
        serial = list(range(self.detections_seen, self.detections_seen + len(boxes)))
        self.detections_seen += len(boxes)
        nms = [c.nms_threshold for c in cfgs]
        if any(t is not None for t in nms) and len(boxes) > 1:
            keep = reference_nms_keep(boxes, scores, labels, nms)
            boxes, scores, labels = boxes[keep], scores[keep], labels[keep]
            serial = [int(k) for k in np.asarray(serial)[keep]]

        for trk in self.tracks:
            trk.kf.predict(dt)
            if not in_world and last_pose is not None:  # AB3DMOT: only the position moves into this frame
                rel = np.linalg.inv(pose) @ last_pose if relative_motion is None else np.asarray(relative_motion)
                trk.kf.x[:3] = rel[:3, :3] @ trk.kf.x[:3] + rel[:3, 3]
            trk.score *= cfgs[trk.label].score_decay
            trk.extended = False

        first = [i for i in range(len(boxes)) if scores[i] >= cfgs[labels[i]].score_threshold]
        matches1 = self._associate(boxes, labels, first, self.tracks, stage=1)
        matched_trk = {k for _, k in matches1}
        free = [k for k in range(len(self.tracks)) if k not in matched_trk]
        second = [
            i
            for i in range(len(boxes))
            if cfgs[labels[i]].second_stage_score is not None
            and cfgs[labels[i]].second_stage_score <= scores[i] < cfgs[labels[i]].score_threshold
        ]
        free_tracks = [self.tracks[k] for k in free]
        matches2 = [(i, free[k]) for i, k in self._associate(boxes, labels, second, free_tracks, stage=2)]
        low_box = {k: i for i, k in matches2}

        for i, k in matches1:
            trk = self.tracks[k]
            trk.kf.update(trk.kf.measurement(boxes[i]))
            trk.score = float(scores[i])
            trk.source = serial[i]
            trk.hits += 1
            trk.misses = 0
        extended = {k for _, k in matches2}
        for k in extended:
            trk = self.tracks[k]
            if cfgs[trk.label].second_stage_update:
                trk.kf.update(trk.kf.measurement(boxes[low_box[k]]))
            else:
                trk.kf.update(trk.kf.x[:7].copy())  # its own prediction: the low-score box is not trusted
            trk.misses = 0
            trk.extended = True
        for k in range(len(self.tracks)):
            if k not in matched_trk and k not in extended:
                self.tracks[k].misses += 1

        self.tracks = [trk for trk in self.tracks if trk.misses <= cfgs[trk.label].max_age]
        matched_det = {i for i, _ in matches1}
        for i in first:
            if i not in matched_det:
                kf = ReferenceKalman(boxes[i], cfgs[labels[i]])
                self.tracks.append(ReferenceTrack(self.next_id, int(labels[i]), kf, float(scores[i]), serial[i]))
                self.next_id += 1

        out = []
        for trk in self.tracks:
            cfg = cfgs[trk.label]
            confirmed = trk.hits >= cfg.min_hits or self.frame_count <= cfg.min_hits
            if trk.misses <= cfg.output_coasted and confirmed and (not trk.extended or cfg.output_extended):
                out.append(trk)
        self.last_sources = np.array([t.source for t in out], dtype=np.int64)
        state = np.array([t.kf.x for t in out]).reshape(-1, 10)
        out_boxes = np.array([t.kf.box() for t in out]).reshape(-1, 7)
        velocities = state[:, 7:10].copy()
        if not in_world:
            out_boxes, velocities = transform_boxes(out_boxes, pose), velocities @ pose[:3, :3].T
        return Tracks(
            boxes=out_boxes,
            track_ids=np.array([t.track_id for t in out], dtype=np.int64),
            labels=np.array([t.label for t in out], dtype=np.int64),
            scores=np.array([t.score for t in out], dtype=np.float64),
            velocities=velocities,
        )
