"""3D detection metrics: KITTI-style AP11 / AP_R40 in BEV and 3D, and nuScenes-style centre-distance AP.

Inputs are arrays concatenated over frames (``frame`` keys tie boxes to frames), so thousands of frames are scored
in a few vectorised passes:

1. candidate pairs of the same frame and class (``simval.metrics.overlap``), rotated IoU in float64 or BEV centre
   distance;
2. greedy matching per frame by score: detections in descending score, each takes the free truth box it overlaps
   best (IoU >= threshold, or centre distance < threshold). Truth that must not be scored (another difficulty,
   outside the range, unseen by every sensor, a neighbouring class) is *ignored*: detections are matched to scored
   truth first, and a detection left over that still overlaps an ignored truth box is neither TP nor FP (KITTI's
   ``ignored_gt``, COCO's crowd rule). The matching is done for all frames at once, one detection rank per round;
   ``reference_match`` is the readable per-frame loop it is tested against;
3. KITTI's 41 recall points 0, 1/40, ..., 1: precision at each is the best precision reached at that recall or
   more; AP11 = mean of every 4th point (recall 0, 0.1, ..., 1), AP_R40 = mean of points 1..40. The devkit picks
   its points from the true positives' scores instead (``kitti_thresholds``), which shifts them when there are
   few objects; ``pr_curve(sampling='devkit')`` reproduces that for comparison. ``DEVKIT_RULES`` replaces steps 2
   and 3 by the devkit's own matching (truth order, re-matched per threshold; ``devkit_pr_curve``), which
   reproduces OpenPCDet's ``kitti_object_eval_python`` on KITTI files (``simval score``'s default there);
   nuScenes: precision interpolated at 101 recall points, recall <= 0.1 and precision <= 0.1 clipped.

Results are dataclasses holding the curves, not only the numbers. APs are in [0, 1] (multiply by 100 for tables).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from perception.core.classes import CLASS_NAMES, ObjectClass
from perception.core.types import Detections, Truth
from simval.metrics.overlap import may_reach_iou, nearby_same_frame_pairs, pair_iou_bev_3d

# IoU thresholds per ObjectClass index (Pedestrian, Car, Cyclist): the paper's (KITTI) and the loose set.
STRICT_IOU: tuple[float, float, float] = (0.5, 0.7, 0.5)
LOOSE_IOU: tuple[float, float, float] = (0.25, 0.5, 0.25)
CENTRE_DISTANCES: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)  # m, nuScenes
NUM_SAMPLE_POINTS = 41


@dataclass(frozen=True)
class Difficulty:
    """A difficulty level: truth outside it is ignored (neither found nor missed).

    Two families use it. The simulator's levels (``DIFFICULTIES``) count LiDAR points and occlusion; the KITTI
    devkit's (``simval.metrics.kitti_eval.KITTI_DIFFICULTIES``) use the 2-D box height, occlusion and truncation,
    with the devkit's comparisons: truth is outside the level when its height is ``<= min_height`` (so easy needs
    more than 40 px), and a detection lower than ``min_height`` is ignored at that level.
    """

    name: str
    min_points: int = 0  # LiDAR hits on the object
    max_occlusion: int = 2  # 0 visible, 1 partly, 2 largely occluded (KITTI 3 = unknown: outside every level)
    min_height: float = 0.0  # px, 2-D box height (KITTI files); 0 = not used
    max_truncation: float = np.inf  # fraction of the object outside the image (KITTI files); inf = not used

    @property
    def uses_image_boxes(self) -> bool:
        return self.min_height > 0 or np.isfinite(self.max_truncation)

    def describe(self) -> str:
        parts = [f"{self.name}:"]
        if self.min_points:
            parts.append(f">= {self.min_points} LiDAR points,")
        if self.min_height:
            parts.append(f"2-D height > {self.min_height:g} px,")
        parts.append(f"occlusion <= {self.max_occlusion}")
        if np.isfinite(self.max_truncation):
            parts[-1] += ","
            parts.append(f"truncation <= {self.max_truncation:g}")
        return " ".join(parts)


DIFFICULTIES: tuple[Difficulty, ...] = (
    Difficulty("easy", min_points=50, max_occlusion=0),
    Difficulty("moderate", min_points=20, max_occlusion=1),
    Difficulty("hard", min_points=5, max_occlusion=2),
)


@dataclass(frozen=True)
class ApRules:
    """How detections are matched and the precision-recall curve sampled.

    ``PROJECT_RULES`` (default): one greedy matching by descending score, IoU >= threshold, the exact 41-point
    sampling, unmatched detections flagged ``det_ignorable`` (KITTI DontCare areas) ignored. ``DEVKIT_RULES``: the
    KITTI devkit as OpenPCDet's ``kitti_object_eval_python`` computes it (``devkit_pr_curve``): truth boxes in file
    order each take a free detection (IoU > threshold), re-matched at each of the devkit's 41 score thresholds; no
    DontCare rule (the devkit applies it to the 2-D bbox metric only, not to BEV / 3-D).
    """

    name: str
    devkit_matching: bool  # truth-order matching re-done per threshold, devkit thresholds (else greedy by score)
    sampling: str  # pr_curve sampling of the project's matching: 'exact' or 'devkit'
    use_dontcare: bool  # unmatched detections flagged det_ignorable are ignored


PROJECT_RULES = ApRules("project (greedy by score, exact 41-point sampling)", False, "exact", True)
DEVKIT_RULES = ApRules("KITTI devkit (OpenPCDet kitti_object_eval_python)", True, "devkit", False)


@dataclass(frozen=True)
class RangeFilter:
    """Region scored, in the ego / LiDAR frame: truth outside is ignored, detections outside are dropped."""

    x_min: float = -np.inf  # m
    x_max: float = np.inf  # m
    y_min: float = -np.inf  # m
    y_max: float = np.inf  # m
    max_distance: float = np.inf  # m, BEV distance from the sensor
    min_distance: float = 0.0  # m, BEV distance from the sensor (distance bins)

    def inside(self, boxes: np.ndarray) -> np.ndarray:
        b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
        x, y = b[:, 0], b[:, 1]
        return (
            (x >= self.x_min)
            & (x <= self.x_max)
            & (y >= self.y_min)
            & (y <= self.y_max)
            & (np.hypot(x, y) <= self.max_distance)
            & (np.hypot(x, y) >= self.min_distance)
        )


WHEELCHAIR_RANGE = RangeFilter(x_min=0.0, x_max=15.0, y_min=-10.0, y_max=10.0)  # the paper's perception range


@dataclass(frozen=True)
class PrCurve:
    """A precision-recall curve sampled at KITTI's 41 recall points, and its two APs."""

    recall: np.ndarray  # (41,) recall of the operating point used for each sample point (0 where not reached)
    precision: np.ndarray  # (41,) precision at recall 0, 1/40, ..., 1; monotone non-increasing
    thresholds: np.ndarray  # (<= 41,) score threshold of each reached sample point
    num_gt: int
    num_det: int  # detections scored (not ignored)

    @property
    def ap11(self) -> float:
        return float(self.precision[::4].sum() / 11.0)

    @property
    def ap40(self) -> float:
        return float(self.precision[1:].sum() / 40.0)

    def as_dict(self) -> dict:
        return {"ap11": self.ap11, "ap40": self.ap40, "num_gt": self.num_gt, "num_det": self.num_det}


@dataclass(frozen=True)
class CentreDistanceAp:
    """nuScenes-style AP of one class at one centre-distance threshold."""

    distance: float  # m
    ap: float
    recall: np.ndarray  # (101,) recall grid
    precision: np.ndarray  # (101,) interpolated precision


@dataclass
class DetectionResult:
    """Per class name: ``iou[mode][difficulty] -> PrCurve`` and the centre-distance APs."""

    iou_thresholds: tuple[float, float, float]
    rules: str = PROJECT_RULES.name
    levels: tuple[str, ...] = ()  # Difficulty.describe() of each level used
    iou: dict[str, dict[str, dict[str, PrCurve]]] = field(default_factory=dict)  # class -> mode -> difficulty
    centre: dict[str, list[CentreDistanceAp]] = field(default_factory=dict)  # class -> one per distance

    def ap(self, cls: str, mode: str = "3d", difficulty: str = "moderate", metric: str = "ap40") -> float:
        return getattr(self.iou[cls][mode][difficulty], metric)

    @property
    def centre_map(self) -> float:
        """Mean over classes and distance thresholds (classes without truth excluded)."""
        aps = [a.ap for cls, v in self.centre.items() for a in v if self._has_truth(cls)]
        return float(np.mean(aps)) if aps else float("nan")

    def _has_truth(self, cls: str) -> bool:
        return any(c.num_gt > 0 for m in self.iou.get(cls, {}).values() for c in m.values())

    def as_dict(self) -> dict:
        return {
            "iou_thresholds": dict(zip(CLASS_NAMES, self.iou_thresholds, strict=True)),
            "rules": self.rules,
            "levels": list(self.levels),
            "iou": {
                c: {m: {d: curve.as_dict() for d, curve in v.items()} for m, v in modes.items()}
                for c, modes in self.iou.items()
            },
            "centre_distance": {c: {f"{a.distance:g}m": a.ap for a in v} for c, v in self.centre.items()},
            "centre_map": self.centre_map,
        }


# ---------------------------------------------------------------------------------------------------------------------
# matching


def _rank_in_frame(frame: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """(D,) rank of each detection within its frame by descending score (ties: input order)."""
    order = np.lexsort((np.arange(len(scores)), -scores, frame))
    f_sorted = frame[order]
    start = np.r_[0, np.flatnonzero(np.diff(f_sorted)) + 1]
    counts = np.diff(np.r_[start, len(order)])
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order)) - np.repeat(start, counts)
    return rank


def _greedy(pair_det, pair_gt, quality, rank, num_gt: int, num_det: int) -> np.ndarray:
    """Greedy matching, one detection rank per round. Pairs (K,) with quality (higher is better) -> (D,) gt or -1."""
    match = np.full(num_det, -1, np.int64)
    if len(pair_det) == 0:
        return match
    taken = np.zeros(num_gt, bool)
    pr = rank[pair_det]
    order = np.lexsort((-quality, pair_det, pr))  # by round, then detection, then best quality first
    pr_sorted = pr[order]
    bounds = np.searchsorted(pr_sorted, np.arange(pr_sorted[-1] + 2))
    for r in range(len(bounds) - 1):
        sel = order[bounds[r] : bounds[r + 1]]
        sel = sel[~taken[pair_gt[sel]]]
        if len(sel) == 0:
            continue
        d = pair_det[sel]
        first = np.r_[True, d[1:] != d[:-1]]  # best free truth per detection (sorted by quality within d)
        best = sel[first]
        match[pair_det[best]] = pair_gt[best]
        taken[pair_gt[best]] = True
    return match


def _match_pairs(ig, idt, quality, gt_ignored, rank, num_gt, num_det, det_ignorable):
    """Greedy matching from admissible candidate pairs: scored truth first, then the ignore rule."""
    scored = ~gt_ignored[ig]
    match = _greedy(idt[scored], ig[scored], quality[scored], rank, num_gt, num_det)
    tp = match >= 0
    near_ignored = np.zeros(num_det, bool)
    near_ignored[idt[~scored]] = True
    ignored = ~tp & near_ignored
    if det_ignorable is not None:
        ignored |= ~tp & np.asarray(det_ignorable, bool)
    return tp, ignored


def _iou_candidates(gt_frame, gt_boxes, det_frame, det_boxes, min_iou):
    """Same-frame pairs that can reach ``min_iou``, with their BEV and 3D IoU: ig, idt, {'bev': (K,), '3d': (K,)}."""
    if len(gt_boxes) == 0 or len(det_boxes) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), {"bev": np.zeros(0), "3d": np.zeros(0)}
    reach = 0.5 * (np.hypot(gt_boxes[:, 3], gt_boxes[:, 4]).max() + np.hypot(det_boxes[:, 3], det_boxes[:, 4]).max())
    ig, idt = nearby_same_frame_pairs(gt_frame, gt_boxes[:, :2], det_frame, det_boxes[:, :2], reach * (1 + 1e-9))
    ok = may_reach_iou(gt_boxes, det_boxes, ig, idt, min_iou)
    ig, idt = ig[ok], idt[ok]
    bev, iou3 = pair_iou_bev_3d(gt_boxes[ig], det_boxes[idt])
    return ig, idt, {"bev": bev, "3d": iou3}


def match_detections(
    gt_frame: np.ndarray,
    gt_boxes: np.ndarray,
    gt_ignored: np.ndarray,
    det_frame: np.ndarray,
    det_boxes: np.ndarray,
    det_scores: np.ndarray,
    threshold: float,
    metric: str = "3d",
    det_ignorable: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy per-frame matching of one class. Returns (D,) ``tp`` and (D,) ``ignored`` flags.

    ``metric``: 'bev' or '3d' (IoU >= threshold) or 'centre' (BEV centre distance < threshold, metres).
    ``det_ignorable`` (D,): detections that are ignored when unmatched (e.g. inside a KITTI DontCare area).
    """
    gt_frame, det_frame = np.asarray(gt_frame, np.int64), np.asarray(det_frame, np.int64)
    gt_boxes = np.asarray(gt_boxes, np.float64).reshape(-1, 7)
    det_boxes = np.asarray(det_boxes, np.float64).reshape(-1, 7)
    det_scores = np.asarray(det_scores, np.float64)
    gt_ignored = np.asarray(gt_ignored, bool)
    if metric == "centre":
        ig, idt = nearby_same_frame_pairs(gt_frame, gt_boxes[:, :2], det_frame, det_boxes[:, :2], threshold)
        dist = np.hypot(gt_boxes[ig, 0] - det_boxes[idt, 0], gt_boxes[ig, 1] - det_boxes[idt, 1])
        ok = dist < threshold
        ig, idt, quality = ig[ok], idt[ok], -dist[ok]
    elif metric in ("bev", "3d"):
        ig, idt, ious = _iou_candidates(gt_frame, gt_boxes, det_frame, det_boxes, threshold)
        ok = ious[metric] >= threshold
        ig, idt, quality = ig[ok], idt[ok], ious[metric][ok]
    else:
        raise ValueError(f"metric must be 'bev', '3d' or 'centre', got {metric!r}")
    rank = _rank_in_frame(det_frame, det_scores)
    return _match_pairs(ig, idt, quality, gt_ignored, rank, len(gt_boxes), len(det_boxes), det_ignorable)


def reference_match(
    gt_frame, gt_boxes, gt_ignored, det_frame, det_boxes, det_scores, threshold, metric="3d", det_ignorable=None
):
    """Readable per-frame, per-detection loop defining ``match_detections`` (for tests)."""
    from perception.core.iou import reference_iou

    gt_boxes = np.asarray(gt_boxes, np.float64).reshape(-1, 7)
    det_boxes = np.asarray(det_boxes, np.float64).reshape(-1, 7)
    tp = np.zeros(len(det_boxes), bool)
    ignored = np.zeros(len(det_boxes), bool)

    def quality(g, d):
        if metric == "centre":
            dist = float(np.hypot(*(gt_boxes[g, :2] - det_boxes[d, :2])))
            return -dist, dist < threshold
        q = reference_iou(gt_boxes[g], det_boxes[d], mode=metric)
        return q, q >= threshold

    for f in np.unique(det_frame):
        dets = [int(d) for d in np.flatnonzero(det_frame == f)]
        dets.sort(key=lambda d: -det_scores[d])  # stable: ties keep input order
        gts = [int(g) for g in np.flatnonzero(gt_frame == f)]
        taken = set()
        for d in dets:
            best, best_q = -1, -np.inf
            for g in gts:
                q, ok = quality(g, d)
                if ok and not gt_ignored[g] and g not in taken and q > best_q:
                    best, best_q = g, q
            if best >= 0:
                tp[d] = True
                taken.add(best)
            else:
                near = any(quality(g, d)[1] for g in gts if gt_ignored[g])
                ignored[d] = near or (det_ignorable is not None and bool(det_ignorable[d]))
    return tp, ignored


# ---------------------------------------------------------------------------------------------------------------------
# the KITTI devkit's matching (OpenPCDet kitti_object_eval_python: clean_data, compute_statistics_jit, eval_class)
#
# Per class and difficulty the devkit labels truth 0 (scored), 1 (ignored: neighbouring class Van / Person_sitting,
# or outside the level) or -1 (other classes: absent), detections 0 (scored), 1 (ignored: lower than the level's
# minimum 2-D height, whatever their class) or -1 (other classes: absent). Truth boxes are visited in file order; each
# takes one free detection with IoU > threshold. An ignored truth box or an ignored detection so matched is neither
# TP nor FP ("absorbed"). Threshold pass (all detections): the highest-scoring candidate; the TP scores give 41
# thresholds (``kitti_thresholds``). Counting pass, once per threshold t with the detections scoring >= t: the
# candidate of highest IoU among scored detections, else the first ignored one; FP = scored detections left free.


def _truth_order_assign(pair_gt, pair_det, keys, gt_rank, num_gt: int, num_det: int) -> np.ndarray:
    """Truth boxes by rank (one per frame per round) each take their best free detection: (num_gt,) det or -1.

    ``keys``: lexsort keys of the pairs, last primary, smaller is better. Frames are independent, so round r
    serves the r-th truth box of every frame at once."""
    match = np.full(num_gt, -1, np.int64)
    if len(pair_gt) == 0:
        return match
    taken = np.zeros(num_det, bool)
    r = gt_rank[pair_gt]
    order = np.lexsort((*keys, pair_gt, r))
    r_sorted = r[order]
    bounds = np.searchsorted(r_sorted, np.arange(r_sorted[-1] + 2))
    for k in range(len(bounds) - 1):
        sel = order[bounds[k] : bounds[k + 1]]
        sel = sel[~taken[pair_det[sel]]]
        if len(sel) == 0:
            continue
        g = pair_gt[sel]
        best = sel[np.r_[True, g[1:] != g[:-1]]]
        match[pair_gt[best]] = pair_det[best]
        taken[pair_det[best]] = True
    return match


def devkit_pr_curve(gt_frame, gt_ignored, det_scores, det_ignored, pair_gt, pair_det, overlap) -> PrCurve:
    """The devkit's 41-point curve of one class and difficulty from candidate pairs (IoU > threshold already).

    Truth (G,) in file order within each frame with ``gt_ignored`` flags; detections (D,) with scores and
    ``det_ignored`` flags (same frames; the frame of a detection is that of its pairs). ``reference_devkit_counts``
    is the per-frame loop it is tested against."""
    gt_frame = np.asarray(gt_frame, np.int64)
    gt_ignored = np.asarray(gt_ignored, bool)
    scores = np.asarray(det_scores, np.float64)
    det_ignored = np.asarray(det_ignored, bool)
    pair_gt, pair_det = np.asarray(pair_gt, np.int64), np.asarray(pair_det, np.int64)
    overlap = np.asarray(overlap, np.float64)
    G, D = len(gt_frame), len(scores)
    num_gt = int((~gt_ignored).sum())
    recall = np.zeros(NUM_SAMPLE_POINTS)
    precision = np.zeros(NUM_SAMPLE_POINTS)
    num_det = int((~det_ignored).sum())
    rank = _rank_in_frame(gt_frame, -np.arange(G, dtype=np.float64))  # file order
    # threshold pass: highest score (first detection on ties)
    m = _truth_order_assign(pair_gt, pair_det, (pair_det, -scores[pair_det]), rank, G, D)
    hit = (m >= 0) & ~gt_ignored
    hit[hit] = ~det_ignored[m[hit]]
    thr = kitti_thresholds(scores[m[hit]], max(num_gt, 1)) if num_gt else np.zeros(0)
    T = len(thr)
    if T == 0:
        return PrCurve(recall, precision, thr, num_gt, num_det)
    # counting pass at every threshold at once: pair copies (t, k) for the detections scoring >= thr[t]
    tt, kk = np.nonzero(scores[pair_det][None, :] >= thr[:, None])
    pg, pd = tt * G + pair_gt[kk], tt * D + pair_det[kk]
    ign = det_ignored[pair_det[kk]]
    keys = (pair_det[kk], np.where(ign, 0.0, -overlap[kk]), ign)  # scored first, best IoU, then file order
    m = _truth_order_assign(pg, pd, keys, np.tile(rank, T), T * G, T * D).reshape(T, G)
    matched = m >= 0
    det_of = np.where(matched, m % max(D, 1), 0)
    tp = (matched & ~gt_ignored[None, :] & ~det_ignored[det_of]).sum(1)
    fn = (~matched & ~gt_ignored[None, :]).sum(1)
    assigned = np.zeros((T, D), bool)
    assigned[np.nonzero(matched)[0], det_of[matched]] = True
    above = scores[None, :] >= thr[:, None]
    fp = (above & ~det_ignored[None, :] & ~assigned).sum(1)
    recall[:T] = tp / np.maximum(tp + fn, 1)
    precision[:T] = tp / np.maximum(tp + fp, 1)
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    recall = np.maximum.accumulate(recall[::-1])[::-1]
    return PrCurve(recall, precision, thr, num_gt, num_det)


def reference_devkit_counts(overlaps, gt_ignored, det_ignored, scores, min_overlap, thresh=0.0, compute_fp=False):
    """One frame of OpenPCDet's ``compute_statistics_jit`` (metric BEV / 3-D, no AOS), written out (for tests).

    ``overlaps`` (D, G); flags as ``devkit_pr_curve`` (classes outside are simply left out). Returns
    (tp, fp, fn, TP scores)."""
    D, G = len(scores), len(gt_ignored)
    assigned = [False] * D
    below = [compute_fp and scores[j] < thresh for j in range(D)]
    NO = -10000000
    tp = fp = fn = 0
    tp_scores = []
    for i in range(G):
        det_idx, valid, max_overlap, assigned_ignored = -1, NO, 0.0, False
        for j in range(D):
            if assigned[j] or below[j]:
                continue
            o = overlaps[j, i]
            if not compute_fp and o > min_overlap and scores[j] > valid:
                det_idx, valid = j, scores[j]
            elif compute_fp and o > min_overlap and (o > max_overlap or assigned_ignored) and not det_ignored[j]:
                max_overlap, det_idx, valid, assigned_ignored = o, j, 1, False
            elif compute_fp and o > min_overlap and valid == NO and det_ignored[j]:
                det_idx, valid, assigned_ignored = j, 1, True
        if valid == NO and not gt_ignored[i]:
            fn += 1
        elif valid != NO and (gt_ignored[i] or det_ignored[det_idx]):
            assigned[det_idx] = True
        elif valid != NO:
            tp += 1
            tp_scores.append(scores[det_idx])
            assigned[det_idx] = True
    if compute_fp:
        fp = sum(1 for j in range(D) if not (assigned[j] or det_ignored[j] or below[j]))
    return tp, fp, fn, tp_scores


# ---------------------------------------------------------------------------------------------------------------------
# precision-recall


def kitti_thresholds(tp_scores: np.ndarray, num_gt: int, num_sample_points: int = NUM_SAMPLE_POINTS) -> np.ndarray:
    """Score thresholds at recall steps of 1 / (num_sample_points - 1) (the KITTI devkit's ``get_thresholds``)."""
    scores = np.sort(np.asarray(tp_scores, dtype=np.float64))[::-1]
    thresholds = []
    current = 0.0
    n = len(scores)
    for i, score in enumerate(scores.tolist()):
        left = (i + 1) / num_gt
        right = (i + 2) / num_gt if i < n - 1 else left
        if (right - current) < (current - left) and i < n - 1:
            continue
        thresholds.append(score)
        current += 1.0 / (num_sample_points - 1.0)
    return np.asarray(thresholds)


def pr_curve(scores: np.ndarray, tp: np.ndarray, ignored: np.ndarray, num_gt: int, sampling: str = "exact") -> PrCurve:
    """41-point precision-recall curve of one class from per-detection scores and TP / ignored flags.

    ``sampling='exact'`` (default): precision at recall r_i = i / 40 is the best precision of any score threshold
    reaching recall >= r_i. ``sampling='devkit'``: the KITTI devkit's approximation, one point per threshold of
    ``kitti_thresholds``; it agrees with 'exact' for large truth counts, but with few objects each true positive
    takes one sample point (a perfect detector on 40 objects gets AP_R40 0.975), so 'exact' is the default here.
    """
    scores = np.asarray(scores, np.float64)
    keep = ~np.asarray(ignored, bool)
    s, t = scores[keep], np.asarray(tp, bool)[keep]
    recall = np.zeros(NUM_SAMPLE_POINTS)
    precision = np.zeros(NUM_SAMPLE_POINTS)
    if num_gt == 0:
        return PrCurve(recall, precision, np.zeros(0), 0, int(keep.sum()))
    order = np.argsort(-s, kind="stable")
    s_desc, cum_tp = s[order], np.cumsum(t[order])
    if sampling == "devkit":
        thr = kitti_thresholds(s[t], num_gt)
        n_above = np.searchsorted(-s_desc, -thr, side="right")  # detections with score >= threshold
        tp_at = cum_tp[n_above - 1]
        k = len(thr)
        recall[:k] = tp_at / num_gt
        precision[:k] = tp_at / n_above
        precision = np.maximum.accumulate(precision[::-1])[::-1]
        return PrCurve(recall, precision, thr, int(num_gt), int(keep.sum()))
    if sampling != "exact":
        raise ValueError(f"sampling must be 'exact' or 'devkit', got {sampling!r}")
    if len(s_desc) == 0:
        return PrCurve(recall, precision, np.zeros(0), int(num_gt), 0)
    last_of_tie = np.r_[s_desc[1:] != s_desc[:-1], True]  # operating points: every distinct score threshold
    n_above = np.flatnonzero(last_of_tie) + 1
    rec_pts = cum_tp[n_above - 1] / num_gt
    prec_pts = cum_tp[n_above - 1] / n_above
    best_after = np.maximum.accumulate(prec_pts[::-1])[::-1]  # best precision at recall >= rec_pts[k]
    grid = np.linspace(0.0, 1.0, NUM_SAMPLE_POINTS)
    first = np.searchsorted(rec_pts, grid - 1e-12, side="left")  # first point with recall >= r_i
    reached = first < len(rec_pts)
    precision[reached] = best_after[first[reached]]
    recall[reached] = rec_pts[first[reached]]
    thresholds = s_desc[n_above[first[reached]] - 1]
    return PrCurve(recall, precision, thresholds, int(num_gt), int(keep.sum()))


def centre_ap(scores, tp, ignored, num_gt: int, distance: float, min_recall=0.1, min_precision=0.1):
    """nuScenes ``calc_ap``: precision interpolated on 101 recall points, low recall / precision clipped."""
    rec_grid = np.linspace(0.0, 1.0, 101)
    keep = ~np.asarray(ignored, bool)
    s, t = np.asarray(scores, np.float64)[keep], np.asarray(tp, bool)[keep]
    if num_gt == 0 or len(s) == 0:
        return CentreDistanceAp(distance, 0.0, rec_grid, np.zeros(101))
    order = np.argsort(-s, kind="stable")
    ctp = np.cumsum(t[order]).astype(np.float64)
    cfp = np.cumsum(~t[order]).astype(np.float64)
    prec = ctp / (ctp + cfp)
    rec = ctp / num_gt
    p_interp = np.interp(rec_grid, rec, prec, right=0)
    clipped = np.clip(p_interp[round(100 * min_recall) + 1 :] - min_precision, 0.0, None)
    return CentreDistanceAp(distance, float(np.mean(clipped)) / (1.0 - min_precision), rec_grid, p_interp)


# ---------------------------------------------------------------------------------------------------------------------
# whole evaluation


@dataclass
class DetectionSet:
    """Truth and detections of many frames, concatenated (build with ``from_frames``)."""

    gt_frame: np.ndarray  # (G,) int
    gt_boxes: np.ndarray  # (G, 7) ego frame
    gt_labels: np.ndarray  # (G,) ObjectClass
    gt_num_points: np.ndarray  # (G,) LiDAR hits
    gt_occlusion: np.ndarray  # (G,) 0..2
    gt_dontcare: np.ndarray  # (G,) bool: ignored at every difficulty (unseen, neighbouring class, ...)
    det_frame: np.ndarray  # (D,) int
    det_boxes: np.ndarray  # (D, 7)
    det_labels: np.ndarray  # (D,)
    det_scores: np.ndarray  # (D,)
    det_ignorable: np.ndarray | None = None  # (D,) bool: ignored when unmatched (KITTI DontCare areas)
    gt_height: np.ndarray | None = None  # (G,) px, 2-D box height (KITTI files; needed by KITTI_DIFFICULTIES)
    gt_truncation: np.ndarray | None = None  # (G,) 0..1 (KITTI files)
    det_height: np.ndarray | None = None  # (D,) px, 2-D box height (KITTI files)

    def truth_outside(self, idx: np.ndarray, diff: Difficulty) -> np.ndarray:
        """(len(idx),) truth boxes ``idx`` outside difficulty ``diff`` (ignored there)."""
        out = (self.gt_num_points[idx] < diff.min_points) | (self.gt_occlusion[idx] > diff.max_occlusion)
        if diff.uses_image_boxes:
            if self.gt_height is None or self.gt_truncation is None:
                raise ValueError(
                    f"difficulty {diff.describe()!r} needs 2-D box heights and truncation (KITTI files); this "
                    "set has none (simulated truth uses DIFFICULTIES)"
                )
            out |= (self.gt_height[idx] <= diff.min_height) | (self.gt_truncation[idx] > diff.max_truncation)
        return out

    def detection_too_small(self, idx: np.ndarray, diff: Difficulty) -> np.ndarray:
        """(len(idx),) detections ``idx`` lower than the level's minimum 2-D height (ignored there)."""
        if diff.min_height <= 0 or self.det_height is None:
            return np.zeros(len(idx), bool)
        return self.det_height[idx] < diff.min_height

    @staticmethod
    def from_frames(truths: Sequence[Truth], detections: Sequence[Detections]) -> DetectionSet:
        """One ``Truth`` and one ``Detections`` per frame; truth that no sensor sees is don't-care."""
        if len(truths) != len(detections):
            raise ValueError(f"got {len(truths)} truth frames but {len(detections)} detection frames")
        for i, (t, d) in enumerate(zip(truths, detections, strict=True)):
            for name, arr, n in (("labels", t.labels, len(t.boxes)), ("num_points", t.num_points, len(t.boxes))):
                if len(arr) != n:
                    raise ValueError(f"truth frame {i}: {name} has {len(arr)} entries for {n} boxes")
            if len(d.scores) != len(d.boxes) or len(d.labels) != len(d.boxes):
                raise ValueError(f"detection frame {i}: scores / labels do not match the {len(d.boxes)} boxes")
            for what, b in (("truth", t.boxes), ("detection", d.boxes)):
                b = np.asarray(b, np.float64).reshape(-1, 7)
                if not np.all(np.isfinite(b)):
                    raise ValueError(f"{what} frame {i}: box {int(np.argwhere(~np.isfinite(b))[0, 0])} is not finite")

        def cat(items, attr, shape, dtype):
            arrs = [np.asarray(getattr(x, attr), dtype).reshape(shape) for x in items]
            return np.concatenate(arrs) if arrs else np.zeros((0,) + shape[1:], dtype)

        gt_n = [len(t.boxes) for t in truths]
        det_n = [len(d.boxes) for d in detections]
        occl = [t.occlusion if len(t.occlusion) == len(t.boxes) else np.zeros(len(t.boxes), np.int64) for t in truths]
        unseen = [t.unseen if len(t.visible) == len(t.boxes) else t.num_points == 0 for t in truths]
        return DetectionSet(
            gt_frame=np.repeat(np.arange(len(truths)), gt_n),
            gt_boxes=cat(truths, "boxes", (-1, 7), np.float64),
            gt_labels=cat(truths, "labels", (-1,), np.int64),
            gt_num_points=cat(truths, "num_points", (-1,), np.int64),
            gt_occlusion=np.concatenate(occl).astype(np.int64) if occl else np.zeros(0, np.int64),
            gt_dontcare=np.concatenate(unseen).astype(bool) if unseen else np.zeros(0, bool),
            det_frame=np.repeat(np.arange(len(detections)), det_n),
            det_boxes=cat(detections, "boxes", (-1, 7), np.float64),
            det_labels=cat(detections, "labels", (-1,), np.int64),
            det_scores=cat(detections, "scores", (-1,), np.float64),
        )


@dataclass
class MatchRows:
    """The per-detection outcome of one class's greedy matching (``PROJECT_RULES``) for K curves: what the curves are
    computed from. The matching is per frame, so rows of frames matched apart and concatenated in frame order
    (``concat``) give the curves of matching those frames together (``simval.report.detection_scoring``)."""

    scores: np.ndarray  # (D,) scores of the class's detections in the scored range, in frame order
    tp: np.ndarray  # (K, D) bool
    ignored: np.ndarray  # (K, D) bool
    num_gt: np.ndarray  # (K,) int, truth boxes scored per curve

    @staticmethod
    def concat(parts: Sequence[MatchRows]) -> MatchRows:
        return MatchRows(
            np.concatenate([p.scores for p in parts]),
            np.concatenate([p.tp for p in parts], axis=1),
            np.concatenate([p.ignored for p in parts], axis=1),
            np.sum([p.num_gt for p in parts], axis=0),
        )


@dataclass(frozen=True)
class ClassRows:
    """One class's rows: ``iou`` one curve per (mode, difficulty), modes outer; ``centre`` one per distance."""

    iou: MatchRows
    centre: MatchRows


@dataclass
class _ClassData:
    """The truth (``g``) and detections (``d``) of one class that an evaluation scores, with their fields."""

    g: np.ndarray  # (G,) indices into the set's truth
    d: np.ndarray  # (D,) indices into the set's detections
    own: np.ndarray  # (D,) bool: of the class (others take part only as the devkit's small ignored detections)
    det_ign: np.ndarray | None  # (D,) DontCare flags when the rules use them
    base_ignored: np.ndarray  # (G,) truth ignored at every difficulty (don't-care, outside the range)
    loosest: np.ndarray  # (G,) truth ignored by the centre-distance APs
    gf: np.ndarray
    gb: np.ndarray
    df: np.ndarray
    db: np.ndarray
    ds: np.ndarray


def _class_data(data, cls, difficulties, gt_in, det_in, rules, max_height) -> _ClassData:
    g = np.flatnonzero(data.gt_labels == int(cls))
    is_cls = data.det_labels == int(cls)
    if rules.devkit_matching and data.det_height is not None and max_height > 0:
        # the devkit ignores (rather than drops) detections of any class under the level's minimum height
        d = np.flatnonzero((is_cls | (data.det_height < max_height)) & det_in)
    else:
        d = np.flatnonzero(is_cls & det_in)
    dontcare = data.det_ignorable if rules.use_dontcare else None
    base_ignored = data.gt_dontcare[g] | ~gt_in[g]
    if any(x.uses_image_boxes for x in difficulties):
        loosest = base_ignored.copy()
        if difficulties:
            loosest |= np.logical_and.reduce([data.truth_outside(g, x) for x in difficulties])
    else:
        loosest = base_ignored | (data.gt_num_points[g] < min((x.min_points for x in difficulties), default=0))
    return _ClassData(
        g,
        d,
        is_cls[d],
        None if dontcare is None else dontcare[d],
        base_ignored,
        loosest,
        data.gt_frame[g],
        data.gt_boxes[g],
        data.det_frame[d],
        data.det_boxes[d],
        data.det_scores[d],
    )


def _iou_rows(data, c: _ClassData, thr: float, difficulties, modes) -> MatchRows:
    """The project's greedy matching of one class at IoU ``thr``, per mode and difficulty."""
    rank = _rank_in_frame(c.df, c.ds)
    ig, idt, ious = _iou_candidates(c.gf, c.gb, c.df, c.db, thr)  # computed once, reused for every difficulty
    tps, igns, num_gt = [], [], []
    for mode in modes:
        ok = ious[mode] >= thr
        pairs = (ig[ok], idt[ok], ious[mode][ok])
        for diff in difficulties:
            ign = c.base_ignored | data.truth_outside(c.g, diff)
            small = data.detection_too_small(c.d, diff)
            ignorable = small if c.det_ign is None else (small | c.det_ign)
            tp, ignored = _match_pairs(*pairs, ign, rank, len(c.g), len(c.d), ignorable)
            tps.append(tp)
            igns.append(ignored)
            num_gt.append(int((~ign).sum()))
    return _rows(c.ds, tps, igns, num_gt)


def _centre_rows(c: _ClassData, centre_distances) -> MatchRows:
    """The greedy matching of one class's own detections by BEV centre distance, per distance threshold."""
    own = np.flatnonzero(c.own)
    cg, cd = nearby_same_frame_pairs(c.gf, c.gb[:, :2], c.df[own], c.db[own, :2], max(centre_distances, default=0.0))
    dist = np.hypot(c.gb[cg, 0] - c.db[own[cd], 0], c.gb[cg, 1] - c.db[own[cd], 1])
    rank = _rank_in_frame(c.df[own], c.ds[own])
    ign = None if c.det_ign is None else c.det_ign[own]
    tps, igns = [], []
    for dmax in centre_distances:
        ok = dist < dmax
        tp, ignored = _match_pairs(cg[ok], cd[ok], -dist[ok], c.loosest, rank, len(c.g), len(own), ign)
        tps.append(tp)
        igns.append(ignored)
    return _rows(c.ds[own], tps, igns, [int((~c.loosest).sum())] * len(centre_distances))


def _rows(scores, tps, igns, num_gt) -> MatchRows:
    shape = (len(num_gt), len(scores))
    return MatchRows(
        np.asarray(scores, np.float64),
        np.array(tps, bool).reshape(shape),
        np.array(igns, bool).reshape(shape),
        np.array(num_gt, np.int64),
    )


def detection_rows(
    data: DetectionSet,
    iou_thresholds: tuple[float, float, float] = STRICT_IOU,
    difficulties: Sequence[Difficulty] = DIFFICULTIES,
    modes: Sequence[str] = ("bev", "3d"),
    range_filter: RangeFilter | None = None,
    centre_distances: Sequence[float] = CENTRE_DISTANCES,
    classes: Sequence[ObjectClass] = tuple(ObjectClass),
    use_dontcare: bool = True,
) -> dict[str, ClassRows]:
    """Class name -> the ``PROJECT_RULES`` matching of ``evaluate_detection`` as rows (``detection_result`` makes
    the curves from them)."""
    rules = PROJECT_RULES if use_dontcare else replace(PROJECT_RULES, use_dontcare=False)
    gt_in = np.ones(len(data.gt_boxes), bool) if range_filter is None else range_filter.inside(data.gt_boxes)
    det_in = np.ones(len(data.det_boxes), bool) if range_filter is None else range_filter.inside(data.det_boxes)
    out = {}
    for cls in classes:
        c = _class_data(data, cls, difficulties, gt_in, det_in, rules, 0.0)
        out[CLASS_NAMES[int(cls)]] = ClassRows(
            _iou_rows(data, c, iou_thresholds[int(cls)], difficulties, modes), _centre_rows(c, centre_distances)
        )
    return out


def _centre_aps(rows: MatchRows, centre_distances) -> list[CentreDistanceAp]:
    return [
        centre_ap(rows.scores, rows.tp[k], rows.ignored[k], int(rows.num_gt[k]), dmax)
        for k, dmax in enumerate(centre_distances)
    ]


def detection_result(
    rows: dict[str, ClassRows],
    iou_thresholds: tuple[float, float, float] = STRICT_IOU,
    difficulties: Sequence[Difficulty] = DIFFICULTIES,
    modes: Sequence[str] = ("bev", "3d"),
    centre_distances: Sequence[float] = CENTRE_DISTANCES,
    rules: ApRules = PROJECT_RULES,
) -> DetectionResult:
    """The curves and APs of ``detection_rows`` (the same arguments): ``evaluate_detection`` under project rules."""
    result = DetectionResult(tuple(iou_thresholds), rules.name, tuple(x.describe() for x in difficulties))
    for name, r in rows.items():
        result.iou[name] = {}
        for m, mode in enumerate(modes):
            result.iou[name][mode] = {}
            for j, diff in enumerate(difficulties):
                k = m * len(difficulties) + j  # the rows' curve of (mode, difficulty)
                curve = pr_curve(r.iou.scores, r.iou.tp[k], r.iou.ignored[k], int(r.iou.num_gt[k]), rules.sampling)
                result.iou[name][mode][diff.name] = curve
        result.centre[name] = _centre_aps(r.centre, centre_distances)
    return result


def evaluate_detection(
    data: DetectionSet,
    iou_thresholds: tuple[float, float, float] = STRICT_IOU,
    difficulties: Sequence[Difficulty] = DIFFICULTIES,
    modes: Sequence[str] = ("bev", "3d"),
    range_filter: RangeFilter | None = None,
    centre_distances: Sequence[float] = CENTRE_DISTANCES,
    classes: Sequence[ObjectClass] = tuple(ObjectClass),
    rules: ApRules = PROJECT_RULES,
) -> DetectionResult:
    """AP11 / AP_R40 per class, mode and difficulty, and the centre-distance APs (at the loosest difficulty).

    ``rules``: ``PROJECT_RULES`` or ``DEVKIT_RULES`` (``ApRules``). Under either, truth outside a difficulty is
    ignored and detections under its minimum 2-D height (KITTI levels) are ignored; the centre-distance APs always
    use the project's greedy matching (under the project's rules: ``detection_result`` of ``detection_rows``)."""
    if not rules.devkit_matching:
        rows = detection_rows(
            data, iou_thresholds, difficulties, modes, range_filter, centre_distances, classes, rules.use_dontcare
        )
        return detection_result(rows, iou_thresholds, difficulties, modes, centre_distances, rules)
    result = DetectionResult(tuple(iou_thresholds), rules.name, tuple(x.describe() for x in difficulties))
    gt_in = np.ones(len(data.gt_boxes), bool) if range_filter is None else range_filter.inside(data.gt_boxes)
    det_in = np.ones(len(data.det_boxes), bool) if range_filter is None else range_filter.inside(data.det_boxes)
    max_height = max((x.min_height for x in difficulties), default=0.0)
    for cls in classes:
        name = CLASS_NAMES[int(cls)]
        c = _class_data(data, cls, difficulties, gt_in, det_in, rules, max_height)
        thr = iou_thresholds[int(cls)]
        ig, idt, ious = _iou_candidates(c.gf, c.gb, c.df, c.db, thr)  # computed once, reused for every difficulty
        result.iou[name] = {}
        for mode in modes:
            ok = ious[mode] > thr
            pairs = (ig[ok], idt[ok], ious[mode][ok])
            result.iou[name][mode] = {}
            for diff in difficulties:
                ign = c.base_ignored | data.truth_outside(c.g, diff)
                small = data.detection_too_small(c.d, diff)
                present = c.own | small  # other classes take part only as ignored small detections
                keep = present[pairs[1]]
                sub = np.flatnonzero(present)
                remap = np.cumsum(present) - 1
                result.iou[name][mode][diff.name] = devkit_pr_curve(
                    c.gf, ign, c.ds[sub], small[sub], pairs[0][keep], remap[pairs[1][keep]], pairs[2][keep]
                )
        result.centre[name] = _centre_aps(_centre_rows(c, centre_distances), centre_distances)
    return result
