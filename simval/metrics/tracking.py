"""Multi-object tracking metrics: CLEAR MOT + identity metrics, HOTA, and AB3DMOT's recall-integrated sAMOTA.

Three evaluations, each following the reference implementation the field compares against:

- ``clear_mot`` (per sequence, add the ``MotCounts`` of several sequences): MOTA, MOTP, ID switches, fragmentations,
  MT/PT/ML and IDF1/IDP/IDR with the event semantics of py-motmetrics: a truth object keeps last frame's hypothesis
  while their distance stays finite, the rest is assigned by Hungarian matching (maximum number of matches, then
  minimum distance), a switch is a match to a different hypothesis than the object's last one, and the identity
  metrics use one global min-cost assignment of truth ids to hypothesis ids (scipy ``linear_sum_assignment``).
- ``hota`` (HOTA, DetA, AssA, LocA) as in TrackEval: per frame a Hungarian matching maximising the global alignment
  score times the similarity, then counts for every alpha in 0.05, 0.10, ..., 0.95; values are means over alpha.
- ``evaluate_amota`` (sAMOTA, AMOTA, AMOTP and the best-threshold CLEAR MOT) replicating AB3DMOT's KITTI
  ``evaluate.py``: track scores replaced by the per-track mean, 40 score thresholds chosen from the matched scores by
  recall, tracks with a mean score below the threshold removed, matching by 3D IoU with gating ``1 - IoU <= 1 - thr``,
  truth of neighbouring classes / truncated / heavily occluded objects ignored, unmatched predictions of neighbouring
  classes, of small 2D height or inside DontCare areas ignored. Two behaviours of that script are kept on purpose,
  because its published tables depend on them: a prediction matched in any earlier pass is never ignored again
  (the flag lives on the loaded object across passes), and each pass re-averages the already averaged scores in
  floating point. Ignored true positives count in TP, MOTP and recall but not in the ground-truth total of MOTA.
  The re-averaging can drop a whole track at the threshold taken from its own mean (a rounding step), which moves
  sAMOTA by points where few long tracks cover the first recall steps (KITTI cyclists); ``stable_means=True``
  computes each mean once, the rest unchanged. Apart from the reference: a class without truth is n/a (NaN, not
  MOTA -inf), and when every matched track has one score (constant or no written scores) the sweep is one operating
  point scored at its own recall (sAMOTA = MOTA at full recall, not the reference's ~1 for any tracker).

Distances / similarities are passed in per frame, so these functions score 2D image boxes, BEV or 3D boxes alike;
``frames_from_boxes`` builds them from box arrays with the rotated IoU of ``perception.core.iou``.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from simval.metrics.overlap import frame_pair_iou

NAN = float("nan")
ONE_SCORE_RTOL = 1e-9  # matched track scores this close (relative) count as one score: one operating point


@dataclass(frozen=True)
class FrameMatchInput:
    """One frame: truth ids (G,), hypothesis ids (H,), and a (G, H) matrix: distance (nan = may not match) for
    ``clear_mot``, or similarity in [0, 1] (0 = no overlap) for ``hota``."""

    gt_ids: np.ndarray
    hyp_ids: np.ndarray
    matrix: np.ndarray


def _big_m_assignment(costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian matching where nan / inf mark forbidden pairs: maximum number of allowed matches, then minimum cost.

    Forbidden entries get a constant larger than any allowed total (py-motmetrics' ``add_expensive_edges``), and
    forbidden pairs are dropped from the result.
    """
    if costs.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    valid = np.isfinite(costs)
    if not valid.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    c = np.abs(costs[valid]).max() + 1.0
    finite = np.where(valid, costs, 2 * min(costs.shape) * c + 1.0)
    rows, cols = linear_sum_assignment(finite)
    keep = valid[rows, cols]
    return rows[keep], cols[keep]


# ---------------------------------------------------------------------------------------------------------------------
# CLEAR MOT and identity metrics


@dataclass(frozen=True)
class MotCounts:
    """Event counts of one or more sequences; the metrics are properties. Add counts of sequences with ``+``."""

    num_frames: int = 0
    num_objects: int = 0  # truth occurrences
    num_predictions: int = 0  # hypothesis occurrences
    num_matches: int = 0  # matches that are not switches
    num_switches: int = 0
    num_false_positives: int = 0
    num_misses: int = 0
    num_fragmentations: int = 0
    total_distance: float = 0.0  # summed distance of matches and switches
    num_unique_objects: int = 0
    mostly_tracked: int = 0  # tracked in >= 80 % of its frames
    partially_tracked: int = 0
    mostly_lost: int = 0  # tracked in < 20 % of its frames
    idtp: int = 0
    idfp: int = 0
    idfn: int = 0

    def __add__(self, other: MotCounts) -> MotCounts:
        return MotCounts(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    @property
    def num_detections(self) -> int:
        return self.num_matches + self.num_switches

    @property
    def mota(self) -> float:
        return 1.0 - (self.num_misses + self.num_switches + self.num_false_positives) / max(self.num_objects, 1)

    @property
    def motp(self) -> float:
        """Mean distance of the matched pairs (py-motmetrics' form: with IoU distance it is mean 1 - IoU)."""
        return self.total_distance / self.num_detections if self.num_detections else float("nan")

    @property
    def recall(self) -> float:
        return self.num_detections / max(self.num_objects, 1)

    @property
    def precision(self) -> float:
        return self.num_detections / max(self.num_detections + self.num_false_positives, 1)

    @property
    def idp(self) -> float:
        return self.idtp / max(self.idtp + self.idfp, 1)

    @property
    def idr(self) -> float:
        return self.idtp / max(self.idtp + self.idfn, 1)

    @property
    def idf1(self) -> float:
        return 2 * self.idtp / max(self.num_objects + self.num_predictions, 1)

    def as_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("mota", "motp", "recall", "precision", "idf1", "idp", "idr"):
            out[name] = getattr(self, name)
        return out


def clear_mot(frames: Iterable[FrameMatchInput]) -> MotCounts:
    """CLEAR MOT and identity counts of one sequence; ``matrix`` of each frame is a distance, nan where forbidden."""
    last_match: dict = {}  # truth id -> hypothesis id of its last match
    states: dict = defaultdict(list)  # truth id -> per-frame True (tracked) / False (missed)
    pair_frames: dict = defaultdict(int)  # (truth id, hyp id) -> frames with a finite distance
    gt_frames: dict = defaultdict(int)
    hyp_frames: dict = defaultdict(int)
    n_frames = n_obj = n_pred = n_match = n_switch = n_fp = n_miss = 0
    total = 0.0
    for fr in frames:
        oids, hids = np.asarray(fr.gt_ids), np.asarray(fr.hyp_ids)
        dist = np.asarray(fr.matrix, dtype=np.float64).reshape(len(oids), len(hids)).copy()
        n_frames += 1
        n_obj += len(oids)
        n_pred += len(hids)
        for o in oids.tolist():
            gt_frames[o] += 1
        for h in hids.tolist():
            hyp_frames[h] += 1
        for i, j in zip(*np.nonzero(np.isfinite(dist)), strict=True):
            pair_frames[(oids[i].item(), hids[j].item())] += 1
        o_done = np.zeros(len(oids), bool)
        h_done = np.zeros(len(hids), bool)
        tracked = {}
        # 1. keep last frame's correspondences that are still allowed
        hid_index = {h: j for j, h in enumerate(hids.tolist())}
        for i, o in enumerate(oids.tolist()):
            j = hid_index.get(last_match.get(o, None), None)
            if j is not None and not h_done[j] and np.isfinite(dist[i, j]):
                o_done[i] = h_done[j] = True
                n_match += 1
                total += dist[i, j]
                tracked[o] = True
        # 2. Hungarian matching of the rest
        dist[o_done, :] = np.nan
        dist[:, h_done] = np.nan
        for i, j in zip(*_big_m_assignment(dist), strict=True):
            o, h = oids[i].item(), hids[j].item()
            if o in last_match and last_match[o] != h:
                n_switch += 1
            else:
                n_match += 1
            total += dist[i, j]
            last_match[o] = h
            o_done[i] = h_done[j] = True
            tracked[o] = True
        n_miss += int((~o_done).sum())
        n_fp += int((~h_done).sum())
        for o in oids.tolist():
            states[o].append(tracked.get(o, False))
    # fragmentations, MT / PT / ML
    frag = mt = pt = ml = 0
    for st in states.values():
        arr = np.asarray(st)
        hit = np.flatnonzero(arr)
        if len(hit):
            span = arr[hit[0] : hit[-1] + 1]
            frag += int(np.sum(span[:-1] & ~span[1:]))
        ratio = arr.mean()
        mt += ratio >= 0.8
        ml += ratio < 0.2
        pt += 0.2 <= ratio < 0.8
    idtp, idfp, idfn = _identity_counts(gt_frames, hyp_frames, pair_frames)
    return MotCounts(
        n_frames, n_obj, n_pred, n_match, n_switch, n_fp, n_miss, frag, total, len(states), mt, pt, ml, idtp, idfp, idfn
    )


def _identity_counts(gt_frames: dict, hyp_frames: dict, pair_frames: dict) -> tuple[int, int, int]:
    """IDTP / IDFP / IDFN from the global min-cost assignment of truth ids to hypothesis ids (Ristani et al.).

    Matrix of size (O + H)^2: pairing truth o with hypothesis h costs fn + fp = n_o + n_h - 2 tp_oh; the diagonal
    blocks pair an id with a dummy (left unassigned, cost n_o or n_h).
    """
    oids, hids = list(gt_frames), list(hyp_frames)
    no, nh = len(oids), len(hids)
    if no == 0 or nh == 0:
        return 0, sum(hyp_frames.values()), sum(gt_frames.values())
    oc = np.array([gt_frames[o] for o in oids], dtype=np.float64)
    hc = np.array([hyp_frames[h] for h in hids], dtype=np.float64)
    fn = np.full((no + nh, no + nh), np.nan)
    fp = np.full((no + nh, no + nh), np.nan)
    fn[:no, :nh] = oc[:, None]
    fp[:no, :nh] = hc[None, :]
    fn[np.arange(no), nh + np.arange(no)] = oc
    fp[np.arange(no), nh + np.arange(no)] = 0.0
    fp[no + np.arange(nh), np.arange(nh)] = hc
    fn[no + np.arange(nh), np.arange(nh)] = 0.0
    fn[no:, nh:] = 0.0
    fp[no:, nh:] = 0.0
    o_index = {o: i for i, o in enumerate(oids)}
    h_index = {h: j for j, h in enumerate(hids)}
    for (o, h), count in pair_frames.items():
        fn[o_index[o], h_index[h]] -= count
        fp[o_index[o], h_index[h]] -= count
    rows, cols = _big_m_assignment(fn + fp)
    idfn = int(round(fn[rows, cols].sum()))
    idfp = int(round(fp[rows, cols].sum()))
    return int(round(oc.sum())) - idfn, idfp, idfn


# ---------------------------------------------------------------------------------------------------------------------
# HOTA

HOTA_ALPHAS = np.arange(0.05, 0.99, 0.05)  # 19 localisation thresholds, as TrackEval


@dataclass(frozen=True)
class HotaResult:
    """HOTA of one or more sequences; each array has one value per alpha in ``HOTA_ALPHAS``."""

    tp: np.ndarray  # (19,)
    fn: np.ndarray
    fp: np.ndarray
    ass_a: np.ndarray  # association accuracy
    loc_a: np.ndarray  # localisation accuracy

    @property
    def det_a(self) -> np.ndarray:
        return self.tp / np.maximum(1.0, self.tp + self.fn + self.fp)

    @property
    def det_re(self) -> np.ndarray:
        return self.tp / np.maximum(1.0, self.tp + self.fn)

    @property
    def det_pr(self) -> np.ndarray:
        return self.tp / np.maximum(1.0, self.tp + self.fp)

    @property
    def hota_alpha(self) -> np.ndarray:
        return np.sqrt(self.det_a * self.ass_a)

    @property
    def hota(self) -> float:
        return float(self.hota_alpha.mean())

    @property
    def deta(self) -> float:
        return float(self.det_a.mean())

    @property
    def assa(self) -> float:
        return float(self.ass_a.mean())

    @property
    def loca(self) -> float:
        return float(self.loc_a.mean())

    def __add__(self, other: HotaResult) -> HotaResult:
        """Combine sequences as TrackEval does: counts add, AssA and LocA are averaged weighted by TP.

        TrackEval's ``combine_sequences``: AssA divides by ``max(1, TP)``; LocA clamps numerator and denominator at
        1e-10, so an alpha without true positives has LocA 1 (as a single sequence's), not 0.
        """
        tp = self.tp + other.tp
        ass = (self.ass_a * self.tp + other.ass_a * other.tp) / np.maximum(1.0, tp)
        loc = np.maximum(1e-10, self.loc_a * self.tp + other.loc_a * other.tp) / np.maximum(1e-10, tp)
        return HotaResult(tp, self.fn + other.fn, self.fp + other.fp, ass, loc)

    def as_dict(self) -> dict:
        return {"hota": self.hota, "deta": self.deta, "assa": self.assa, "loca": self.loca}


def hota(frames: Sequence[FrameMatchInput]) -> HotaResult:
    """HOTA of one sequence; ``matrix`` of each frame is a similarity in [0, 1] (IoU), 0 where boxes do not overlap."""
    gt_index: dict = {}
    hyp_index: dict = {}
    frames = list(frames)
    for fr in frames:
        for o in np.asarray(fr.gt_ids).tolist():
            gt_index.setdefault(o, len(gt_index))
        for h in np.asarray(fr.hyp_ids).tolist():
            hyp_index.setdefault(h, len(hyp_index))
    n_a = len(HOTA_ALPHAS)
    if not gt_index or not hyp_index:
        n_gt = sum(len(fr.gt_ids) for fr in frames)
        n_hyp = sum(len(fr.hyp_ids) for fr in frames)
        z = np.zeros(n_a)
        return HotaResult(z, np.full(n_a, float(n_gt)), np.full(n_a, float(n_hyp)), z.copy(), np.ones(n_a))
    potential = np.zeros((len(gt_index), len(hyp_index)))
    gt_count = np.zeros((len(gt_index), 1))
    hyp_count = np.zeros((1, len(hyp_index)))
    idx = []
    for fr in frames:
        gi = np.array([gt_index[o] for o in np.asarray(fr.gt_ids).tolist()], dtype=np.int64)
        hi = np.array([hyp_index[h] for h in np.asarray(fr.hyp_ids).tolist()], dtype=np.int64)
        sim = np.asarray(fr.matrix, dtype=np.float64).reshape(len(gi), len(hi))
        idx.append((gi, hi, sim))
        denom = sim.sum(0)[None, :] + sim.sum(1)[:, None] - sim
        sim_iou = np.zeros_like(sim)
        ok = denom > np.finfo(float).eps
        sim_iou[ok] = sim[ok] / denom[ok]
        potential[gi[:, None], hi[None, :]] += sim_iou
        gt_count[gi] += 1
        hyp_count[0, hi] += 1
    global_align = potential / (gt_count + hyp_count - potential)
    matches = np.zeros((n_a,) + potential.shape)
    tp, fn, fp, loc = np.zeros(n_a), np.zeros(n_a), np.zeros(n_a), np.zeros(n_a)
    eps = np.finfo(float).eps
    for gi, hi, sim in idx:
        if len(gi) == 0 or len(hi) == 0:
            fn += len(gi)
            fp += len(hi)
            continue
        score = global_align[gi[:, None], hi[None, :]] * sim
        rows, cols = linear_sum_assignment(-score)
        for a, alpha in enumerate(HOTA_ALPHAS):
            ok = sim[rows, cols] >= alpha - eps
            r, c = rows[ok], cols[ok]
            tp[a] += len(r)
            fn[a] += len(gi) - len(r)
            fp[a] += len(hi) - len(r)
            if len(r):
                loc[a] += sim[r, c].sum()
                matches[a, gi[r], hi[c]] += 1
    ass = np.zeros(n_a)
    for a in range(n_a):
        m = matches[a]
        ass_alpha = m / np.maximum(1.0, gt_count + hyp_count - m)
        ass[a] = (m * ass_alpha).sum() / max(1.0, tp[a])
    loc_a = np.maximum(1e-10, loc) / np.maximum(1e-10, tp)
    return HotaResult(tp, fn, fp, ass, loc_a)


# ---------------------------------------------------------------------------------------------------------------------
# building per-frame inputs from boxes


def frames_from_boxes(
    gt_frame: np.ndarray,
    gt_ids: np.ndarray,
    gt_boxes: np.ndarray,
    hyp_frame: np.ndarray,
    hyp_ids: np.ndarray,
    hyp_boxes: np.ndarray,
    min_iou: float = 0.5,
    mode: str = "3d",
) -> tuple[list[FrameMatchInput], list[FrameMatchInput]]:
    """Per-frame inputs for ``clear_mot`` (distance 1 - IoU, nan below ``min_iou``) and ``hota`` (IoU).

    Boxes are ``(N, 7)`` project boxes; ``mode`` is 'bev' or '3d'. Frames run over the union of frame ids.
    """
    gt_frame, hyp_frame = np.asarray(gt_frame, np.int64), np.asarray(hyp_frame, np.int64)
    gt_ids, hyp_ids = np.asarray(gt_ids), np.asarray(hyp_ids)
    ia, ib, iou = frame_pair_iou(gt_frame, gt_boxes, hyp_frame, hyp_boxes, mode)
    return _frames_from_pairs(gt_frame, gt_ids, hyp_frame, hyp_ids, ia, ib, iou, min_iou)


def _frames_from_pairs(gt_frame, gt_ids, hyp_frame, hyp_ids, ia, ib, sim, min_iou):
    all_frames = np.union1d(gt_frame, hyp_frame)
    g_order = np.argsort(gt_frame, kind="stable")
    h_order = np.argsort(hyp_frame, kind="stable")
    g_start = np.searchsorted(gt_frame[g_order], all_frames)
    g_end = np.searchsorted(gt_frame[g_order], all_frames, side="right")
    h_start = np.searchsorted(hyp_frame[h_order], all_frames)
    h_end = np.searchsorted(hyp_frame[h_order], all_frames, side="right")
    local_g = np.empty(len(gt_frame), np.int64)
    local_g[g_order] = np.arange(len(gt_frame)) - np.repeat(g_start, g_end - g_start)
    local_h = np.empty(len(hyp_frame), np.int64)
    local_h[h_order] = np.arange(len(hyp_frame)) - np.repeat(h_start, h_end - h_start)
    pair_frame = np.searchsorted(all_frames, gt_frame[ia])
    p_order = np.argsort(pair_frame, kind="stable")
    p_start = np.searchsorted(pair_frame[p_order], np.arange(len(all_frames)))
    p_end = np.searchsorted(pair_frame[p_order], np.arange(len(all_frames)), side="right")
    dist_frames, sim_frames = [], []
    for k in range(len(all_frames)):
        gsel = g_order[g_start[k] : g_end[k]]
        hsel = h_order[h_start[k] : h_end[k]]
        s = np.zeros((len(gsel), len(hsel)))
        p = p_order[p_start[k] : p_end[k]]
        s[local_g[ia[p]], local_h[ib[p]]] = sim[p]
        d = np.where(s >= min_iou, 1.0 - s, np.nan)
        dist_frames.append(FrameMatchInput(gt_ids[gsel], hyp_ids[hsel], d))
        sim_frames.append(FrameMatchInput(gt_ids[gsel], hyp_ids[hsel], s))
    return dist_frames, sim_frames


# ---------------------------------------------------------------------------------------------------------------------
# AB3DMOT's sAMOTA / AMOTA / AMOTP


@dataclass
class MotSequence:
    """One sequence for ``evaluate_amota``; arrays are concatenated over frames, boxes in any common z-up frame."""

    num_frames: int
    gt_frame: np.ndarray  # (G,) int
    gt_id: np.ndarray  # (G,) int
    gt_boxes: np.ndarray  # (G, 7)
    gt_ignored: np.ndarray  # (G,) bool: neighbouring class, truncated or occluded beyond the evaluated level
    trk_frame: np.ndarray  # (T,) int
    trk_id: np.ndarray  # (T,) int
    trk_boxes: np.ndarray  # (T, 7)
    trk_score: np.ndarray  # (T,)
    trk_ignorable: np.ndarray  # (T,) bool: ignored when unmatched (neighbouring class, small, in a DontCare area)
    gt_num_trajectories: int = -1  # truth trajectories (defaults to the distinct ids)

    def __post_init__(self):
        for name in ("gt_frame", "gt_id", "gt_ignored"):
            if len(getattr(self, name)) != len(self.gt_boxes):
                raise ValueError(f"MotSequence.{name}: length {len(getattr(self, name))} != {len(self.gt_boxes)} boxes")
        for name in ("trk_frame", "trk_id", "trk_score", "trk_ignorable"):
            if len(getattr(self, name)) != len(self.trk_boxes):
                raise ValueError(f"MotSequence.{name}: length {len(getattr(self, name))} != {len(self.trk_boxes)}")
        if self.gt_num_trajectories < 0:
            self.gt_num_trajectories = len(np.unique(self.gt_id))


@dataclass(frozen=True)
class KittiMotStats:
    """CLEAR MOT of one pass of the AB3DMOT evaluation (one score threshold)."""

    threshold: float
    recall_target: float
    smota: float
    mota: float
    motp: float
    tp: int  # includes ignored true positives, as the reference does
    fp: int
    fn: int
    id_switches: int
    fragmentations: int
    mt: float  # fractions of the truth trajectories
    pt: float
    ml: float
    recall: float
    precision: float
    f1: float
    num_gt: int  # truth boxes minus ignored ones


@dataclass(frozen=True)
class AmotaResult:
    samota: float
    amota: float
    amotp: float
    best: KittiMotStats  # the threshold with the best MOTA
    curve: tuple[KittiMotStats, ...] = field(default=())  # one pass per recall sample point

    def as_dict(self) -> dict:
        b = self.best
        return {
            "samota": self.samota,
            "amota": self.amota,
            "amotp": self.amotp,
            "mota": b.mota,
            "motp": b.motp,
            "id_switches": b.id_switches,
            "fragmentations": b.fragmentations,
            "fp": b.fp,
            "fn": b.fn,
            "tp": b.tp,
            "mt": b.mt,
            "ml": b.ml,
            "recall": b.recall,
            "precision": b.precision,
            "best_threshold": b.threshold,
        }


class _PreparedSequence:
    """Candidate pairs of a sequence, split into isolated one-to-one pairs and frames that need Hungarian matching."""

    def __init__(self, seq: MotSequence, iou_threshold: float, mode: str):
        self.seq = seq
        ia, ib, iou = frame_pair_iou(seq.gt_frame, seq.gt_boxes, seq.trk_frame, seq.trk_boxes, mode)
        cost = 1.0 - iou
        gate = cost <= 1.0 - iou_threshold
        ia, ib, cost = ia[gate], ib[gate], cost[gate]
        n_g, n_t = len(seq.gt_boxes), len(seq.trk_boxes)
        deg_g = np.bincount(ia, minlength=n_g)
        deg_t = np.bincount(ib, minlength=n_t)
        simple = (deg_g[ia] == 1) & (deg_t[ib] == 1)
        self.simple = (ia[simple], ib[simple], cost[simple])
        self.blocks = []  # (gt idx (g,), trk idx (t,), cost (g, t) with nan where gated)
        rest = ~simple
        frames = seq.gt_frame[ia[rest]]
        for f in np.unique(frames):
            sel = np.flatnonzero(rest)[frames == f]
            g_idx, g_loc = np.unique(ia[sel], return_inverse=True)
            t_idx, t_loc = np.unique(ib[sel], return_inverse=True)
            c = np.full((len(g_idx), len(t_idx)), np.nan)
            c[g_loc, t_loc] = cost[sel]
            self.blocks.append((g_idx, t_idx, c))
        # per-track score lists in file order, and truth trajectories ordered by frame
        self.track_ids, self.trk_track = np.unique(seq.trk_id, return_inverse=True)
        by_track = np.argsort(self.trk_track, kind="stable")  # file order within each track
        counts = np.bincount(self.trk_track, minlength=len(self.track_ids))
        groups = np.split(seq.trk_score[by_track], np.cumsum(counts)[:-1]) if len(counts) else []
        self.track_scores = [g.tolist() for g in groups]
        self.track_len = counts.tolist()
        # the per-track means of the written scores, as the reference's first pass computes them
        pairs = zip(self.track_scores, self.track_len, strict=True)
        self.first_means = np.array([sum(sc) / float(n) for sc, n in pairs])
        order = np.lexsort((seq.gt_frame, seq.gt_id))
        self.traj_order = order
        _, first = np.unique(seq.gt_id[order], return_index=True)
        self.traj_bounds = np.r_[first, len(order)]
        self.valid = np.zeros(n_t, bool)  # the reference's sticky 'valid' flag


def _score_pass(
    preps: list[_PreparedSequence],
    threshold: float,
    recall_target: float,
    collect_scores: bool,
    stable_means: bool = False,
):
    tp = fp = fn = n_gt = ids = frag = mt = pt = ml = 0
    n_traj = n_traj_ignored = 0
    total_iou = 0.0
    matched_scores: list[float] = []
    for p in preps:
        s = p.seq
        if stable_means:
            means = p.first_means
        else:
            # per-track mean score (re-averaged every pass, as the reference mutates its objects)
            means = np.array([sum(sc) / float(n) for sc, n in zip(p.track_scores, p.track_len, strict=True)])
            p.track_scores = [[m] * n for m, n in zip(means.tolist(), p.track_len, strict=True)]
        kept_track = ~(means < threshold)
        kept = kept_track[p.trk_track]
        trk_score = means[p.trk_track]
        match = np.full(len(s.gt_boxes), -1, np.int64)  # index of the matched tracker box
        match_cost = np.zeros(len(s.gt_boxes))
        ia, ib, cost = p.simple
        ok = kept[ib]
        match[ia[ok]] = ib[ok]
        match_cost[ia[ok]] = cost[ok]
        for g_idx, t_idx, c in p.blocks:
            cols = np.flatnonzero(kept[t_idx])
            if len(cols) == 0:
                continue
            r, cc = _big_m_assignment(c[:, cols])
            match[g_idx[r]] = t_idx[cols[cc]]
            match_cost[g_idx[r]] = c[r, cols[cc]]
        is_match = match >= 0
        p.valid[match[is_match]] = True
        ignored_trk = kept & ~p.valid & s.trk_ignorable
        gt_ign = s.gt_ignored
        n_pairs_ignored = int(np.sum(ignored_trk[match[is_match & gt_ign]]))  # 0: matched boxes are never ignored
        tp += int(is_match.sum())
        fn += int(np.sum(~is_match & ~gt_ign))
        fp += int(kept.sum()) - int(is_match.sum()) - int(ignored_trk.sum()) + n_pairs_ignored
        n_gt += int(np.sum(~gt_ign))
        total_iou += float(np.sum(1.0 - match_cost[is_match]))
        if collect_scores:
            matched_scores.extend(trk_score[match[is_match]].tolist())
        # trajectories: ID switches, fragmentations, MT / PT / ML
        trk_of_gt = np.full(len(match), -1, np.int64)
        trk_of_gt[is_match] = s.trk_id[match[is_match]]
        trk_of_gt = trk_of_gt[p.traj_order].tolist()
        ign_of_gt = gt_ign[p.traj_order].tolist()
        b = p.traj_bounds
        n_traj += s.gt_num_trajectories
        for k in range(len(b) - 1):
            g, ign = trk_of_gt[b[k] : b[k + 1]], ign_of_gt[b[k] : b[k + 1]]
            r = _trajectory_stats(g, ign)
            if r is None:
                n_traj_ignored += 1
                continue
            ids += r[0]
            frag += r[1]
            mt += r[2] == "MT"
            pt += r[2] == "PT"
            ml += r[2] == "ML"
    denom_traj = n_traj - n_traj_ignored
    if n_gt == 0:  # no truth to score against: every rate is n/a (NaN), the counts stay
        recall = precision = f1 = mota = smota = motp = NAN
    else:
        recall = tp / (tp + fn) if (tp + fp) and (tp + fn) else 0.0
        precision = tp / (tp + fp) if (tp + fp) and (tp + fn) else 0.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        mota = 1.0 - (fn + fp + ids) / n_gt
        smota = _smota(fn + fp + ids, n_gt, recall_target)
        motp = total_iou / tp if tp else 0.0
    stats = KittiMotStats(
        threshold=threshold,
        recall_target=recall_target,
        smota=smota,
        mota=mota,
        motp=motp,
        tp=tp,
        fp=fp,
        fn=fn,
        id_switches=ids,
        fragmentations=frag,
        mt=mt / denom_traj if denom_traj else NAN,
        pt=pt / denom_traj if denom_traj else NAN,
        ml=ml / denom_traj if denom_traj else NAN,
        recall=recall,
        precision=precision,
        f1=f1,
        num_gt=n_gt,
    )
    return stats, matched_scores


def _smota(errors: int, n_gt: int, recall: float) -> float:
    """AB3DMOT's scaled MOTA at recall ``recall``: ``1 - (FN + FP + IDS - (1 - r) n_gt) / (r n_gt)`` in [0, 1]."""
    return min(1.0, max(0.0, 1.0 - (errors - (1.0 - recall) * n_gt) / float(recall * n_gt)))


def _trajectory_stats(g: list[int], ign: list[bool]):
    """(id switches, fragmentations, 'MT'/'PT'/'ML') of one truth trajectory, or None when all of it is ignored.

    ``g`` holds the matched tracker id per frame of the trajectory (-1 missed); the rules are the reference's.
    """
    if all(ign):
        return None
    if all(x == -1 for x in g):
        return 0, 0, "ML"
    ids = frag = 0
    last_id = g[0]
    tracked = 1 if g[0] >= 0 else 0
    f = 0
    for f in range(1, len(g)):
        if ign[f]:
            last_id = -1
            continue
        if last_id != g[f] and last_id != -1 and g[f] != -1 and g[f - 1] != -1:
            ids += 1
        if f < len(g) - 1 and g[f - 1] != g[f] and last_id != -1 and g[f] != -1 and g[f + 1] != -1:
            frag += 1
        if g[f] != -1:
            tracked += 1
            last_id = g[f]
    if len(g) > 1 and g[f - 1] != g[f] and last_id != -1 and g[f] != -1 and not ign[f]:
        frag += 1
    ratio = tracked / float(len(g) - sum(ign))
    kind = "MT" if ratio > 0.8 else ("ML" if ratio < 0.2 else "PT")
    return ids, frag, kind


def amota_thresholds(scores: Sequence[float], num_gt: int, num_sample_points: int = 41):
    """Score thresholds at recall steps of 1 / (num_sample_points - 1), from the matched scores (AB3DMOT's rule)."""
    s = np.sort(np.asarray(scores, dtype=np.float64))[::-1]
    current = 0.0
    thresholds, recalls = [], []
    for i, score in enumerate(s.tolist()):
        left = (i + 1) / float(num_gt)
        right = (i + 2) / float(num_gt) if i < len(s) - 1 else left
        if (right - current) < (current - left) and i < len(s) - 1:
            continue
        thresholds.append(score)
        recalls.append(current)
        current += 1 / (num_sample_points - 1.0)
    return thresholds[1:], recalls[1:]


def evaluate_amota(
    sequences: Sequence[MotSequence],
    iou_threshold: float = 0.25,
    mode: str = "3d",
    num_sample_points: int = 41,
    stable_means: bool = False,
) -> AmotaResult:
    """sAMOTA, AMOTA, AMOTP and the best-MOTA pass over ``sequences`` (one class), as AB3DMOT's evaluate.py.

    ``stable_means``: False (default) is the reference's rule, on which its published tables depend: every pass
    re-averages the already averaged scores, so a track's mean can drift by a rounding step below the threshold that
    was taken from that very mean, and the whole track then drops out of the passes at its own threshold (a long
    track covering the first recall steps takes 2.5 sAMOTA points per step with it). True: each track's mean is
    computed once from the written scores and every pass compares that same number with the thresholds, so a
    track is always kept at a threshold equal to its mean; everything else is the reference's.

    Two cases where the reference's figures are not meaningful are handled apart: a class without (non-ignored)
    truth is n/a (sAMOTA / AMOTA / AMOTP and every rate of ``best`` NaN; the reference gives MOTA -inf), and when every
    matched track has the same score (a tracker that writes constant or no scores) the sweep has one operating point
    (``_one_operating_point``: sAMOTA = MOTA at full recall).
    """
    preps = [_PreparedSequence(s, iou_threshold, mode) for s in sequences]
    full, scores = _score_pass(preps, -10000.0, 1.0, collect_scores=True, stable_means=stable_means)
    if full.num_gt == 0:  # no truth of the class: n/a, and left out of every mean over classes
        return AmotaResult(samota=NAN, amota=NAN, amotp=NAN, best=full, curve=())
    if _one_score(scores):
        return _one_operating_point(preps, min(scores), stable_means)
    num_gt = full.tp + full.fn
    thresholds, recalls = amota_thresholds(scores, num_gt, num_sample_points)
    curve = []
    best_mota, best_threshold = 0.0, -10000.0
    for thr, rec in zip(thresholds, recalls, strict=True):
        stats, _ = _score_pass(preps, thr, rec, collect_scores=False, stable_means=stable_means)
        curve.append(stats)
        if stats.mota > best_mota:
            best_mota, best_threshold = stats.mota, thr
    best, _ = _score_pass(preps, best_threshold, 1.0, collect_scores=False, stable_means=stable_means)
    n = num_sample_points - 1.0
    return AmotaResult(
        samota=sum(c.smota for c in curve) / n,
        amota=sum(c.mota for c in curve) / n,
        amotp=sum(c.motp for c in curve) / n,
        best=best,
        curve=tuple(curve),
    )


def _one_score(scores: Sequence[float]) -> bool:
    """True when every matched track has the same mean score (up to rounding): the score sweep has one point."""
    if len(scores) == 0:
        return False
    hi, lo = max(scores), min(scores)
    return hi - lo <= ONE_SCORE_RTOL * max(1.0, abs(hi))


def _one_operating_point(preps: list[_PreparedSequence], score: float, stable_means: bool) -> AmotaResult:
    """sAMOTA / AMOTA / AMOTP when every matched track has the same score: one operating point, at its own recall r.

    AB3DMOT's sweep would put all its recall targets r_t on that one threshold and give every pass the allowance
    ``(1 - r_t) n_gt`` for misses it does not have: at full recall each pass scores sMOTA = min(1, MOTA / r_t), so
    sAMOTA comes out near 1 for any tracker (0.98 at MOTA 0.8). Here the one point is scored at the recall it reaches
    and the curve is that value up to r (0 beyond, as the reference treats recalls it does not reach):
    sAMOTA = r sMOTA(r), AMOTA = r MOTA, AMOTP = r MOTP. At full recall sAMOTA = max(0, MOTA) and AMOTA = MOTA, however
    few truth boxes there are (the sweep divides by 40 points it may not have).
    """
    thr = score - ONE_SCORE_RTOL * max(1.0, abs(score))  # just below the shared score: no track drops by rounding
    point, _ = _score_pass(preps, thr, 1.0, collect_scores=False, stable_means=stable_means)
    r = point.recall
    point = replace(point, recall_target=r, smota=_smota(point.fn + point.fp + point.id_switches, point.num_gt, r))
    # the best-MOTA pass as the sweep picks it: the point if its MOTA is positive, else every track
    best, _ = _score_pass(preps, thr if point.mota > 0.0 else -10000.0, 1.0, False, stable_means)
    return AmotaResult(samota=r * point.smota, amota=r * point.mota, amotp=r * point.motp, best=best, curve=(point,))


# ---------------------------------------------------------------------------------------------------------------------
# helpers for simulator outputs


def track_truth_matches(
    gt_ids: np.ndarray,
    gt_boxes: np.ndarray,
    trk_ids: np.ndarray,
    trk_boxes: np.ndarray,
    min_iou: float = 0.25,
    mode: str = "bev",
) -> dict[int, int]:
    """One frame: {track id: truth id} of the Hungarian matching on IoU >= ``min_iou`` (most matches, then the
    smallest 1 - IoU). Used by the end-to-end prediction metrics (``PredictionEvaluator.add_frame``)."""
    from simval.metrics.overlap import pair_iou

    gt_boxes = np.asarray(gt_boxes, np.float64).reshape(-1, 7)
    trk_boxes = np.asarray(trk_boxes, np.float64).reshape(-1, 7)
    if len(gt_boxes) != len(gt_ids) or len(trk_boxes) != len(trk_ids):
        raise ValueError(
            f"track_truth_matches: {len(gt_ids)} truth ids for {len(gt_boxes)} boxes, "
            f"{len(trk_ids)} track ids for {len(trk_boxes)} boxes"
        )
    n, m = len(gt_boxes), len(trk_boxes)
    ia, ib = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    iou = pair_iou(gt_boxes[ia], trk_boxes[ib], mode).reshape(n, m)
    cost = np.where(iou >= min_iou, 1.0 - iou, np.nan)
    rows, cols = _big_m_assignment(cost)
    return {int(trk_ids[c]): int(gt_ids[r]) for r, c in zip(rows, cols, strict=True)}


def mot_sequence_from_frames(truths: Sequence, tracks: Sequence, label: int) -> MotSequence:
    """A ``MotSequence`` of one class from per-frame ``Truth`` and ``Tracks`` (world-frame boxes).

    Truth that no sensor sees is ignored (a track on it is neither TP nor FP); nothing else is ignored.
    """
    if len(truths) != len(tracks):
        raise ValueError(f"got {len(truths)} truth frames but {len(tracks)} track frames")
    g_parts, t_parts = [], []
    for i, (t, k) in enumerate(zip(truths, tracks, strict=True)):
        boxes = t.boxes_world if len(t.boxes_world) == len(t.boxes) else t.boxes
        sel = np.asarray(t.labels) == label
        unseen = t.unseen if len(t.visible) == len(t.boxes) else np.asarray(t.num_points) == 0
        g_parts.append((np.full(int(sel.sum()), i), np.asarray(t.track_ids)[sel], np.asarray(boxes)[sel], unseen[sel]))
        ks = np.asarray(k.labels) == label
        scores = np.asarray(k.scores)[ks] if len(k.scores) == len(k.boxes) else np.ones(int(ks.sum()))
        t_parts.append((np.full(int(ks.sum()), i), np.asarray(k.track_ids)[ks], np.asarray(k.boxes)[ks], scores))

    def cat(parts, j, shape=(-1,), dtype=np.float64):
        arrs = [np.asarray(p[j], dtype).reshape(shape) for p in parts]
        return np.concatenate(arrs) if arrs else np.zeros((0,) + shape[1:], dtype)

    n_trk = sum(len(p[0]) for p in t_parts)
    return MotSequence(
        num_frames=len(truths),
        gt_frame=cat(g_parts, 0, dtype=np.int64),
        gt_id=cat(g_parts, 1, dtype=np.int64),
        gt_boxes=cat(g_parts, 2, (-1, 7)),
        gt_ignored=cat(g_parts, 3, dtype=bool),
        trk_frame=cat(t_parts, 0, dtype=np.int64),
        trk_id=cat(t_parts, 1, dtype=np.int64),
        trk_boxes=cat(t_parts, 2, (-1, 7)),
        trk_score=cat(t_parts, 3),
        trk_ignorable=np.zeros(n_trk, bool),
    )
