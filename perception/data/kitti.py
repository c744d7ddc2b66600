"""Read-only loader of KITTI object-benchmark frames: velodyne ``.bin``, ``image_2`` PNG, ``calib`` text and the
optional ``label_2`` text, returned as the project's ``Frame`` / ``Truth``.

The text formats and the camera -> LiDAR box conversion are those of ``perception.data.kitti_format``; Car, Pedestrian
and Cyclist labels are kept, other types skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.core.types import Frame, Truth
from perception.data.kitti_format import cam_to_lidar_boxes, read_calib, read_object_labels
from perception.data.native import decode_image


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
    if not img_path.is_file():
        raise FileNotFoundError(f"{img_path}: missing")
    img, warning = decode_image(np.fromfile(img_path, dtype=np.uint8))
    if warning:
        raise ValueError(f"{img_path}: corrupt image data ({warning})")
    if img is None:
        raise ValueError(f"{img_path}: cannot be read as an image")
    img = np.ascontiguousarray(img[:, :, ::-1])
    calib = read_calib(root / "calib" / f"{frame_id}.txt")
    frame = Frame(
        points=points,
        images=[img],
        cameras=[calib.camera(img.shape[1], img.shape[0])],
        sequence=str(root),
        frame_index=int(frame_id),
    )
    label_path = root / "label_2" / f"{frame_id}.txt"
    if not label_path.exists():
        return frame, None
    objects = read_object_labels(label_path)
    objects = objects.select(objects.labels >= 0)
    truth = Truth(
        boxes=cam_to_lidar_boxes(objects.boxes_cam, calib),
        labels=objects.labels,
        track_ids=np.arange(len(objects)),
        occlusion=objects.occlusion.astype(np.int64),
    )
    return frame, truth
