"""Read-only loaders of KITTI object-benchmark frames: velodyne ``.bin``, ``image_2`` PNG, ``calib`` text, and the
optional ``label_2`` text, returned as the project's ``Frame`` / ``Truth``.

Calibration: lidar2cam = T(K^-1 P2[:, 3]) @ R0_rect @ Tr_velo_to_cam so that ``K @ lidar2cam`` equals
``P2 @ R0_rect @ Tr_velo_to_cam`` (P2's baseline offset is folded into the extrinsics).
Labels: camera-frame boxes (h, w, l, bottom centre x, y, z, rotation_y) -> LiDAR centre boxes,
yaw = -rotation_y - pi/2; Car, Pedestrian and Cyclist kept (other types skipped).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.core.boxes import wrap_angle
from perception.core.classes import ObjectClass
from perception.core.types import CameraCalib, Frame, Truth

KITTI_CLASSES = {"Car": ObjectClass.CAR, "Pedestrian": ObjectClass.PEDESTRIAN, "Cyclist": ObjectClass.CYCLIST}


def read_calib(path: Path | str) -> dict[str, np.ndarray]:
    """KITTI object calib file -> {'P2': (3, 4), 'R0_rect': (3, 3), 'Tr_velo_to_cam': (3, 4), ...}."""
    path = Path(path)
    out: dict[str, np.ndarray] = {}
    for line in path.read_text().splitlines():
        if ":" not in line:
            continue
        key, vals = line.split(":", 1)
        try:
            arr = np.array([float(v) for v in vals.split()])
        except ValueError as exc:
            raise ValueError(f"{path}: key {key!r} has a non-numeric value") from exc
        out[key.strip()] = arr
    shapes = {"P2": (3, 4), "R0_rect": (3, 3), "Tr_velo_to_cam": (3, 4)}
    for key, shape in shapes.items():
        if key not in out or out[key].size != shape[0] * shape[1]:
            raise ValueError(f"{path}: missing or malformed {key} (expected {shape[0] * shape[1]} numbers)")
        out[key] = out[key].reshape(shape)
    return out


def camera_from_calib(calib: dict[str, np.ndarray], width: int, height: int) -> CameraCalib:
    p2 = calib["P2"]
    k = p2[:, :3]
    r0 = np.eye(4)
    r0[:3, :3] = calib["R0_rect"]
    tr = np.eye(4)
    tr[:3] = calib["Tr_velo_to_cam"]
    off = np.eye(4)
    off[:3, 3] = np.linalg.solve(k, p2[:, 3])
    return CameraCalib(intrinsics=k, lidar2cam=off @ r0 @ tr, width=width, height=height)


def read_labels(path: Path | str, lidar2cam_rect: np.ndarray) -> Truth:
    """label_2 file -> Truth in the LiDAR frame. ``lidar2cam_rect`` = R0_rect @ Tr_velo_to_cam (4, 4)."""
    path = Path(path)
    cam2lidar = np.linalg.inv(lidar2cam_rect)
    boxes, labels, occl = [], [], []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        f = line.split()
        if not f:
            continue
        if len(f) < 15:
            raise ValueError(f"{path}:{n}: expected 15 fields, got {len(f)}")
        cls = KITTI_CLASSES.get(f[0])
        if cls is None:
            continue
        h, w, length, x, y, z, ry = (float(v) for v in f[8:15])
        centre = cam2lidar @ np.array([x, y - h / 2, z, 1.0])
        boxes.append([centre[0], centre[1], centre[2], length, w, h, float(wrap_angle(-ry - np.pi / 2))])
        labels.append(int(cls))
        occl.append(int(float(f[2])))
    return Truth(
        boxes=np.asarray(boxes, dtype=np.float64).reshape(-1, 7),
        labels=np.asarray(labels, dtype=np.int64),
        track_ids=np.arange(len(boxes)),
        occlusion=np.asarray(occl, dtype=np.int64),
    )


def load_kitti_object(root: Path | str, frame_id: str) -> tuple[Frame, Truth | None]:
    """``root`` holds velodyne/, image_2/, calib/ (and optionally label_2/) with files named ``frame_id``."""
    root = Path(root)
    bin_path = root / "velodyne" / f"{frame_id}.bin"
    raw = np.fromfile(bin_path, dtype=np.float32)
    if raw.size == 0 or raw.size % 4:
        raise ValueError(f"{bin_path}: {raw.size} floats is not a non-empty multiple of 4 (x, y, z, reflectance)")
    pts = raw.reshape(-1, 4)
    points = np.zeros((len(pts), 5), np.float32)
    points[:, :4] = pts
    img_path = root / "image_2" / f"{frame_id}.png"
    img = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{img_path}: cannot be read as an image")
    img = np.ascontiguousarray(img[:, :, ::-1])
    calib = read_calib(root / "calib" / f"{frame_id}.txt")
    cam = camera_from_calib(calib, img.shape[1], img.shape[0])
    frame = Frame(points=points, images=[img], cameras=[cam], sequence=str(root), frame_index=int(frame_id))
    label_path = root / "label_2" / f"{frame_id}.txt"
    truth = None
    if label_path.exists():
        r0 = np.eye(4)
        r0[:3, :3] = calib["R0_rect"]
        tr = np.eye(4)
        tr[:3] = calib["Tr_velo_to_cam"]
        truth = read_labels(label_path, r0 @ tr)
    return frame, truth
