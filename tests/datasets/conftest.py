"""Synthetic sensor frames (no simulator) for the format, export and augmentation tests."""

import numpy as np
import pytest

from perception.core.boxes import pose_matrix, transform_boxes
from perception.core.types import CameraCalib, Frame, Truth

# camera optical frame (x right, y down, z forward) from the LiDAR frame (x forward, y left, z up), 0.3 m above
OPTICAL_FROM_LIDAR = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.3], [1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0]])


def make_calib(width: int = 64, height: int = 48) -> CameraCalib:
    f = 0.9 * width
    K = np.array([[f, 0.0, width / 2 + 0.3], [0.0, f * 1.01, height / 2 - 0.2], [0.0, 0.0, 1.0]])
    # a small extrinsic rotation so no matrix is exactly axis-aligned
    R = pose_matrix(0.05, -0.02, 0.0, 0.03)
    return CameraCalib(intrinsics=K, lidar2cam=OPTICAL_FROM_LIDAR @ R, width=width, height=height)


def make_items(rng: np.random.Generator, frames: int = 3, objects: int = 6, width: int = 64, height: int = 48):
    """(Frame, Truth) pairs of a short synthetic sequence: boxes mostly in front of the camera."""
    calib = make_calib(width, height)
    items = []
    ids = np.arange(objects) * 3 + 1
    for i in range(frames):
        ego = pose_matrix(0.5 * i, 0.1 * i, 0.0, 0.05 * i)
        n = objects
        boxes = np.c_[
            rng.uniform(2, 20, n),
            rng.uniform(-6, 6, n),
            rng.uniform(-0.5, 0.8, n),
            rng.uniform(0.4, 4.5, n),
            rng.uniform(0.4, 1.9, n),
            rng.uniform(1.0, 1.9, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
        boxes[0, 6] = np.pi  # a yaw on the wrap boundary
        boxes[1, :2] = [-5.0, 1.0]  # behind the camera: not exported to KITTI
        pts = np.c_[rng.normal(0, 8, (500, 3)), rng.uniform(0, 1, 500), rng.uniform(-0.1, 0, 500)].astype(np.float32)
        truth = Truth(
            boxes=boxes,
            labels=rng.integers(0, 3, n),
            track_ids=ids.copy(),
            boxes_world=transform_boxes(boxes, ego),
            velocities=rng.normal(0, 1, (n, 3)),
            num_points=rng.integers(0, 50, n),
            visible=rng.uniform(0, 1, n),
            occlusion=rng.integers(0, 3, n),
            ego_pose=ego,
            timestamp=0.1 * i,
        )
        box_rng = np.random.default_rng(i)  # pixel boxes of the rig's kind, inside the image (own stream: the rest
        corner = box_rng.uniform(0, [width / 2, height / 2], (n, 2))  # of the sequence stays as it was drawn)
        truth.bbox2d = np.c_[corner, np.minimum(corner + box_rng.uniform(2, 30, (n, 2)), [width - 1, height - 1])]
        img = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        frame = Frame(
            points=pts,
            images=[img],
            cameras=[calib],
            ego_pose=ego,
            timestamp=0.1 * i,
            frame_index=i,
            sequence="synthetic",
        )
        items.append((frame, truth))
    return items


@pytest.fixture
def items():
    return make_items(np.random.default_rng(7))


@pytest.fixture
def synthetic():
    """The generator of synthetic sequences, for tests that need other sizes."""
    return make_items
