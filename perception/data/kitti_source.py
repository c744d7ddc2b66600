"""KITTI object folders as a frame source for ``perception.data.detection.DetectionDataset``.

Frames come from ``perception.data.kitti.load_kitti_object``; the Truth is completed with what training needs
(LiDAR hits per box, world boxes = ego boxes, visibility 1: KITTI labels cover the camera's view).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.core.boxes import points_in_boxes
from perception.core.types import Frame, Truth
from perception.data.kitti import load_kitti_object


class KittiObjectFrames:
    """``root`` holds ``velodyne/``, ``image_2/``, ``calib/``, ``label_2/``; ``ids`` defaults to every velodyne file."""

    def __init__(self, root: Path | str, ids: list[str] | None = None):
        self.root = Path(root)
        if not (self.root / "velodyne").is_dir():
            raise FileNotFoundError(f"{self.root}: no velodyne/ folder (not a KITTI object layout)")
        self.ids = ids if ids is not None else sorted(p.stem for p in (self.root / "velodyne").glob("*.bin"))

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, i: int) -> tuple[Frame, Truth]:
        fid = self.ids[i]
        frame, truth = load_kitti_object(self.root, fid)
        if truth is None:
            raise ValueError(f"{self.root / 'label_2' / (fid + '.txt')}: missing (labels are needed for training)")
        n = len(truth.boxes)
        truth.boxes_world = truth.boxes.copy()
        truth.velocities = np.zeros((n, 3))
        truth.num_points = points_in_boxes(frame.points, truth.boxes).sum(0).astype(np.int64)
        truth.visible = np.ones(n)
        truth.occlusion = np.clip(truth.occlusion, 0, 2)
        return frame, truth
