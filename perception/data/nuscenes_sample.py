"""Read-only loader of a nuScenes keyframe as stored by mmdetection3d's info pickles (``info_version`` 1.1):
``<name>.pkl`` with calibration and instances, six camera JPEGs and the LIDAR_TOP ``.pcd.bin`` beside it.

Frame: points (N, 5) [x, y, z, intensity, t_offset = 0] in the LIDAR_TOP frame (the file's 5th column is the ring
index, dropped); images RGB in the pickle's camera order; ego_pose = ego2global @ lidar2ego. Truth: boxes converted
from mmdet3d's bottom-centre LiDAR boxes to the project's centre convention; pedestrian -> Pedestrian, car -> Car,
bicycle -> Cyclist (other categories are skipped).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import numpy as np

from perception.core.boxes import wrap_angle
from perception.core.classes import ObjectClass
from perception.core.types import CameraCalib, Frame, Truth

CLASS_MAP = {"pedestrian": ObjectClass.PEDESTRIAN, "car": ObjectClass.CAR, "bicycle": ObjectClass.CYCLIST}


def _read_image(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: cannot be read as an image")
    return np.ascontiguousarray(img[:, :, ::-1])


def load_nuscenes_sample(pkl_path: Path | str, index: int = 0) -> tuple[Frame, Truth]:
    pkl_path = Path(pkl_path)
    with open(pkl_path, "rb") as fh:
        info = pickle.load(fh)
    try:
        meta, entries = info["metainfo"], info["data_list"]
        d = entries[index]
        categories = {v: k for k, v in meta["categories"].items()}
        lidar = d["lidar_points"]
    except (KeyError, IndexError, TypeError) as exc:
        raise ValueError(f"{pkl_path}: not an mmdet3d nuScenes info pickle with sample {index} ({exc!r})") from exc
    folder = pkl_path.parent
    raw = np.fromfile(folder / Path(lidar["lidar_path"]).name, dtype=np.float32)
    n_feat = int(lidar.get("num_pts_feats", 5))
    if raw.size % n_feat:
        raise ValueError(f"{lidar['lidar_path']}: {raw.size} floats is not a multiple of {n_feat} features")
    pts = raw.reshape(-1, n_feat)
    points = np.zeros((len(pts), 5), np.float32)
    points[:, :4] = pts[:, :4]
    images, cameras = [], []
    for name, cam in d["images"].items():
        img = _read_image(folder / Path(cam["img_path"]).name)
        k = np.asarray(cam["cam2img"], dtype=np.float64)[:3, :3]
        l2c = np.asarray(cam["lidar2cam"], dtype=np.float64)
        if l2c.shape != (4, 4):
            raise ValueError(f"{pkl_path}: images.{name}.lidar2cam has shape {l2c.shape}, expected (4, 4)")
        images.append(img)
        cameras.append(CameraCalib(intrinsics=k, lidar2cam=l2c, width=img.shape[1], height=img.shape[0]))
    ego_pose = np.asarray(d["ego2global"], dtype=np.float64) @ np.asarray(lidar["lidar2ego"], dtype=np.float64)
    boxes, labels, velocities = [], [], []
    for inst in d.get("instances", []):
        cls = CLASS_MAP.get(categories.get(int(inst["bbox_label_3d"]), ""))
        if cls is None or not inst.get("bbox_3d_isvalid", True):
            continue
        x, y, z, length, width, height, yaw = (float(v) for v in inst["bbox_3d"][:7])
        boxes.append([x, y, z + height / 2, length, width, height, float(wrap_angle(yaw))])
        labels.append(int(cls))
        vx, vy = (float(v) for v in inst.get("velocity", [0.0, 0.0])[:2])
        velocities.append([vx, vy, 0.0])
    frame = Frame(
        points=points,
        images=images,
        cameras=cameras,
        ego_pose=ego_pose,
        timestamp=float(d["timestamp"]),
        sequence=str(d.get("token", "")),
    )
    truth = Truth(
        boxes=np.asarray(boxes, dtype=np.float64).reshape(-1, 7),
        labels=np.asarray(labels, dtype=np.int64),
        track_ids=np.arange(len(boxes)),
        velocities=np.asarray(velocities, dtype=np.float64).reshape(-1, 3),
        ego_pose=ego_pose,
        timestamp=float(d["timestamp"]),
    )
    return frame, truth
