"""Scoring a detector on native sequences: KITTI AP_R40 (BEV and 3-D, Car 0.7 / Pedestrian 0.5 / Cyclist 0.5) at the
simulator's LiDAR-point difficulty levels, inside the wheelchair's perception range.

Used by the detector's training (validation mAP every N steps) and by ``simval bench detection``. Truth that no
sensor sees is don't-care (``DetectionSet.from_frames``); the levels are the simulator's own (``easy`` / ``moderate``
/ ``hard`` by LiDAR points and occlusion, ``simval.metrics.detection.DIFFICULTIES``), not the KITTI devkit's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.core.classes import CLASS_NAMES, ObjectClass
from perception.core.types import Detections, Truth
from perception.data.native import NativeSequence, list_sequences
from perception.detection.config import PostConfig
from simval.metrics.detection import (
    STRICT_IOU,
    WHEELCHAIR_RANGE,
    DetectionResult,
    DetectionSet,
    RangeFilter,
    evaluate_detection,
)


def open_runs(paths: list[Path] | Path) -> list[NativeSequence]:
    """Every completed sequence under each path: a sequence, a generated run, or a folder of runs (one level)."""
    seqs: list[NativeSequence] = []
    for root in [paths] if isinstance(paths, str | Path) else paths:
        root = Path(root)
        if not root.is_dir():
            raise FileNotFoundError(f"{root}: no such folder")
        if (root / "meta.json").is_file():
            seqs.append(NativeSequence(root))
            continue
        found = list_sequences(root)
        if not found:
            found = [p for sub in sorted(root.iterdir()) if sub.is_dir() for p in list_sequences(sub)]
        if not found:
            raise ValueError(f"{root}: no completed sequence in it or in its sub-folders (no */done.json)")
        seqs.extend(NativeSequence(p) for p in found)
    return seqs


@dataclass
class EvalFrames:
    """The frames an evaluation runs on (every ``stride``-th frame of every sequence), truth kept per frame."""

    sequences: list[NativeSequence]
    stride: int = 1

    def items(self):
        for s in self.sequences:
            for i in range(0, len(s), self.stride):
                yield s, i


# Decoding for AP: every one of the top-k queries, no score threshold (the precision-recall curve is swept by score;
# a threshold would only cut its tail). The pipeline keeps the config's threshold and NMS.
AP_DECODING = PostConfig(top_k=50, score_threshold=0.0, circle_nms_radius=0.55)


def detect_frames(
    detector,
    frames: EvalFrames,
    lidar_only: bool = False,
    progress=None,
    post: PostConfig | None = AP_DECODING,
    prepare=None,
) -> tuple[list, list]:
    """(truths, detections) of every evaluated frame; ``prepare(k, frame) -> frame`` (optional) changes the k-th
    frame before the detector sees it (``simval bench miscalibration``'s calibration errors)."""
    truths: list[Truth] = []
    dets: list[Detections] = []
    for k, (s, i) in enumerate(frames.items()):
        frame = s.frame(i, with_images=not lidar_only)
        if prepare is not None:
            frame = prepare(k, frame)
        truths.append(s.truth(i))
        dets.append(detector.detect([frame], post)[0])
        if progress is not None:
            progress()
    return truths, dets


def score(
    truths: list[Truth],
    dets: list[Detections],
    classes: tuple[ObjectClass, ...],
    range_filter: RangeFilter = WHEELCHAIR_RANGE,
) -> DetectionResult:
    return evaluate_detection(
        DetectionSet.from_frames(truths, dets), STRICT_IOU, range_filter=range_filter, classes=classes
    )


def summary(result: DetectionResult, classes: tuple[ObjectClass, ...], difficulty: str = "moderate") -> dict:
    """Flat figures (AP in percent): per class BEV / 3-D AP_R40, and the means over classes with truth."""
    out: dict = {}
    bev, d3 = [], []
    for c in classes:
        name = CLASS_NAMES[int(c)]
        curve_bev = result.iou[name]["bev"][difficulty]
        if curve_bev.num_gt == 0:
            out[f"{name}.bev_ap"] = out[f"{name}.3d_ap"] = float("nan")  # n/a: no truth of this class
            continue
        b = 100 * curve_bev.ap40
        t = 100 * result.iou[name]["3d"][difficulty].ap40
        out[f"{name}.bev_ap"], out[f"{name}.3d_ap"], out[f"{name}.num_gt"] = b, t, curve_bev.num_gt
        bev.append(b)
        d3.append(t)
    out["bev_map"] = float(np.mean(bev)) if bev else float("nan")
    out["3d_map"] = float(np.mean(d3)) if d3 else float("nan")
    out["bev_min_class_ap"] = float(min(bev)) if bev else float("nan")
    return out


def make_evaluator(sequences: list[NativeSequence], stride: int, classes: tuple[ObjectClass, ...], lidar_only: bool):
    """``evaluate(detector) -> summary`` for the training loop's validation."""
    frames = EvalFrames(sequences, stride)

    def evaluate(detector) -> dict:
        truths, dets = detect_frames(detector, frames, lidar_only)
        return summary(score(truths, dets, classes), classes)

    return evaluate


def _pack(dets: list[Detections]) -> dict[str, np.ndarray]:
    n = np.array([len(d) for d in dets], dtype=np.int64)

    def cat(key, shape):
        return np.concatenate([getattr(d, key) for d in dets]) if dets else np.zeros(shape)

    return {"counts": n, "boxes": cat("boxes", (0, 7)), "scores": cat("scores", (0,)), "labels": cat("labels", (0,))}


def _unpack(blob) -> list[Detections]:
    ends = np.cumsum(blob["counts"])
    starts = ends - blob["counts"]
    return [
        Detections(boxes=blob["boxes"][a:b], scores=blob["scores"][a:b], labels=blob["labels"][a:b].astype(np.int64))
        for a, b in zip(starts, ends, strict=True)
    ]


def cached_detections(weights: Path, frames: EvalFrames, progress=None) -> tuple[list, list, object, dict]:
    """(truths, detections, config, meta) of a weights or checkpoint file on ``frames`` (AP decoding). The
    detections are cached beside the file (``NAME.dets.npz``), valid while the file, the sequences and the stride
    are unchanged."""
    from perception.detection.checkpoint import read_weights
    from perception.detection.detector import Detector

    weights = Path(weights)
    key = np.array(f"{weights.stat().st_mtime_ns}|{frames.stride}|" + "|".join(str(s.path) for s in frames.sequences))
    cache = weights.with_suffix(".dets.npz")
    truths = [s.truth(i) for s, i in frames.items()]
    cfg, state, meta = read_weights(weights)
    if cache.is_file():
        with np.load(cache) as blob:
            if str(blob["key"]) == str(key):
                return truths, _unpack(blob), cfg, meta
    det = Detector(cfg)
    det.model.load_state_dict(state)
    _, dets = detect_frames(det, frames, lidar_only=not cfg.use_camera, progress=progress)
    tmp = cache.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, key=key, **_pack(dets))
    tmp.replace(cache)
    return truths, dets, cfg, meta
