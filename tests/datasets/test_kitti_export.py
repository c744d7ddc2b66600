"""KITTI export read back through the project's KITTI readers (perception.data.kitti_format)."""

import numpy as np
import pytest

from perception.core.boxes import corners_3d, wrap_angle
from perception.core.types import CameraCalib, Truth
from perception.data.kitti_format import (
    cam_to_lidar_boxes,
    lidar_poses,
    read_calib,
    read_object_labels,
    read_oxts,
    read_tracking_labels,
)
from simval.io.kitti_export import (
    DONTCARE_OBJECT,
    TRUNCATION_LEVELS,
    Box2D,
    KittiExportConfig,
    Unseen,
    camera_objects,
    clip_polygon,
    convex_hull,
    export_object,
    export_tracking,
    polygon_area,
    truncation_level,
)

# camera optical frame (x right, y down, z forward) from the LiDAR frame (x forward, y left, z up), 0.3 m above
OPTICAL_FROM_LIDAR = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.3], [1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0]])


def _assert_boxes_close(a, b, tol=1e-9):
    assert a.shape == b.shape
    np.testing.assert_allclose(a[:, :6], b[:, :6], atol=tol)
    assert np.all(np.abs(wrap_angle(a[:, 6] - b[:, 6])) < tol)


def _camera(width=640, height=480, f=500.0):
    K = np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])
    return CameraCalib(intrinsics=K, lidar2cam=OPTICAL_FROM_LIDAR.copy(), width=width, height=height)


def _truth(boxes, num_points, occlusion=None):
    n = len(boxes)
    return Truth(
        boxes=np.asarray(boxes, dtype=np.float64),
        labels=np.zeros(n, dtype=np.int64),
        track_ids=np.arange(n) + 5,
        num_points=np.asarray(num_points),
        visible=np.ones(n),
        occlusion=np.zeros(n, dtype=np.int64) if occlusion is None else np.asarray(occlusion),
    )


def test_object_export_round_trip(tmp_path, items):
    ids = export_object(items, tmp_path)
    assert ids == ["000000", "000001", "000002"]
    dontcare = 0
    for fid, (frame, truth) in zip(ids, items, strict=True):
        calib = read_calib(tmp_path / "calib" / f"{fid}.txt")
        np.testing.assert_allclose(calib.lidar2img, frame.cameras[0].lidar2img, rtol=1e-9, atol=1e-9)
        labels = read_object_labels(tmp_path / "label_2" / f"{fid}.txt")
        objs = camera_objects(truth, frame.cameras[0])
        assert 0 < len(objs.index) < len(truth)  # the box behind the camera is left out
        assert 1 not in objs.index
        lab = labels.select(~labels.is_dontcare)
        rows = objs.index[objs.labelled]
        np.testing.assert_array_equal(labels.is_dontcare, ~objs.labelled)
        np.testing.assert_array_equal(truth.num_points[rows] > 0, True)
        _assert_boxes_close(cam_to_lidar_boxes(lab.boxes_cam, calib), truth.boxes[rows])
        np.testing.assert_array_equal(lab.labels, truth.labels[rows])
        np.testing.assert_array_equal(lab.occlusion, truth.occlusion[rows])
        np.testing.assert_array_equal(labels.truncation[~labels.is_dontcare], objs.truncation[objs.labelled])
        np.testing.assert_array_equal(labels.bbox2d, objs.bbox2d)  # exact floats
        assert np.all((labels.bbox2d[:, 0] >= 0) & (labels.bbox2d[:, 2] <= frame.cameras[0].width - 1))
        dc = labels.select(labels.is_dontcare)
        dontcare += len(dc)
        for column, value in zip(("truncation", "occlusion", "alpha"), DONTCARE_OBJECT[:3], strict=True):
            np.testing.assert_array_equal(getattr(dc, column), value)
        pts = np.fromfile(tmp_path / "velodyne" / f"{fid}.bin", dtype=np.float32).reshape(-1, 4)
        np.testing.assert_array_equal(pts, frame.points[:, :4])
    assert dontcare > 0  # the synthetic frames have boxes without points in view
    assert (tmp_path / "ImageSets" / "train.txt").read_text().split() == ids


def test_tracking_export_round_trip(tmp_path, items):
    export_tracking([items, items[:2]], tmp_path)
    for sid, seq in (("0000", items), ("0001", items[:2])):
        calib = read_calib(tmp_path / "calib" / f"{sid}.txt")
        labels = read_tracking_labels(tmp_path / "label_02" / f"{sid}.txt")
        for f, (frame, truth) in enumerate(seq):
            rows = labels.select(labels.frame == f)
            objs = camera_objects(truth, frame.cameras[0])
            lab = rows.select(~rows.is_dontcare)
            kept = objs.index[objs.labelled]
            np.testing.assert_array_equal(lab.track_id, truth.track_ids[kept])
            np.testing.assert_array_equal(rows.select(rows.is_dontcare).track_id, -1)
            _assert_boxes_close(cam_to_lidar_boxes(lab.boxes_cam, calib), truth.boxes[kept])
            np.testing.assert_array_equal(lab.truncation, truncation_level(objs.truncation[objs.labelled]))
        # poses through the OXTS packets, relative to the first frame
        poses = lidar_poses(read_oxts(tmp_path / "oxts" / f"{sid}.txt"), calib)
        ego = np.stack([f.ego_pose for f, _ in seq])
        np.testing.assert_allclose(poses, np.linalg.inv(ego[0]) @ ego, atol=1e-4)


def test_object_without_points_becomes_dontcare_or_is_dropped(tmp_path, items):
    frame, _ = items[0]
    calib = _camera()
    frame.cameras = [calib]
    frame.images = [np.zeros((calib.height, calib.width, 3), np.uint8)]
    # straight ahead: seen (12 points), unseen (0 points),
    # out of range (40 points at 60 m)
    boxes = [
        [8.0, 0.0, 0.0, 0.8, 0.6, 1.7, 0.0],
        [12.0, 2.0, 0.0, 0.8, 0.6, 1.7, 0.0],
        [60.0, 0.0, 0, 4.0, 1.8, 1.5, 0],
    ]
    truth = _truth(boxes, [12, 0, 40])  # no pixel boxes (Truth.bbox2d unknown): silhouettes, with a warning
    with pytest.warns(UserWarning, match="3 visible object"):
        export_object([(frame, truth)], tmp_path)
    truth.bbox2d = np.array([[300.0, 200.0, 340.0, 330.0], [np.nan] * 4, [315.0, 230.0, 325.0, 236.0]])
    labels = read_object_labels(tmp_path / "label_2" / "000000.txt")
    assert list(labels.type_name) == ["Pedestrian", "DontCare", "DontCare"]
    # the DontCare lines keep the object's 2-D box and KITTI's placeholders for the rest
    objs = camera_objects(truth, calib, KittiExportConfig(box2d=Box2D.SILHOUETTE))
    np.testing.assert_array_equal(labels.bbox2d, objs.bbox2d)
    with pytest.warns(UserWarning, match="1 visible object"):  # the second has none, though visible: unknown
        np.testing.assert_array_equal(camera_objects(truth, calib).bbox2d[[0, 2]], truth.bbox2d[[0, 2]])
    truth.visible[1] = 0.0  # as the rig has it: no pixel box because no pixel is visible
    text = (tmp_path / "label_2" / "000000.txt").read_text().splitlines()
    assert text[1].split()[:4] == ["DontCare", "-1.0", "-1", "-10.0"]
    assert [float(v) for v in text[1].split()[8:]] == [-1, -1, -1, -1000, -1000, -1000, -10]
    # the tracking layout's placeholders and track id
    export_tracking([[(frame, truth)]], tmp_path / "tracking")
    line = (tmp_path / "tracking" / "label_02" / "0000.txt").read_text().splitlines()[1].split()
    assert line[:6] == ["0", "-1", "DontCare", "-1", "-1", "-10.0"]
    assert [float(v) for v in line[10:]] == [-1000, -1000, -1000, -10, -1, -1, -1]
    # filtered instead, or with a larger range
    dropped = camera_objects(truth, calib, KittiExportConfig(unseen=Unseen.DROP))
    assert list(dropped.index) == [0] and dropped.labelled.all()
    far = camera_objects(truth, calib, KittiExportConfig(max_range=70.0))
    assert list(far.labelled) == [True, False, True]
    assert list(camera_objects(truth, calib, KittiExportConfig(min_points=0)).labelled) == [True, True, False]


def test_truncation_is_the_fraction_of_the_silhouette_outside_the_image():
    calib = _camera()
    f, cx = calib.intrinsics[0, 0], calib.intrinsics[0, 2]
    depth = 10.0
    # a thin board facing the camera (0.01 m deep), centred on the ray through the left image border u = 0
    y_left = cx * depth / f  # LiDAR y (left) of that ray at this depth
    board = [depth, y_left, 0.0, 0.01, 2.0, 1.0, 0.0]
    inside = [depth, 0.0, 0.0, 0.01, 2.0, 1.0, 0.0]
    sil = KittiExportConfig(box2d=Box2D.SILHOUETTE)
    objs = camera_objects(_truth([board, inside], [5, 5]), calib, sil)
    assert list(objs.index) == [0, 1]
    assert abs(objs.truncation[0] - 0.5) < 2e-3 and objs.truncation[1] == 0.0
    # the visible 2-D box starts at the border; its projection would start 50 px (1 m at f / depth) left of it
    assert objs.bbox2d[0, 0] == 0.0 and abs(objs.bbox2d[0, 2] - 50.0) < 0.2
    # moved out to three quarters, then entirely out of the image
    board[1] = y_left + 0.5
    assert abs(camera_objects(_truth([board], [5]), calib, sil).truncation[0] - 0.75) < 2e-3
    board[1] = y_left + 1.5
    assert len(camera_objects(_truth([board], [5]), calib, sil).index) == 0
    # levels of the tracking labels
    levels = truncation_level(np.array([0.0, TRUNCATION_LEVELS[0] - 1e-9, TRUNCATION_LEVELS[0], 0.99]))
    assert list(levels) == [0, 0, 1, 2]


def test_box_cut_at_the_near_plane_and_the_projected_option():
    calib = _camera()
    # a long box beside the robot, from 1 m behind the camera to 5 m ahead, left of the view axis
    box = [2.0, 1.0, 0.0, 6.0, 1.0, 1.5, 0.0]
    vis = camera_objects(_truth([box], [30]), calib, KittiExportConfig(box2d=Box2D.SILHOUETTE))
    proj = camera_objects(_truth([box], [30]), calib, KittiExportConfig(box2d=Box2D.PROJECTED))
    assert vis.truncation[0] > 0.5  # most of its silhouette is beyond the left border
    assert vis.bbox2d[0, 0] == 0.0 and proj.bbox2d[0, 0] == 0.0
    assert np.all(vis.bbox2d[0, 2:] <= [calib.width - 1, calib.height - 1])
    # the projected option is the clipped extent of the 8 corners with their depth clamped at the near plane
    c = corners_3d(np.array([box]))[0] @ calib.lidar2cam[:3, :3].T + calib.lidar2cam[:3, 3]
    uvw = c @ calib.intrinsics.T
    uv = uvw[:, :2] / np.maximum(uvw[:, 2:], 0.1)
    expect = np.clip(np.r_[uv.min(0), uv.max(0)], 0, [calib.width - 1, calib.height - 1] * 2)
    np.testing.assert_allclose(proj.bbox2d[0], expect)
    with pytest.raises(ValueError, match="box2d: expected one of 'visible', 'silhouette', 'projected'"):
        KittiExportConfig(box2d="tight")
    assert KittiExportConfig(unseen="drop").unseen is Unseen.DROP


def test_polygon_helpers():
    square = convex_hull(np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1, 0]]))
    assert len(square) == 4 and polygon_area(square) == 4.0
    assert polygon_area(clip_polygon(square, 1.0, -5.0, 5.0, 1.5)) == pytest.approx(1.5)
    assert len(clip_polygon(square, 3.0, 0.0, 4.0, 1.0)) == 0


def test_truncation_and_alpha(items):
    frame, truth = items[0]
    calib = frame.cameras[0]
    truth.boxes = np.array([[10.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0], [6.0, 3.4, 0.0, 1.0, 1.0, 1.0, 0.3]])
    truth.num_points = np.array([3, 3])
    truth.occlusion = np.array([0, 1])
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


def test_truth_without_point_counts_is_refused(items):
    frame, truth = items[0]
    truth.num_points = np.zeros(2, dtype=np.int64)
    with pytest.raises(ValueError, match="Truth.num_points: has 2 entries for 6 boxes"):
        camera_objects(truth, frame.cameras[0])
