"""KITTI object folders as (Frame, Truth): real KITTI frames, and our own export read back."""

import numpy as np

from perception.core.boxes import corners_3d, wrap_angle
from perception.data.augment import project
from perception.data.kitti_format import read_object_labels
from perception.data.kitti_source import KittiObjectFrames
from simval.io.kitti_export import camera_objects, export_object


def test_real_kitti_boxes_project_onto_their_2d_labels(shared_data):
    root = shared_data / "kitti_object_samples" / "kitti_object_vis"
    src = KittiObjectFrames(root)
    assert len(src) == 3
    for i in range(len(src)):
        frame, truth = src[i]
        assert frame.points.shape[1] == 5 and frame.images[0].shape[2] == 3
        labels = read_object_labels(root / "label_2" / f"{src.ids[i]}.txt")
        keep = labels.labels >= 0
        uv, _ = project(corners_3d(truth.boxes).reshape(-1, 3), frame.cameras[0])
        uv = uv.reshape(-1, 8, 2)
        box2d = np.c_[uv.min(1), uv.max(1)]
        h, w = frame.images[0].shape[:2]
        box2d[:, [0, 2]] = box2d[:, [0, 2]].clip(0, w - 1)
        box2d[:, [1, 3]] = box2d[:, [1, 3]].clip(0, h - 1)
        # KITTI 2D boxes are drawn by annotators: the projected 3D box agrees to a few pixels
        assert np.abs(box2d - labels.bbox2d[keep]).max() < 15
        assert (truth.num_points > 0).all()


def test_export_then_load_gives_the_same_frames(tmp_path, items):
    export_object(items, tmp_path)
    src = KittiObjectFrames(tmp_path)
    for i, (frame, truth) in enumerate(items):
        f2, t2 = src[i]
        np.testing.assert_allclose(f2.cameras[0].lidar2img, frame.cameras[0].lidar2img, atol=1e-6)
        np.testing.assert_array_equal(f2.points[:, :4], frame.points[:, :4])
        np.testing.assert_array_equal(f2.images[0], frame.images[0])
        objs = camera_objects(truth, frame.cameras[0])
        kept = objs.index[objs.labelled]  # DontCare lines (no LiDAR return, out of range) load as no box
        assert len(kept) > 0
        np.testing.assert_allclose(t2.boxes[:, :6], truth.boxes[kept, :6], atol=1e-4)
        assert np.abs(wrap_angle(t2.boxes[:, 6] - truth.boxes[kept, 6])).max() < 1e-4
