"""KITTI export read back through the project's KITTI readers (perception.data.kitti_format)."""

import numpy as np
import pytest

from perception.core.boxes import wrap_angle
from perception.data.kitti_format import (
    cam_to_lidar_boxes,
    lidar_poses,
    read_calib,
    read_object_labels,
    read_oxts,
    read_tracking_labels,
)
from simval.io.kitti_export import camera_objects, export_object, export_tracking


def _assert_boxes_close(a, b, tol=1e-4):
    assert a.shape == b.shape
    np.testing.assert_allclose(a[:, :6], b[:, :6], atol=tol)
    assert np.all(np.abs(wrap_angle(a[:, 6] - b[:, 6])) < tol)


def test_object_export_round_trip(tmp_path, items):
    ids = export_object(items, tmp_path)
    assert ids == ["000000", "000001", "000002"]
    for fid, (frame, truth) in zip(ids, items, strict=True):
        calib = read_calib(tmp_path / "calib" / f"{fid}.txt")
        np.testing.assert_allclose(calib.lidar2img, frame.cameras[0].lidar2img, rtol=1e-9, atol=1e-9)
        labels = read_object_labels(tmp_path / "label_2" / f"{fid}.txt")
        objs = camera_objects(truth, frame.cameras[0])
        assert 0 < len(objs.index) < len(truth)  # the box behind the camera is left out
        assert 1 not in objs.index
        _assert_boxes_close(cam_to_lidar_boxes(labels.boxes_cam, calib), truth.boxes[objs.index])
        np.testing.assert_array_equal(labels.labels, truth.labels[objs.index])
        np.testing.assert_array_equal(labels.occlusion, truth.occlusion[objs.index])
        assert np.all((labels.bbox2d[:, 0] >= 0) & (labels.bbox2d[:, 2] <= frame.cameras[0].width - 1))
        pts = np.fromfile(tmp_path / "velodyne" / f"{fid}.bin", dtype=np.float32).reshape(-1, 4)
        np.testing.assert_array_equal(pts, frame.points[:, :4])
    assert (tmp_path / "ImageSets" / "train.txt").read_text().split() == ids


def test_tracking_export_round_trip(tmp_path, items):
    export_tracking([items, items[:2]], tmp_path)
    for sid, seq in (("0000", items), ("0001", items[:2])):
        calib = read_calib(tmp_path / "calib" / f"{sid}.txt")
        labels = read_tracking_labels(tmp_path / "label_02" / f"{sid}.txt")
        for f, (frame, truth) in enumerate(seq):
            rows = labels.select(labels.frame == f)
            objs = camera_objects(truth, frame.cameras[0])
            np.testing.assert_array_equal(rows.track_id, truth.track_ids[objs.index])
            _assert_boxes_close(cam_to_lidar_boxes(rows.boxes_cam, calib), truth.boxes[objs.index])
        # poses through the OXTS packets, relative to the first frame
        poses = lidar_poses(read_oxts(tmp_path / "oxts" / f"{sid}.txt"), calib)
        ego = np.stack([f.ego_pose for f, _ in seq])
        np.testing.assert_allclose(poses, np.linalg.inv(ego[0]) @ ego, atol=1e-4)


def test_truncation_and_alpha(items):
    frame, truth = items[0]
    calib = frame.cameras[0]
    truth.boxes = np.array([[10.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0], [6.0, 3.4, 0.0, 1.0, 1.0, 1.0, 0.3]])
    objs = camera_objects(truth, calib)
    assert list(objs.index) == [0, 1]
    assert objs.truncation[0] == 0.0 and 0.0 < objs.truncation[1] < 1.0  # the second one leaves the image at the left
    # alpha = ry - atan2(x, z): a box straight ahead facing +x (ry = -pi/2) has alpha ~ -pi/2 as well
    assert abs(wrap_angle(objs.alpha[0] + np.pi / 2)) < 0.1


def test_export_needs_a_camera(tmp_path, items):
    frame, truth = items[0]
    frame.cameras, frame.images = [], []
    with pytest.raises(ValueError, match="needs a camera"):
        export_object([(frame, truth)], tmp_path)
