"""KITTI tracking for ``simval bench tracking-kitti`` (``simval.bench.tracking_kitti_command``) and its
cross-validation (``simval.bench.tracking_kitti_cv``): the sequences (PointRCNN detections, oxts poses, calibration),
the batched tracker run over them one class at a time, their scores with the AB3DMOT-compatible evaluation of
``simval.metrics.kitti_eval``, the KITTI-format export, and AB3DMOT's published rows and released output.

PointRCNN scores are logits; the tracker receives ``sigmoid(logit)`` (monotone, so the evaluation's score sweep is
unchanged) so that its score thresholds are probabilities; the written track scores go back to logits, as AB3DMOT's
output, because the evaluation averages the scores of each track. Output 2D boxes and observation angles (the
evaluation's small-object and DontCare rules use the boxes) are those of the detection that last updated each track,
as AB3DMOT writes them (``track_sequence(detection_2d=False)`` projects the tracked 3D box instead).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# AB3DMOT's published KITTI val table (PointRCNN detections; its docs/KITTI.md) at each 3D IoU threshold of the
# evaluation: sAMOTA, MOTA, MOTP (%), IDS, FRAG, FP, FN. Its released output scored by simval.metrics reproduces every
# entry (tests/metrics/test_metric_references.py), so this is the one copy of the table.
AB3DMOT_PUBLISHED = {
    0.25: {
        "car": {"samota": 93.34, "mota": 86.47, "motp": 79.40, "ids": 0, "frag": 15, "fp": 368, "fn": 766},
        "pedestrian": {"samota": 82.73, "mota": 73.86, "motp": 67.58, "ids": 4, "frag": 62, "fp": 589, "fn": 1965},
        "cyclist": {"samota": 93.78, "mota": 84.79, "motp": 77.23, "ids": 1, "frag": 3, "fp": 114, "fn": 90},
    },
    0.5: {
        "car": {"samota": 92.57, "mota": 84.81, "motp": 79.82, "ids": 0, "frag": 49, "fp": 456, "fn": 817},
        "pedestrian": {"samota": 77.68, "mota": 68.19, "motp": 68.55, "ids": 2, "frag": 132, "fp": 888, "fn": 2223},
        "cyclist": {"samota": 92.05, "mota": 83.38, "motp": 77.52, "ids": 1, "frag": 5, "fp": 124, "fn": 99},
    },
}
# The table's "Overall" sAMOTA as printed: at 0.25 it is not the mean of its rows (89.95), at 0.5 it is.
AB3DMOT_PUBLISHED_OVERALL_SAMOTA = {0.25: 89.62, 0.5: 87.43}
AB3DMOT_FPS = {"car": 108.7, "pedestrian": 119.2, "cyclist": 980.7}  # its paper, CPU (does not depend on the IoU)
CLASS_KEYS = ("car", "pedestrian", "cyclist")
IMAGE_SIZE = (1242.0, 375.0)  # px (width, height) of KITTI tracking images; sequences vary by a few pixels
FRAME_DT = 0.1  # s, KITTI 10 Hz


def published_iou(iou: float) -> float | None:
    """The key of ``AB3DMOT_PUBLISHED`` for the evaluation's 3D IoU ``iou``, or None: AB3DMOT published rows at 0.25
    and 0.5 only, and its figures at one threshold say nothing about another."""
    return next((thr for thr in AB3DMOT_PUBLISHED if abs(iou - thr) < 1e-9), None)


def ab3dmot_published(iou: float) -> dict | None:
    """AB3DMOT's published rows at 3D IoU ``iou`` ({class: {samota, mota, motp, ids, frag, fp, fn}}), or None."""
    thr = published_iou(iou)
    return None if thr is None else AB3DMOT_PUBLISHED[thr]


@dataclass
class KittiSequence:
    name: str
    num_frames: int  # frames of the evaluation (seqmap); tracking runs over the frames with a pose
    calib: object  # perception.data.kitti_format.KittiCalib
    poses: np.ndarray  # (F, 4, 4) world-from-LiDAR
    gt: object  # KittiLabels, label_02
    detections: object  # KittiLabels, the three PointRCNN files
    oxts: np.ndarray  # (F, 30) OXTS packets


def data_root(path: Path | None = None) -> Path:
    from simval.paths import shared_data_dir

    root = path or shared_data_dir() / "kitti_tracking"
    if not (root / "label_02").is_dir():
        raise FileNotFoundError(f"{root}: KITTI tracking data not found (expected label_02/, calib/, oxts/, ...)")
    return root


def split_sequences(root: Path, split: str) -> list[tuple[str, int]]:
    """[(sequence, number of frames)] of the val seqmap, or of the label_02 sequences outside it."""
    from perception.data.kitti_format import read_oxts, read_seqmap

    val = read_seqmap(root / "evaluate_tracking.seqmap.val")
    if split == "val":
        return val
    val_names = {n for n, _ in val}
    names = sorted(p.stem for p in (root / "label_02").glob("*.txt") if p.stem not in val_names)
    return [(n, len(read_oxts(root / "oxts" / f"{n}.txt"))) for n in names]


def load_sequence(root: Path, name: str, num_frames: int) -> KittiSequence:
    from perception.data.kitti_format import lidar_poses as kitti_lidar_poses
    from perception.data.kitti_format import (
        read_calib,
        read_oxts,
        read_pointrcnn_detections,
        read_tracking_labels,
    )

    calib = read_calib(root / "calib" / f"{name}.txt")
    oxts = read_oxts(root / "oxts" / f"{name}.txt")
    parts = [
        read_pointrcnn_detections(root / "pointrcnn_val" / f"pointrcnn_{c}_val" / f"{name}.txt")
        for c in ("Car", "Pedestrian", "Cyclist")
    ]
    dets = _concat(parts)
    # the seqmap counts one frame more than sequence 0001 has (447 oxts packets, labels and detections up to 446)
    if len(dets) and dets.frame.max() >= len(oxts):
        raise ValueError(f"{root / 'oxts' / name}.txt: {len(oxts)} poses, detections up to frame {dets.frame.max()}")
    return KittiSequence(
        name=name,
        num_frames=num_frames,
        calib=calib,
        poses=kitti_lidar_poses(oxts, calib),
        gt=read_tracking_labels(root / "label_02" / f"{name}.txt"),
        detections=dets,
        oxts=oxts,
    )


def _concat(parts):
    from perception.data.kitti_format import KittiLabels

    fields = ("frame", "track_id", "type_name", "truncation", "occlusion", "alpha", "bbox2d", "boxes_cam", "score")
    return KittiLabels(*(np.concatenate([getattr(p, f) for p in parts]) for f in fields), source=parts[0].source)


def project_2d(boxes_cam: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """(N, 7) KITTI camera boxes -> (N, 4) [x1, y1, x2, y2] bounding boxes of the projected corners, in the image."""
    from perception.core.boxes import corners_3d
    from perception.data.kitti_format import cam_to_upright_boxes

    if len(boxes_cam) == 0:
        return np.zeros((0, 4))
    up = corners_3d(cam_to_upright_boxes(boxes_cam))  # (N, 8, 3) in (x_cam, z_cam, -y_cam)
    cam = np.stack([up[..., 0], -up[..., 2], np.maximum(up[..., 1], 0.1)], axis=-1)  # (N, 8, 3) camera frame
    uvw = np.c_[cam.reshape(-1, 3), np.ones(cam.shape[0] * 8)] @ P2.T  # (N*8, 3)
    uv = (uvw[:, :2] / uvw[:, 2:3]).reshape(-1, 8, 2)
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    w, h = IMAGE_SIZE
    return np.stack([lo[:, 0].clip(0, w), lo[:, 1].clip(0, h), hi[:, 0].clip(0, w), hi[:, 1].clip(0, h)], axis=1)


# upright camera axes (x_cam, z_cam, -y_cam) from KITTI's rectified camera axes (x right, y down, z forward)
UPRIGHT_FROM_RECT = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])


def upright_to_cam_boxes(boxes: np.ndarray) -> np.ndarray:
    """Inverse of ``cam_to_upright_boxes``: (N, 7) ``[x, y, z, l, w, h, yaw]`` -> KITTI ``[x, y, z, h, w, l, ry]``."""
    from perception.core.boxes import wrap_angle

    x, y, z, length, w, h, yaw = np.asarray(boxes, dtype=np.float64).reshape(-1, 7).T
    return np.stack([x, -z + h / 2.0, y, h, w, length, wrap_angle(-yaw)], axis=1)


def ab3dmot_relative_motions(seq: KittiSequence) -> np.ndarray:
    """(F, 4, 4) AB3DMOT's ego-motion estimate between frames, this-frame-from-previous in the upright camera frame.

    AB3DMOT (``get_ego_traj`` / ``egomotion_compensation_ID``) rotates IMU points by ``R_prev R_cur^T`` of its ENU
    poses (first position subtracted, rotations kept) and translates by ``R_cur^T (t_prev - t_cur)``; the sensor's
    motion is ``R_cur^T R_prev``. The two differ where the IMU is tilted (a few millimetres per frame at 20 m), and
    the difference is visible in its output; used only to reproduce that output exactly. Entry 0 is the identity.
    """
    from perception.data.kitti_format import _homogeneous, oxts_poses

    roll, pitch, yaw = seq.oxts[0, 3:6]
    c, s_ = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s_(roll)], [0, s_(roll), c(roll)]])
    ry = np.array([[c(pitch), 0, s_(pitch)], [0, 1, 0], [-s_(pitch), 0, c(pitch)]])
    rz = np.array([[c(yaw), -s_(yaw), 0], [s_(yaw), c(yaw), 0], [0, 0, 1]])
    first = np.eye(4)
    first[:3, :3] = rz @ ry @ rx
    enu = first @ oxts_poses(seq.oxts)  # (F, 4, 4) ENU rotations, positions relative to the first
    imu_from_up = np.linalg.inv(_homogeneous(seq.calib.Tr_imu_to_velo)) @ np.linalg.inv(
        UPRIGHT_FROM_RECT @ seq.calib.velo_to_rect
    )
    out = np.tile(np.eye(4), (len(enu), 1, 1))
    for k in range(1, len(enu)):
        rel = np.eye(4)
        rel[:3, :3] = enu[k - 1, :3, :3] @ enu[k, :3, :3].T
        rel[:3, 3] = enu[k, :3, :3].T @ (enu[k - 1, :3, 3] - enu[k, :3, 3])
        out[k] = np.linalg.solve(imu_from_up, rel @ imu_from_up)
    return out


def track_sequence(
    seq: KittiSequence,
    config,
    classes,
    logit_scores: bool = True,
    camera_frame: bool = False,
    detection_2d: bool = False,
    ab3dmot_ego: bool = False,
) -> tuple[object, float, float]:
    """Run one tracker over the sequence with the detections of ``classes``.

    ``logit_scores``: write the track scores back on PointRCNN's logit scale (as AB3DMOT's output, whose scores are
    the raw detection scores); the evaluation ranks tracks by their *mean* score, which is not invariant to the
    monotone sigmoid. False: write the probabilities the tracker works with.
    ``camera_frame``: give the tracker the boxes in the upright camera frame (x_cam, z_cam, -y_cam), where AB3DMOT
    tracks, instead of the LiDAR frame (the camera is tilted by a fraction of a degree against the LiDAR, so overlaps
    and heights differ slightly).
    ``detection_2d``: write, as each track's 2D box and observation angle, those of the detection that last updated
    it (AB3DMOT's output) instead of the image projection of the tracked 3D box. The evaluation uses the 2D boxes
    to drop tracker boxes shorter than 25 px or inside DontCare regions.
    ``ab3dmot_ego``: with ``camera_frame`` and ``EgoMotion.POSITIONS``, move the tracks by AB3DMOT's ego-motion
    estimate (``ab3dmot_relative_motions``) rather than by the motion between the poses.

    Returns (KittiLabels output, wall seconds in ``update``, CPU seconds of this thread in ``update``).
    """
    import torch

    from perception.core.classes import CLASS_NAMES
    from perception.core.types import Detections
    from perception.data.kitti_format import KittiLabels, cam_to_lidar_boxes, lidar_to_cam_boxes
    from perception.tracking import Tracker

    torch.set_num_threads(1)
    det = seq.detections
    keep = np.isin(det.labels, [int(c) for c in classes])
    frames = det.frame[keep]
    if camera_frame:
        from perception.data.kitti_format import cam_to_upright_boxes

        boxes = cam_to_upright_boxes(det.boxes_cam[keep].reshape(-1, 7)).reshape(-1, 7)
        # world-from-upright camera: world-from-LiDAR @ LiDAR-from-rectified camera @ rectified-from-upright
        poses = seq.poses @ np.linalg.inv(UPRIGHT_FROM_RECT @ seq.calib.velo_to_rect)
        motions = ab3dmot_relative_motions(seq) if ab3dmot_ego else None
    else:
        boxes = cam_to_lidar_boxes(det.boxes_cam[keep], seq.calib).reshape(-1, 7)
        poses = seq.poses
        if ab3dmot_ego:
            raise ValueError("ab3dmot_ego: AB3DMOT's ego-motion estimate is defined in the camera frame (camera_frame)")
        motions = None
    scores = 1.0 / (1.0 + np.exp(-det.score[keep]))
    labels = det.labels[keep]
    order = np.argsort(frames, kind="stable")
    frames, boxes, scores, labels = frames[order], boxes[order], scores[order], labels[order]
    n_frames = min(seq.num_frames, len(seq.poses))
    starts = np.searchsorted(frames, np.arange(n_frames + 1))
    tracker = Tracker(config)
    out_frame, out_id, out_label, out_box, out_score, out_source = [], [], [], [], [], []
    seconds = cpu = 0.0
    for f in range(n_frames):
        s, e = starts[f], starts[f + 1]
        dets = Detections(boxes=boxes[s:e], scores=scores[s:e], labels=labels[s:e])
        t0, c0 = time.perf_counter(), time.thread_time()
        tracks = tracker.update(dets, poses[f], f * FRAME_DT, None if motions is None else motions[f])
        seconds += time.perf_counter() - t0
        cpu += time.thread_time() - c0
        if len(tracks):
            out_frame.append(np.full(len(tracks), f))
            out_id.append(tracks.track_ids)
            out_label.append(tracks.labels)
            out_box.append(_world_to_sensor(tracks.boxes, poses[f]))
            out_score.append(tracks.scores)
            out_source.append(tracker.last_sources)  # serial numbers = indices into this sorted detection list
    n = sum(len(x) for x in out_frame)
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
    if camera_frame:
        boxes_cam = upright_to_cam_boxes(cat(out_box, (0, 7)))
    else:
        boxes_cam = lidar_to_cam_boxes(cat(out_box, (0, 7)), seq.calib).reshape(-1, 7)
    label_arr = cat(out_label, (0,)).astype(np.int64)
    ry = boxes_cam[:, 6]
    track_scores = cat(out_score, (0,))
    alpha, bbox2d = ry - np.arctan2(boxes_cam[:, 0], boxes_cam[:, 2]), project_2d(boxes_cam, seq.calib.P2)
    if detection_2d:
        source = cat(out_source, (0,)).astype(np.int64)
        alpha, bbox2d = det.alpha[keep][order][source], det.bbox2d[keep][order][source]
    out = KittiLabels(
        frame=cat(out_frame, (0,)).astype(np.int64),
        track_id=cat(out_id, (0,)).astype(np.int64),
        type_name=np.array([CLASS_NAMES[c] for c in label_arr], dtype="<U14"),
        truncation=np.zeros(n),
        occlusion=np.zeros(n, dtype=np.int64),
        alpha=alpha,
        bbox2d=bbox2d,
        boxes_cam=boxes_cam,
        score=_to_logits(track_scores, scores, det.score[keep][order]) if logit_scores else track_scores,
        source=f"tracker:{seq.name}",
    )
    return out, seconds, cpu


def _world_to_sensor(boxes: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Exact inverse of ``transform_boxes(boxes, pose)`` (which turns headings by the pose's angle about z; with a
    tilted pose that is not what ``transform_boxes(., inv(pose))`` turns them back by)."""
    from perception.core.boxes import wrap_angle

    out = np.asarray(boxes, dtype=np.float64).copy()
    out[:, :3] = (out[:, :3] - pose[:3, 3]) @ pose[:3, :3]
    out[:, 6] = wrap_angle(out[:, 6] - np.arctan2(pose[1, 0], pose[0, 0]))
    return out


def _to_logits(p: np.ndarray, probabilities: np.ndarray, logits: np.ndarray) -> np.ndarray:
    """Track scores (probabilities) -> logits: a score that is one of the detections' ``probabilities`` gets that
    detection's exact ``logit`` (the evaluation thresholds at the track scores themselves, so a rounding error of
    the round trip would move a track across a threshold); others (decayed scores) go through ``_logit``."""
    out = _logit(p)
    if len(probabilities) == 0 or len(p) == 0:
        return out
    order = np.argsort(probabilities, kind="stable")
    pos = np.searchsorted(probabilities[order], p).clip(0, len(order) - 1)
    exact = probabilities[order][pos] == p
    out[exact] = logits[order][pos[exact]]
    return out


def _logit(p: np.ndarray) -> np.ndarray:
    """Inverse of the sigmoid the detections went through; decayed scores stay finite (clipped at 1e-12)."""
    p = np.clip(p, 1e-12, 1.0 - 1e-12)
    return np.log(p) - np.log1p(-p)


def _class_of(key: str):
    from perception.core.classes import ObjectClass

    return {"car": ObjectClass.CAR, "pedestrian": ObjectClass.PEDESTRIAN, "cyclist": ObjectClass.CYCLIST}[key]


def run_options(config_name: str, ab3dmot_ego: bool = False) -> dict:
    """``track_sequence`` options of a preset: every run writes the last detection's 2D box (AB3DMOT's output rule,
    so the evaluation's 2D filters treat all alike); AB3DMOT's preset also tracks in the camera frame, as AB3DMOT."""
    if ab3dmot_ego and config_name != "ab3dmot":
        raise ValueError(f"--ab3dmot-ego: only with --config ab3dmot, got --config {config_name}")
    camera = config_name == "ab3dmot"
    return {"camera_frame": camera, "detection_2d": True, "ab3dmot_ego": ab3dmot_ego}


def evaluate_class(
    seqs: list[KittiSequence], config, key: str, iou: float, logit_scores: bool = True, outputs=None, **options
) -> tuple[object, object, tuple[float, float], int]:
    """Track one class over ``seqs`` (``track_sequence`` ``options``) and score it.
    -> (AmotaResult with the reference's re-averaged means, the same with means computed once, (wall, CPU) update
    seconds, frames). ``outputs``: a dict that receives each sequence's tracks (KittiLabels), appended under its name.
    """
    from simval.metrics.kitti_eval import kitti_mot_sequence
    from simval.metrics.tracking import evaluate_amota

    mot, wall, cpu, frames = [], 0.0, 0.0, 0
    for seq in seqs:
        out, w, c = track_sequence(seq, config, (_class_of(key),), logit_scores, **options)
        wall, cpu = wall + w, cpu + c
        frames += min(seq.num_frames, len(seq.poses))
        mot.append(kitti_mot_sequence(seq.gt, out, key, seq.num_frames))
        if outputs is not None:
            outputs.setdefault(seq.name, []).append(out)
    ref = evaluate_amota(mot, iou_threshold=iou, mode="3d")
    return ref, evaluate_amota(mot, iou_threshold=iou, mode="3d", stable_means=True), (wall, cpu), frames


def merge_class_tracks(parts: list) -> object:
    """One sequence's per-class tracker outputs -> one KittiLabels in frame order (each class's own order kept) with
    track ids made unique across classes (each class's ids shifted past the previous classes'; every evaluation
    compares ids within a class only, so the figures are unchanged)."""
    from dataclasses import replace

    shifted, offset = [], 0
    for part in parts:
        shifted.append(replace(part, track_id=part.track_id + offset))
        if len(part):
            offset = int(shifted[-1].track_id.max()) + 1
    merged = _concat(shifted)
    order = np.argsort(merged.frame, kind="stable")
    return replace(merged.select(order), source=parts[0].source if parts else "")


def write_tracks(out_dir: Path, outputs: dict, seqs: list[KittiSequence]) -> list[Path]:
    """``--write``: ``out_dir/SEQ.txt`` (every class of the sequence, exact floats) and ``out_dir/
    evaluate_tracking.seqmap`` (the sequences and their frame counts, for ``simval score --seqmap``)."""
    from simval.io.kitti_export import write_tracking_output

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--write {out_dir}: exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [write_tracking_output(out_dir / f"{s.name}.txt", merge_class_tracks(outputs[s.name])) for s in seqs]
    seqmap = out_dir / "evaluate_tracking.seqmap"
    seqmap.write_text("".join(f"{s.name} empty 000000 {s.num_frames:06d}\n" for s in seqs))
    return paths + [seqmap]


def ab3dmot_output_scores(root: Path, iou: float) -> dict | None:
    """AB3DMOT's released val output scored by the same evaluation (the baseline of this run), if present: sAMOTA
    under the reference's rule and with per-track means computed once, MOTA."""
    from simval.metrics.kitti_eval import evaluate_kitti_tracking

    out_dir = root / "ab3dmot_reference_output" / "tracks_pointrcnn_val_H1"
    if not out_dir.is_dir():
        return None
    args = (root / "label_02", out_dir, root / "evaluate_tracking.seqmap.val", iou)
    report, stable = evaluate_kitti_tracking(*args), evaluate_kitti_tracking(*args, stable_means=True)
    return {
        k: {"samota": r.samota, "samota_stable": stable.per_class[k].samota, "mota": r.best.mota}
        for k, r in report.per_class.items()
    }
