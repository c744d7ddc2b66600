"""``simval bench tracking-kitti``: SimpleTrack on KITTI tracking with AB3DMOT's PointRCNN detections.

Runs the batched tracker over the KITTI sequences (``../shared/data/kitti_tracking``: PointRCNN detections, oxts
poses, calibration), one tracker per class as AB3DMOT does, in the world frame of the oxts poses, and scores the
tracks with the AB3DMOT-compatible evaluation of ``simval.metrics.kitti_eval`` (sAMOTA / AMOTA / MOTA at 3D IoU 0.25
by default, ``--iou``), under the reference's rule (per-track means re-averaged every pass, as AB3DMOT's published
figures) and with per-track means computed once, beside AB3DMOT's released output scored the same way (the
re-averaging can drop a whole track by a rounding step; docs/tracking.md) and AB3DMOT's published rows at the same
IoU (``AB3DMOT_PUBLISHED``: 0.25 and 0.5; none at other thresholds). Frames per second count only
``Tracker.update`` (AB3DMOT's figures also exclude loading), on one thread.

``--write DIR`` exports the tracks in KITTI format, one file per sequence with every class (track ids made unique
across the classes), floats written exactly (``simval.io.kitti_export.write_tracking_output``), and the sequence map
``DIR/evaluate_tracking.seqmap``: ``simval score --truth DATA/label_02 --pred DIR --seqmap DIR/evaluate_tracking.seqmap
--track-iou IOU`` (with ``--stable-means`` for the other rule) reproduces the printed figures exactly.

PointRCNN scores are logits; the tracker receives ``sigmoid(logit)`` (monotone, so the evaluation's score sweep is
unchanged) so that its score thresholds are probabilities; the written track scores go back to logits (``--scores``),
as AB3DMOT's output, because the evaluation averages the scores of each track. Output 2D boxes and observation
angles (the evaluation's small-object and DontCare rules use the boxes) are those of the detection that last updated
each track, as AB3DMOT writes them (``track_sequence(detection_2d=False)`` projects the tracked 3D box instead).

``--split train`` runs on the ten KITTI tracking training sequences outside the val split; ``--cv`` chooses the
per-class settings by cross-validation over val folds plus train (``simval.bench.tracking_kitti_cv``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

NAME = "tracking-kitti"
HELP = "SimpleTrack on KITTI val (PointRCNN detections): sAMOTA/MOTA with AB3DMOT's evaluation, and FPS"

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


def add_arguments(parser) -> None:
    parser.add_argument("--split", choices=("val", "train"), default="val", help="sequences to run (default val)")
    parser.add_argument(
        "--config",
        choices=("kitti", "paper", "simpletrack", "ab3dmot"),
        default="kitti",
        help="tracker preset (default kitti; ab3dmot: AB3DMOT's own KITTI settings in this tracker)",
    )
    parser.add_argument("--iou", type=float, default=0.25, help="3D IoU threshold of the evaluation (default 0.25)")
    parser.add_argument(
        "--cv-leave-one-out", action="store_true", help="with --cv: one val sequence per fold (a check of the split)"
    )
    parser.add_argument("--cv-classes", nargs="+", choices=CLASS_KEYS, default=CLASS_KEYS, help="classes of --cv")
    parser.add_argument(
        "--cv-bootstrap",
        type=int,
        default=200,
        metavar="N",
        help="with --cv: draws of the paired bootstrap over sequences against AB3DMOT's output (default 200; 0 none)",
    )
    parser.add_argument(
        "--scores",
        choices=("logit", "probability"),
        default="logit",
        help="scale of the written track scores (default logit: PointRCNN's raw scale, as AB3DMOT's output)",
    )
    parser.add_argument(
        "--cv",
        action="store_true",
        help="cross-validated choice of the per-class settings over val folds + train (simval.bench.tracking_kitti_cv)",
    )
    parser.add_argument(
        "--ab3dmot-ego",
        action="store_true",
        help="with --config ab3dmot: AB3DMOT's own ego-motion estimate (reproduces its output exactly)",
    )
    parser.add_argument("--data", type=Path, default=None, help="kitti_tracking folder (default ../shared/data/...)")
    parser.add_argument(
        "--write",
        type=Path,
        default=None,
        metavar="DIR",
        help="also export the tracks in KITTI format (DIR/SEQ.txt, exact floats, + DIR/evaluate_tracking.seqmap) "
        "for simval score or other KITTI tools",
    )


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


def _preset(name: str):
    from perception.tracking import ab3dmot_kitti_config, kitti_config, paper_diou_config, simpletrack_config

    presets = {
        "kitti": kitti_config,
        "paper": paper_diou_config,
        "simpletrack": simpletrack_config,
        "ab3dmot": ab3dmot_kitti_config,
    }
    return presets[name]()


def main(args) -> int:
    from simval.bench.common import machine_info, print_table
    from simval.commands.bench import write_json

    root = data_root(args.data)
    if args.cv and args.write is not None:
        raise ValueError("--write exports the tracks of one run; it does not apply to --cv")
    if args.cv:
        from simval.bench import tracking_kitti_cv as cv

        result = cv.run(root, args.iou, tuple(args.cv_classes), args.cv_leave_one_out, args.cv_bootstrap)
        folds = [f["held_out"] for f in next(iter(result.values()))["folds"]]
        cv.print_report(result, len(folds))
        write_json(args.json, {"iou": args.iou, "folds": folds, "classes": result, "machine": machine_info()})
        return 0
    split = args.split
    logit = args.scores == "logit"
    seqs = [load_sequence(root, n, nf) for n, nf in split_sequences(root, split)]
    config = _preset(args.config)
    options = run_options(args.config, args.ab3dmot_ego)
    ab3dmot_run = ab3dmot_output_scores(root, args.iou) if split == "val" else None
    published = ab3dmot_published(args.iou)  # AB3DMOT's rows at this IoU (None: it published none there)
    outputs: dict | None = {} if args.write is not None else None
    rows, per_class = [], {}
    for key in CLASS_KEYS:
        res, stable, (wall, cpu), frames = evaluate_class(seqs, config, key, args.iou, logit, outputs, **options)
        ref = published[key] if published else None
        per_class[key] = {
            **res.as_dict(),
            "samota_stable_means": stable.samota,
            "fps_wall": frames / wall,
            "fps_cpu": frames / cpu,
            "frames": frames,
            "ab3dmot_published": ref,
            "ab3dmot_fps": AB3DMOT_FPS[key],
            "ab3dmot_output_rescored": ab3dmot_run[key] if ab3dmot_run else None,
        }
        rows.append(
            (
                key,
                res.samota * 100,
                ref["samota"] if ref else "",
                stable.samota * 100,
                ab3dmot_run[key]["samota_stable"] * 100 if ab3dmot_run else "",
                res.best.mota * 100,
                ref["mota"] if ref else "",
                res.best.id_switches,
                frames / cpu,
                frames / wall,
                AB3DMOT_FPS[key],
            )
        )
    from simval.metrics.kitti_eval import mean_of_defined

    mean = mean_of_defined([per_class[k]["samota"] for k in CLASS_KEYS]) * 100
    mean_stable = mean_of_defined([per_class[k]["samota_stable_means"] for k in CLASS_KEYS]) * 100
    ab3dmot_mean = float(np.mean([published[k]["samota"] for k in CLASS_KEYS])) if published else ""
    ab3dmot_out_mean = ""
    if ab3dmot_run:
        ab3dmot_out_mean = mean_of_defined([ab3dmot_run[k]["samota_stable"] for k in CLASS_KEYS]) * 100
    # AB3DMOT's mean of its three class rows (89.95 at 0.25); its README's "overall" (89.62) is printed below the table
    rows.append(("mean", mean, ab3dmot_mean, mean_stable, ab3dmot_out_mean, "", "", "", "", "", ""))
    # all classes in one tracker, as the pipeline runs it: frames per second of the whole frame
    joint_wall = joint_cpu = 0.0
    joint_frames = 0
    for seq in seqs:
        _, w, c = track_sequence(seq, config, tuple(_class_of(k) for k in CLASS_KEYS), **options)
        joint_wall, joint_cpu = joint_wall + w, joint_cpu + c
        joint_frames += min(seq.num_frames, len(seq.poses))
    rows.append(("all classes", "", "", "", "", "", "", "", joint_frames / joint_cpu, joint_frames / joint_wall, ""))
    print_table(
        f"SimpleTrack ({config.name}) on KITTI {split}, {len(seqs)} sequences, 3D IoU {args.iou}",
        [
            "class",
            "sAMOTA",
            "AB3DMOT",
            "sAMOTA (means once)",
            "AB3DMOT output (means once)",
            "MOTA",
            "AB3DMOT",
            "IDS",
            "FPS cpu",
            "FPS wall",
            "AB3DMOT FPS",
        ],
        rows,
        width=160,
    )
    if published:
        overall = AB3DMOT_PUBLISHED_OVERALL_SAMOTA[published_iou(args.iou)]
        where = f"its published rows at 3D IoU {args.iou:g} (overall {overall})"
    else:
        where = f"none: it published rows at 3D IoU {' and '.join(f'{t:g}' for t in AB3DMOT_PUBLISHED)} only"
    print(
        f"sAMOTA: AB3DMOT's evaluation as published (per-track means re-averaged every pass); AB3DMOT: {where}. "
        "'means once': the same evaluation with each track's mean computed once, beside AB3DMOT's released val "
        "output scored so (docs/tracking.md: the re-averaging moves KITTI cyclist sAMOTA by points)."
    )
    if ab3dmot_run:
        print(
            "AB3DMOT's own output, scored by the same evaluation (reference rule): "
            + ", ".join(f"{k} {v['samota'] * 100:.2f}" for k, v in ab3dmot_run.items())
        )
    written = None
    if outputs is not None:
        paths = write_tracks(args.write, outputs, seqs)
        written = str(args.write)
        print(
            f"wrote {len(paths) - 1} sequences of tracks to {args.write}; re-score with: simval score --truth "
            f"{root / 'label_02'} --pred {args.write} --seqmap {paths[-1]} --track-iou {args.iou:g} [--stable-means]"
        )
    payload = {
        "split": split,
        "tracks_written": written,
        "ab3dmot_published_overall_samota": AB3DMOT_PUBLISHED_OVERALL_SAMOTA[published_iou(args.iou)]
        if published
        else None,
        "sequences": [s.name for s in seqs],
        "config": config.name,
        "iou": args.iou,
        "per_class": per_class,
        "mean_samota": mean,
        "mean_samota_stable_means": mean_stable,
        "all_classes_fps_cpu": joint_frames / joint_cpu,
        "all_classes_fps_wall": joint_frames / joint_wall,
        "machine": machine_info(),
    }
    write_json(args.json, payload)
    return 0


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
