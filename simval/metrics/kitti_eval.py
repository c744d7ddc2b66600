"""KITTI tracking evaluation: AB3DMOT's class filtering and ignore rules applied to KITTI files, then the metrics.

``kitti_mot_sequence`` turns one sequence of truth (``label_02``) and tracker output (18-column KITTI tracking
files) into a ``MotSequence`` for one class, with the rules of AB3DMOT's ``scripts/KITTI/evaluate.py``:

- a line belongs to the evaluated class when its lower-case type *contains* one of the class names: Car loads
  'car' and 'van', Pedestrian loads 'pedestrian' and 'person_sitting', Cyclist loads 'cyclist'; DontCare areas
  are kept apart; truth lines with track id -1 are dropped;
- truth boxes of the neighbouring class (Van, Person_sitting), truncated (> 0) or occluded beyond level 2 are
  ignored; unmatched tracker boxes of the neighbouring class, with a 2D height <= 25 px, or covered more than half by
  a DontCare 2D box are ignored;
- IoU in 3D on the camera boxes (``cam_to_upright_boxes``, exact), gating at the given threshold; or, with
  ``iou_mode='2d'``, the 2-D image-box IoU of the official KITTI 2-D tracking benchmark (threshold 0.5 there), via
  ``image_boxes_as_bev`` (the BEV IoU of those boxes is the 2-D IoU);
- tracker output without a score column (17 columns) scores every box ``UNSCORED`` (-1, the devkit's rule), which
  the evaluation treats as one operating point (``simval.metrics.tracking._one_operating_point``).

A class without truth is n/a: its sAMOTA / AMOTA / MOTA / ... are NaN and ``KittiTrackingReport.overall`` averages
the classes that have truth only.

``evaluate_kitti_tracking`` runs it over a sequence map (``evaluate_tracking.seqmap.val``) for the three classes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from perception.core.classes import ObjectClass
from perception.data.kitti_format import KittiLabels, cam_to_upright_boxes, read_seqmap, read_tracking_labels
from simval.metrics.detection import DetectionSet, Difficulty
from simval.metrics.tracking import (
    AmotaResult,
    HotaResult,
    MotCounts,
    MotSequence,
    clear_mot,
    evaluate_amota,
    frames_from_boxes,
    hota,
)

KITTI_MOT_CLASSES = ("car", "pedestrian", "cyclist")
IOU_MODES = ("3d", "2d")  # tracking overlap: 3-D boxes (AB3DMOT) or 2-D image boxes (the KITTI 2-D benchmark)
_LOADED = {"car": ("car", "van"), "pedestrian": ("pedestrian", "person_sitting"), "cyclist": ("cyclist",)}
_NEIGHBOUR = {"car": "van", "pedestrian": "person_sitting", "cyclist": None}
MIN_HEIGHT = 25.0  # px: tracker boxes of at most this 2D height are ignored when unmatched
MAX_OCCLUSION = 2  # truth occluded beyond this level is ignored
MAX_TRUNCATION = 0  # truth truncated beyond this level is ignored
UNSCORED = -1.0  # score of tracker boxes written without one (AB3DMOT's / the KITTI devkit's loader)


def _class_mask(labels: KittiLabels, cls: str) -> np.ndarray:
    names = [t.lower() for t in labels.type_name]
    wanted = _LOADED[cls]
    return np.array([any(w in n for w in wanted) for n in names], dtype=bool)


def _dontcare_coverage(boxes: np.ndarray, dontcare: np.ndarray) -> np.ndarray:
    """(N, 4), (D, 4) 2D boxes -> (N,) largest fraction of each box's area covered by one DontCare box."""
    if len(boxes) == 0 or len(dontcare) == 0:
        return np.zeros(len(boxes))
    w = np.clip(
        np.minimum(boxes[:, None, 2], dontcare[None, :, 2]) - np.maximum(boxes[:, None, 0], dontcare[None, :, 0]),
        0,
        None,
    )
    h = np.clip(
        np.minimum(boxes[:, None, 3], dontcare[None, :, 3]) - np.maximum(boxes[:, None, 1], dontcare[None, :, 1]),
        0,
        None,
    )
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return ((w * h) / np.where(area > 0, area, np.inf)[:, None]).max(axis=1)


def image_boxes_as_bev(bbox2d: np.ndarray) -> np.ndarray:
    """(N, 4) image boxes ``[x1, y1, x2, y2]`` -> (N, 7) axis-aligned boxes whose BEV IoU is their 2-D IoU
    (``simval.metrics.overlap.box_iou_2d``), so the tracking metrics run unchanged on image boxes (mode 'bev')."""
    b = np.asarray(bbox2d, np.float64).reshape(-1, 4)
    x1, x2 = np.minimum(b[:, 0], b[:, 2]), np.maximum(b[:, 0], b[:, 2])
    y1, y2 = np.minimum(b[:, 1], b[:, 3]), np.maximum(b[:, 1], b[:, 3])
    z, one = np.zeros(len(b)), np.ones(len(b))
    return np.stack([(x1 + x2) / 2, (y1 + y2) / 2, z, x2 - x1, y2 - y1, one, z], axis=1)


def _iou_mode(iou_mode: str) -> str:
    """The tracking metrics' overlap mode for ``iou_mode`` ('3d' -> '3d', '2d' -> 'bev' of ``image_boxes_as_bev``)."""
    if iou_mode not in IOU_MODES:
        raise ValueError(f"iou_mode must be one of {IOU_MODES}, got {iou_mode!r}")
    return "3d" if iou_mode == "3d" else "bev"


def kitti_mot_sequence(
    gt: KittiLabels, trk: KittiLabels, cls: str, num_frames: int, iou_mode: str = "3d"
) -> MotSequence:
    """One sequence of KITTI truth and tracker output, filtered for ``cls`` ('car', 'pedestrian' or 'cyclist').

    ``iou_mode``: '3d' (boxes in the upright camera axes) or '2d' (image boxes, ``image_boxes_as_bev``)."""
    if cls not in _LOADED:
        raise ValueError(f"cls must be one of {KITTI_MOT_CLASSES}, got {cls!r}")
    _iou_mode(iou_mode)
    dc = gt.select(gt.is_dontcare)
    g = gt.select(_class_mask(gt, cls) & ~gt.is_dontcare & (gt.track_id != -1))
    t = trk.select(_class_mask(trk, cls) & ~trk.is_dontcare & (trk.track_id != -1))
    for labels, what in ((t, "tracker output"), (g, "truth")):
        if len(labels) and labels.frame.max() >= num_frames:
            row = int(np.argmax(labels.frame >= num_frames))
            raise ValueError(
                f"{labels.source}: {what} frame {int(labels.frame[row])} (object {row + 1} of the class) is beyond the "
                f"{num_frames} frames of the sequence"
            )
    if len(t) and np.isnan(t.score).all():  # 17 columns: every box scored alike, as the devkit does
        t = replace(t, score=np.full(len(t), UNSCORED))
    elif len(t) and np.isnan(t.score).any():
        row = int(np.argmax(np.isnan(t.score)))
        raise ValueError(
            f"{trk.source}: tracker output mixes lines with and without a score column (object {row + 1} of the "
            "class has none; give all 18 columns or none)"
        )
    nb = _NEIGHBOUR[cls]
    g_type = np.array([n.lower() for n in g.type_name])
    t_type = np.array([n.lower() for n in t.type_name])
    gt_ignored = (g.occlusion > MAX_OCCLUSION) | (g.truncation > MAX_TRUNCATION) | (g_type == nb if nb else False)
    height = np.abs(t.bbox2d[:, 1] - t.bbox2d[:, 3])
    ignorable = (height <= MIN_HEIGHT) | (t_type == nb if nb else np.zeros(len(t), bool))
    for f in np.unique(t.frame):
        sel = np.flatnonzero(t.frame == f)
        cover = _dontcare_coverage(t.bbox2d[sel], dc.bbox2d[dc.frame == f])
        ignorable[sel] |= cover > 0.5
    if iou_mode == "2d":
        gt_boxes, trk_boxes = image_boxes_as_bev(g.bbox2d), image_boxes_as_bev(t.bbox2d)
    else:
        gt_boxes = cam_to_upright_boxes(g.boxes_cam).reshape(-1, 7)
        trk_boxes = cam_to_upright_boxes(t.boxes_cam).reshape(-1, 7)
    return MotSequence(
        num_frames=num_frames,
        gt_frame=g.frame,
        gt_id=g.track_id,
        gt_boxes=gt_boxes,
        gt_ignored=np.asarray(gt_ignored, dtype=bool),
        trk_frame=t.frame,
        trk_id=t.track_id,
        trk_boxes=trk_boxes,
        trk_score=t.score,
        trk_ignorable=np.asarray(ignorable, dtype=bool),
    )


@dataclass(frozen=True)
class KittiTrackingReport:
    per_class: dict[str, AmotaResult]  # 'car', 'pedestrian', 'cyclist'

    @property
    def overall(self) -> dict:
        """Means over the classes for sAMOTA / AMOTA / AMOTP / MOTA / MOTP, sums for the counts (AB3DMOT's table).

        A class without truth (NaN figures) is left out of the means; with none left a mean is NaN. Its counts (false
        positives on a class that is not there) still add to the sums."""
        rs = list(self.per_class.values())
        out = {k: mean_of_defined([getattr(r, k) for r in rs]) for k in ("samota", "amota", "amotp")}
        out["mota"] = mean_of_defined([r.best.mota for r in rs])
        out["motp"] = mean_of_defined([r.best.motp for r in rs])
        out["classes"] = [c for c, r in self.per_class.items() if not np.isnan(r.samota)]
        for k in ("id_switches", "fragmentations", "fp", "fn"):
            out[k] = int(sum(getattr(r.best, k) for r in rs))
        return out

    def as_dict(self) -> dict:
        return {"per_class": {c: r.as_dict() for c, r in self.per_class.items()}, "overall": self.overall}


def mean_of_defined(values) -> float:
    """Mean of the values that are not NaN (a class without truth is n/a, not 0); NaN when none is."""
    vals = [float(v) for v in values if not np.isnan(v)]
    return float(np.mean(vals)) if vals else float("nan")


def evaluate_kitti_tracking(
    gt_dir: Path,
    result_dir: Path,
    seqmap: Path | list[tuple[str, int]],
    iou_threshold: float = 0.25,
    classes: tuple[str, ...] = KITTI_MOT_CLASSES,
    stable_means: bool = False,
    iou_mode: str = "3d",
) -> KittiTrackingReport:
    """AB3DMOT's KITTI 3D MOT evaluation of ``result_dir/{seq}.txt`` against ``gt_dir/{seq}.txt``.

    ``seqmap``: a sequence-map file, or [(sequence name, number of frames)]. ``stable_means``: per-track means
    computed once instead of re-averaged every pass (``evaluate_amota``). ``iou_mode``: '3d' or '2d' (image boxes).
    """
    seqs = read_seqmap(seqmap) if isinstance(seqmap, (str, Path)) else list(seqmap)
    gts, trks = {}, {}
    for name, _ in seqs:
        for d, store in ((Path(gt_dir), gts), (Path(result_dir), trks)):
            path = d / f"{name}.txt"
            if not path.is_file():
                raise FileNotFoundError(f"{path}: sequence {name} of {seqmap} is missing")
            store[name] = read_tracking_labels(path)
    return evaluate_kitti_labels(gts, trks, seqs, iou_threshold, classes, stable_means, iou_mode)


def evaluate_kitti_labels(
    gts: dict[str, KittiLabels],
    trks: dict[str, KittiLabels],
    seqs: list[tuple[str, int]],
    iou_threshold: float = 0.25,
    classes: tuple[str, ...] = KITTI_MOT_CLASSES,
    stable_means: bool = False,
    iou_mode: str = "3d",
) -> KittiTrackingReport:
    """``evaluate_kitti_tracking`` of labels already read: ``gts`` / ``trks`` by sequence name, ``seqs`` as there."""
    per_class = {}
    for cls in classes:
        sequences = [kitti_mot_sequence(gts[n], trks[n], cls, nf, iou_mode) for n, nf in seqs]
        mode = _iou_mode(iou_mode)
        per_class[cls] = evaluate_amota(sequences, iou_threshold=iou_threshold, mode=mode, stable_means=stable_means)
    return KittiTrackingReport(per_class)


def identity_metrics(
    sequences: list[MotSequence], min_iou: float, min_track_score: float = -np.inf, iou_mode: str = "3d"
) -> tuple[MotCounts, HotaResult]:
    """CLEAR MOT + IDF1 (matches at IoU >= ``min_iou``, 3-D or 2-D as ``iou_mode``) and HOTA of prepared sequences,
    without ignore rules.

    Tracks whose mean score is below ``min_track_score`` are dropped first (pass the best threshold of
    ``evaluate_amota`` to score the same tracks as its MOTA).
    """
    counts, h = MotCounts(), None
    for s in sequences:
        ids, inv = np.unique(s.trk_id, return_inverse=True)
        mean = np.bincount(inv, weights=s.trk_score, minlength=len(ids)) / np.maximum(np.bincount(inv), 1)
        k = mean[inv] >= min_track_score
        dist, sim = frames_from_boxes(
            s.gt_frame, s.gt_id, s.gt_boxes, s.trk_frame[k], s.trk_id[k], s.trk_boxes[k], min_iou, _iou_mode(iou_mode)
        )
        counts = counts + clear_mot(dist)
        hs = hota(sim)
        h = hs if h is None else h + hs
    return counts, h


# ---------------------------------------------------------------------------------------------------------------------
# detection from KITTI object labels

KITTI_DIFFICULTIES: tuple[Difficulty, ...] = (
    Difficulty("easy", max_occlusion=0, min_height=40.0, max_truncation=0.15),
    Difficulty("moderate", max_occlusion=1, min_height=25.0, max_truncation=0.30),
    Difficulty("hard", max_occlusion=2, min_height=25.0, max_truncation=0.50),
)  # the KITTI devkit's levels: truth taller than min_height px, occlusion and truncation at most the maxima
_DET_NEIGHBOUR = {"Van": ObjectClass.CAR, "Person_sitting": ObjectClass.PEDESTRIAN}


def kitti_difficulty_level(labels: KittiLabels) -> np.ndarray:
    """(N,) index of the easiest KITTI difficulty (0 easy, 1 moderate, 2 hard) that includes each object, 3 none.

    The devkit's comparisons: 2-D height > 40 / 25 / 25 px, occlusion <= 0 / 1 / 2, truncation <= 0.15 / 0.3 / 0.5."""
    height = labels.bbox2d[:, 3] - labels.bbox2d[:, 1]
    level = np.full(len(labels), 3, np.int64)
    for k in reversed(range(len(KITTI_DIFFICULTIES))):
        d = KITTI_DIFFICULTIES[k]
        ok = (height > d.min_height) & (labels.occlusion <= d.max_occlusion) & (labels.truncation <= d.max_truncation)
        level[ok] = k
    return level


def kitti_detection_set(truth: list[KittiLabels], predictions: list[KittiLabels]) -> DetectionSet:
    """Frames of KITTI object labels (truth) and detections (16 columns with scores) -> ``DetectionSet``.

    Boxes in the calibration-free upright camera axes (IoU-exact). Van / Person_sitting are don't-care truth of
    Car / Pedestrian; other types are dropped; detections covered more than half by a DontCare 2D box are flagged
    ``det_ignorable`` (used by ``PROJECT_RULES`` only; the devkit applies DontCare to the 2-D bbox metric alone).
    2-D heights and truncation are kept for the levels: use ``KITTI_DIFFICULTIES`` with the result.
    """
    if len(truth) != len(predictions):
        raise ValueError(f"got {len(truth)} truth frames but {len(predictions)} prediction frames")
    g_parts, d_parts = [], []
    for i, (gt, det) in enumerate(zip(truth, predictions, strict=True)):
        labels = gt.labels
        neighbour = np.array([t in _DET_NEIGHBOUR for t in gt.type_name], dtype=bool)
        labels = np.where(neighbour, [int(_DET_NEIGHBOUR.get(t, -1)) for t in gt.type_name], labels)
        keep = labels >= 0
        g_parts.append((i, gt.select(keep), labels[keep], neighbour[keep]))
        if len(det) and np.isnan(det.score).any():
            raise ValueError(f"{det.source}: detections need a score column (16 columns)")
        dk = det.labels >= 0
        dc = gt.bbox2d[gt.is_dontcare]
        cover = _dontcare_coverage(det.bbox2d[dk], dc)
        d_parts.append((i, det.select(dk), cover > 0.5))

    def cat(xs, dim=None):
        return np.concatenate(xs) if xs else np.zeros((0,) if dim is None else (0, dim))

    return DetectionSet(
        gt_frame=cat([np.full(len(g), i) for i, g, _, _ in g_parts]).astype(np.int64),
        gt_boxes=cat([cam_to_upright_boxes(g.boxes_cam).reshape(-1, 7) for _, g, _, _ in g_parts], 7),
        gt_labels=cat([lab for _, _, lab, _ in g_parts]).astype(np.int64),
        gt_num_points=cat([np.zeros(len(g)) for _, g, _, _ in g_parts]).astype(np.int64),
        gt_occlusion=cat([g.occlusion for _, g, _, _ in g_parts]).astype(np.int64),
        gt_dontcare=cat([nb for _, _, _, nb in g_parts]).astype(bool),
        det_frame=cat([np.full(len(d), i) for i, d, _ in d_parts]).astype(np.int64),
        det_boxes=cat([cam_to_upright_boxes(d.boxes_cam).reshape(-1, 7) for _, d, _ in d_parts], 7),
        det_labels=cat([d.labels for _, d, _ in d_parts]).astype(np.int64),
        det_scores=cat([d.score for _, d, _ in d_parts]),
        det_ignorable=cat([ig for _, _, ig in d_parts]).astype(bool),
        gt_height=cat([g.bbox2d[:, 3] - g.bbox2d[:, 1] for _, g, _, _ in g_parts]).astype(np.float64),
        gt_truncation=cat([g.truncation for _, g, _, _ in g_parts]).astype(np.float64),
        det_height=cat([np.abs(d.bbox2d[:, 3] - d.bbox2d[:, 1]) for _, d, _ in d_parts]).astype(np.float64),
    )
