"""KITTI object data (``velodyne/``, ``image_2/``, ``calib/``, ``label_2/``) as (Frame, Truth) pairs, through the
readers of ``simval.io.kitti``: a frame source for ``perception.data.detection.DetectionDataset``.

KITTI has 4 point fields; ``t_offset`` is set to 0. ``P2 = K [I | t]`` is split into the intrinsics ``K`` and a
``lidar2cam = [I | t] R0_rect Tr_velo_to_cam``, so ``lidar2img`` equals ``P2 R0_rect Tr_velo_to_cam`` exactly.
Objects outside the three classes (Van, DontCare, ...) are dropped; track ids are the row numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.core.boxes import points_in_boxes, transform_boxes
from perception.core.types import CameraCalib, Frame, Truth
from perception.data.native import read_image
from simval.io.kitti import KittiCalib, cam_to_lidar_boxes, read_calib, read_object_labels


def camera_calib(calib: KittiCalib, width: int, height: int) -> CameraCalib:
    K = np.asarray(calib.P2[:, :3], dtype=np.float64)
    t = np.linalg.solve(K, calib.P2[:, 3])
    shift = np.eye(4)
    shift[:3, 3] = t
    return CameraCalib(intrinsics=K, lidar2cam=shift @ calib.velo_to_rect, width=width, height=height)


def read_velodyne(path: Path) -> np.ndarray:
    raw = Path(path).read_bytes()
    if len(raw) % 16:
        raise ValueError(f"{path}: {len(raw)} bytes is not a whole number of 4-float32 KITTI points (truncated?)")
    pts = np.frombuffer(raw, dtype="<f4").reshape(-1, 4)
    return np.c_[pts, np.zeros(len(pts), np.float32)].astype(np.float32)


class KittiObjectFrames:
    """Frames of a KITTI object folder (``root/velodyne`` etc.); ``ids`` defaults to every ``velodyne/*.bin``."""

    def __init__(self, root: Path | str, ids: list[str] | None = None, with_labels: bool = True):
        self.root = Path(root)
        if not (self.root / "velodyne").is_dir():
            raise FileNotFoundError(f"{self.root}: no velodyne/ folder (not a KITTI object layout)")
        self.ids = ids if ids is not None else sorted(p.stem for p in (self.root / "velodyne").glob("*.bin"))
        self.with_labels = with_labels

    def __len__(self) -> int:
        return len(self.ids)

    def frame(self, i: int, with_images: bool = True) -> Frame:
        fid = self.ids[i]
        img_path = self.root / "image_2" / f"{fid}.png"
        image = read_image(img_path)
        calib = camera_calib(read_calib(self.root / "calib" / f"{fid}.txt"), image.shape[1], image.shape[0])
        return Frame(
            points=read_velodyne(self.root / "velodyne" / f"{fid}.bin"),
            images=[image] if with_images else [],
            cameras=[calib],
            frame_index=i,
            sequence=str(self.root),
        )

    def truth(self, i: int, points: np.ndarray | None = None) -> Truth:
        fid = self.ids[i]
        kc = read_calib(self.root / "calib" / f"{fid}.txt")
        labels = read_object_labels(self.root / "label_2" / f"{fid}.txt")
        keep = labels.labels >= 0
        boxes = cam_to_lidar_boxes(labels.boxes_cam[keep], kc)
        if points is None:
            points = read_velodyne(self.root / "velodyne" / f"{fid}.bin")
        n = len(boxes)
        return Truth(
            boxes=boxes,
            labels=labels.labels[keep],
            track_ids=np.arange(n, dtype=np.int64),
            boxes_world=transform_boxes(boxes, np.eye(4)),
            velocities=np.zeros((n, 3)),
            num_points=points_in_boxes(points, boxes).sum(0).astype(np.int64) if n else np.zeros(0, np.int64),
            visible=np.ones(n),
            occlusion=np.clip(labels.occlusion[keep], 0, 2),
        )

    def __getitem__(self, i: int) -> tuple[Frame, Truth]:
        frame = self.frame(i)
        return frame, self.truth(i, frame.points)
