"""Export of (Frame, Truth) sequences to the KITTI object and KITTI tracking layouts.

So that KITTI tools (OpenPCDet, mmdetection3d, AB3DMOT, the KITTI devkits) read our data. The files read back through
``perception.data.kitti_format`` (the same readers used for the real KITTI data), which the tests check to 1e-4.

Object layout (one KITTI "frame" per (sequence, frame); ``mapping.txt`` says which)::

    OUT/velodyne/000000.bin   float32 (N, 4) x, y, z, intensity (the per-point time is dropped)
    OUT/image_2/000000.png    camera 0
    OUT/calib/000000.txt      P0..P3 (= [K | 0]), R0_rect (identity), Tr_velo_to_cam (our lidar2cam), Tr_imu_to_velo
    OUT/label_2/000000.txt    type trunc occ alpha x1 y1 x2 y2 h w l x y z ry
    OUT/ImageSets/train.txt   every frame id (OpenPCDet / mmdetection3d expect a split file)

Tracking layout (one KITTI sequence per native sequence)::

    OUT/velodyne/0000/000000.bin, OUT/image_02/0000/000000.png, OUT/calib/0000.txt,
    OUT/label_02/0000.txt (frame track_id type trunc occ alpha x1 y1 x2 y2 h w l x y z ry),
    OUT/oxts/0000.txt (poses as GPS/IMU packets; IMU = LiDAR frame)

Tracker output (``write_tracking_output``, 18 columns: the tracking label columns and a score) writes every float as
its shortest exact decimal (``repr``), so re-scoring the file reproduces the in-memory evaluation bit for bit: the
AB3DMOT evaluation thresholds at the per-track mean scores themselves, and six decimals (``write_tracking_labels``)
move it: AB3DMOT's sequence 0015 cyclists with probability scores score 98.57 sAMOTA in memory, 64.80 re-read.

Which objects: those whose centre lies in front of the camera and whose projected box overlaps the image (the KITTI
convention: labels cover the camera field of view). Our camera frame is already rectified, so R0_rect is identity and
P2 = [K | 0]. Truncation is 1 - (clipped 2D box area / unclipped area) for object labels, and that value binned to
0 (< 0.1), 1 (< 0.5), 2 for tracking labels; occlusion is Truth.occlusion (0..2).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.core.boxes import corners_3d, wrap_angle
from perception.core.classes import CLASS_NAMES
from perception.core.types import CameraCalib, Frame, Truth
from perception.data.kitti_format import (
    EARTH_RADIUS,
    KittiCalib,
    KittiLabels,
    lidar_to_cam_boxes,
    write_tracking_labels,
)
from simval.io.native import atomic_write, encode_image

MIN_DEPTH = 0.1  # m, corners closer to the camera plane are clamped there before projection
OXTS_ORIGIN = (49.011, 8.4165, 112.0)  # lat (deg), lon (deg), alt (m) of the first pose (Karlsruhe, as KITTI)


@dataclass(frozen=True)
class CameraObjects:
    """Objects of one frame inside the camera's view, in KITTI terms."""

    index: np.ndarray  # (M,) rows of the Truth they come from
    boxes_cam: np.ndarray  # (M, 7) [x, y, z, h, w, l, ry] camera frame, bottom centre
    bbox2d: np.ndarray  # (M, 4) [x1, y1, x2, y2] pixels, clipped to the image
    truncation: np.ndarray  # (M,) in [0, 1]
    alpha: np.ndarray  # (M,) rad


def kitti_calib(calib: CameraCalib) -> KittiCalib:
    """Our camera calibration as KITTI matrices (rectification identity, P2 = [K | 0])."""
    P2 = np.zeros((3, 4))
    P2[:, :3] = calib.intrinsics
    return KittiCalib(
        P2=P2, R0_rect=np.eye(3), Tr_velo_to_cam=np.asarray(calib.lidar2cam)[:3].copy(), Tr_imu_to_velo=np.eye(4)[:3]
    )


def calib_text(calib: CameraCalib) -> str:
    """The KITTI object calibration file of one camera."""
    k = kitti_calib(calib)

    def row(name: str, m: np.ndarray) -> str:
        return f"{name}: " + " ".join(f"{v:.12e}" for v in np.asarray(m).ravel())

    lines = [row(f"P{i}", k.P2) for i in range(4)]
    lines += [
        row("R0_rect", k.R0_rect),
        row("Tr_velo_to_cam", k.Tr_velo_to_cam),
        row("Tr_imu_to_velo", k.Tr_imu_to_velo),
    ]
    return "\n".join(lines) + "\n"


def camera_objects(truth: Truth, calib: CameraCalib) -> CameraObjects:
    """Select the truth objects in the camera's view and compute their KITTI fields."""
    n = len(truth)
    boxes = np.asarray(truth.boxes, dtype=np.float64).reshape(n, 7)
    kc = kitti_calib(calib)
    cam = lidar_to_cam_boxes(boxes, kc)  # (N, 7)
    centre_cam = np.c_[boxes[:, :3], np.ones(n)] @ np.asarray(calib.lidar2cam).T  # (N, 4)
    corners = corners_3d(boxes).reshape(-1, 3)  # (N*8, 3)
    proj = np.c_[corners, np.ones(len(corners))] @ calib.lidar2img.T  # (N*8, 4)
    depth = np.maximum(proj[:, 2], MIN_DEPTH)
    uv = (proj[:, :2] / depth[:, None]).reshape(n, 8, 2)
    lo, hi = uv.min(axis=1), uv.max(axis=1)  # (N, 2)
    full = np.c_[lo, hi]
    clipped = full.copy()
    clipped[:, [0, 2]] = np.clip(full[:, [0, 2]], 0, calib.width - 1)
    clipped[:, [1, 3]] = np.clip(full[:, [1, 3]], 0, calib.height - 1)
    area_full = np.prod(np.maximum(full[:, 2:] - full[:, :2], 1e-9), axis=1)
    area_clip = np.prod(np.maximum(clipped[:, 2:] - clipped[:, :2], 0.0), axis=1)
    keep = (centre_cam[:, 2] > MIN_DEPTH) & (area_clip > 0)
    idx = np.flatnonzero(keep)
    alpha = wrap_angle(cam[idx, 6] - np.arctan2(cam[idx, 0], cam[idx, 2]))
    trunc = np.clip(1.0 - area_clip[idx] / area_full[idx], 0.0, 1.0)
    return CameraObjects(idx, cam[idx], clipped[idx], trunc, alpha)


def object_label_text(truth: Truth, objs: CameraObjects) -> str:
    lines = []
    for j, i in enumerate(objs.index):
        x, y, z, h, w, length, ry = objs.boxes_cam[j]
        cols = [
            CLASS_NAMES[int(truth.labels[i])],
            f"{objs.truncation[j]:.4f}",
            f"{int(truth.occlusion[i])}",
            f"{objs.alpha[j]:.6f}",
            *(f"{v:.4f}" for v in objs.bbox2d[j]),
            *(f"{v:.6f}" for v in (h, w, length, x, y, z, ry)),
        ]
        lines.append(" ".join(cols))
    return "\n".join(lines) + ("\n" if lines else "")


def velodyne_bytes(frame: Frame) -> bytes:
    return np.ascontiguousarray(np.asarray(frame.points)[:, :4], dtype="<f4").tobytes()


def _check_frame(frame: Frame, what: str) -> None:
    if not frame.cameras or not frame.images:
        raise ValueError(f"{what}: KITTI export needs a camera (calibration and image); the frame has none")


def export_object(items: Iterable[tuple[Frame, Truth]], out: Path | str, start: int = 0) -> list[str]:
    """Write (Frame, Truth) pairs in the KITTI object layout under ``out``; returns the frame ids written.

    Ids count from ``start``; ``mapping.txt`` lists ``id sequence frame_index`` for each.
    """
    out = Path(out)
    for d in ("velodyne", "image_2", "calib", "label_2", "ImageSets"):
        (out / d).mkdir(parents=True, exist_ok=True)
    ids, mapping = [], []
    for k, (frame, truth) in enumerate(items, start=start):
        fid = f"{k:06d}"
        _check_frame(frame, f"frame {fid} ({frame.sequence}:{frame.frame_index})")
        calib = frame.cameras[0]
        objs = camera_objects(truth, calib)
        atomic_write(out / "velodyne" / f"{fid}.bin", velodyne_bytes(frame))
        atomic_write(out / "image_2" / f"{fid}.png", encode_image(frame.images[0], "png"))
        atomic_write(out / "calib" / f"{fid}.txt", calib_text(calib).encode())
        atomic_write(out / "label_2" / f"{fid}.txt", object_label_text(truth, objs).encode())
        ids.append(fid)
        mapping.append(f"{fid} {frame.sequence or '-'} {frame.frame_index}")
    atomic_write(out / "ImageSets" / "train.txt", ("\n".join(ids) + "\n").encode())
    atomic_write(out / "mapping.txt", ("\n".join(mapping) + "\n").encode())
    return ids


def tracking_labels(truths: list[Truth], calib: CameraCalib) -> KittiLabels:
    """KITTI tracking labels (all frames of a sequence) of the objects in the camera's view."""
    rows = []
    for f, truth in enumerate(truths):
        objs = camera_objects(truth, calib)
        for j, i in enumerate(objs.index):
            level = 0 if objs.truncation[j] < 0.1 else 1 if objs.truncation[j] < 0.5 else 2
            rows.append(
                (
                    f,
                    int(truth.track_ids[i]),
                    CLASS_NAMES[int(truth.labels[i])],
                    level,
                    int(truth.occlusion[i]),
                    objs.alpha[j],
                    objs.bbox2d[j],
                    objs.boxes_cam[j],
                )
            )
    m = len(rows)
    return KittiLabels(
        frame=np.array([r[0] for r in rows], dtype=np.int64),
        track_id=np.array([r[1] for r in rows], dtype=np.int64),
        type_name=np.array([r[2] for r in rows], dtype="<U14"),
        truncation=np.array([r[3] for r in rows], dtype=np.float64),
        occlusion=np.array([r[4] for r in rows], dtype=np.int64),
        alpha=np.array([r[5] for r in rows], dtype=np.float64),
        bbox2d=np.array([r[6] for r in rows], dtype=np.float64).reshape(m, 4),
        boxes_cam=np.array([r[7] for r in rows], dtype=np.float64).reshape(m, 7),
        score=np.full(m, math.nan),
    )


def oxts_text(ego_poses: np.ndarray) -> str:
    """(F, 4, 4) world-from-LiDAR poses -> KITTI OXTS lines (IMU = LiDAR frame).

    Inverts the devkit's Mercator projection around ``OXTS_ORIGIN``: ``perception.data.kitti_format.lidar_poses`` of
    these lines gives the poses relative to the first one. Velocities and accelerations are written as 0.
    """
    poses = np.asarray(ego_poses, dtype=np.float64)
    lat0, lon0, alt0 = OXTS_ORIGIN
    scale = math.cos(math.radians(lat0))
    tx0 = scale * EARTH_RADIUS * math.radians(lon0)
    ty0 = scale * EARTH_RADIUS * math.log(math.tan(math.radians(90.0 + lat0) / 2.0))
    rel = np.linalg.inv(poses[0]) @ poses if len(poses) else poses
    lines = []
    for T in rel:
        tx, ty, tz = tx0 + T[0, 3], ty0 + T[1, 3], alt0 + T[2, 3]
        lon = math.degrees(tx / (scale * EARTH_RADIUS))
        lat = math.degrees(2.0 * math.atan(math.exp(ty / (scale * EARTH_RADIUS)))) - 90.0
        R = T[:3, :3]
        pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
        vals = (
            [lat, lon, tz, roll, pitch, yaw] + [0.0] * 19 + [4, 10, 4, 4, 6]
        )  # navstat numsats posmode velmode orimode
        lines.append(" ".join(repr(float(v)) if i < 25 else str(v) for i, v in enumerate(vals)))
    return "\n".join(lines) + ("\n" if lines else "")


def export_tracking(sequences: Iterable[Iterable[tuple[Frame, Truth]]], out: Path | str, start: int = 0) -> list[str]:
    """Write each sequence of (Frame, Truth) pairs as one KITTI tracking sequence; returns the sequence ids."""
    out = Path(out)
    for d in ("velodyne", "image_02", "calib", "label_02", "oxts"):
        (out / d).mkdir(parents=True, exist_ok=True)
    ids = []
    for s, items in enumerate(sequences, start=start):
        sid = f"{s:04d}"
        (out / "velodyne" / sid).mkdir(exist_ok=True)
        (out / "image_02" / sid).mkdir(exist_ok=True)
        truths, poses, calib = [], [], None
        for f, (frame, truth) in enumerate(items):
            _check_frame(frame, f"sequence {sid} frame {f}")
            calib = calib or frame.cameras[0]
            atomic_write(out / "velodyne" / sid / f"{f:06d}.bin", velodyne_bytes(frame))
            atomic_write(out / "image_02" / sid / f"{f:06d}.png", encode_image(frame.images[0], "png"))
            truths.append(truth)
            poses.append(np.asarray(frame.ego_pose, dtype=np.float64))
        if calib is None:
            raise ValueError(f"sequence {sid}: no frames to export")
        atomic_write(out / "calib" / f"{sid}.txt", calib_text(calib).encode())
        tmp = out / "label_02" / f".{sid}.txt.tmp"
        write_tracking_labels(tmp, tracking_labels(truths, calib))
        tmp.replace(out / "label_02" / f"{sid}.txt")
        atomic_write(out / "oxts" / f"{sid}.txt", oxts_text(np.stack(poses)).encode())
        ids.append(sid)
    return ids


def _exact(v) -> str:
    """The shortest decimal that reads back (``float``) to the same double."""
    return repr(float(v))


def tracking_output_text(labels: KittiLabels) -> str:
    """KITTI tracking lines of ``labels`` (frame order as given), floats exact; the score column only where finite.

    ``frame track_id type truncation occlusion alpha x1 y1 x2 y2 h w l x y z ry [score]``.
    """
    lines = []
    for i in range(len(labels)):
        x, y, z, h, w, length, ry = labels.boxes_cam[i]
        cols = [
            str(int(labels.frame[i])),
            str(int(labels.track_id[i])),
            str(labels.type_name[i]),
            _exact(labels.truncation[i]),
            str(int(labels.occlusion[i])),
            _exact(labels.alpha[i]),
            *(_exact(v) for v in labels.bbox2d[i]),
            *(_exact(v) for v in (h, w, length, x, y, z, ry)),
        ]
        if math.isfinite(labels.score[i]):
            cols.append(_exact(labels.score[i]))
        lines.append(" ".join(cols))
    return "\n".join(lines) + ("\n" if lines else "")


def write_tracking_output(path: Path | str, labels: KittiLabels) -> Path:
    """Write one sequence of tracker output (``tracking_output_text``) atomically; frames must not go back."""
    if len(labels) and np.any(np.diff(labels.frame) < 0):
        raise ValueError(f"{path}: tracker output must be in frame order (the KITTI readers require it)")
    path = Path(path)
    atomic_write(path, tracking_output_text(labels).encode())
    return path
