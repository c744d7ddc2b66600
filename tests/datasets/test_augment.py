"""Augmentation keeps the LiDAR-camera geometry: box corners and points project onto the same pixels."""

import math

import numpy as np
import pytest

from perception.core.boxes import corners_3d, points_in_boxes
from perception.data.augment import (
    GlobalAugment,
    GlobalTransform,
    ImageAugment,
    apply_global,
    apply_image,
    draw_global,
    project,
    resize_crop,
)
from perception.data.detection import DetectionDataConfig, DetectionDataset, collate_detection


def _in_front(frame, truth):
    uv, depth = project(truth.boxes[:, :3], frame.cameras[0])
    return truth.boxes[depth > 1.0]


@pytest.mark.parametrize(
    "t",
    [
        GlobalTransform(0.6, 1.08, (0.4, -0.3, 0.2), False, False),
        GlobalTransform(-0.7, 0.93, (-0.5, 0.2, -0.1), False, True),
        GlobalTransform(0.2, 1.0, (0.0, 0.0, 0.0), True, False),
        GlobalTransform(math.pi / 4, 1.1, (0.3, 0.3, 0.3), True, True),
    ],
)
def test_global_augmentation_keeps_projected_corners(items, t):
    frame, truth = items[0]
    boxes = _in_front(frame, truth)
    before, _ = project(corners_3d(boxes).reshape(-1, 3), frame.cameras[0])
    f2, boxes2 = apply_global(frame, boxes, t)
    after, _ = project(corners_3d(boxes2).reshape(-1, 3), f2.cameras[0])
    # a reflection permutes the corners of a box: compare the corner sets per box
    before, after = before.reshape(-1, 8, 2), after.reshape(-1, 8, 2)
    for b, a in zip(before, after, strict=True):
        d = np.linalg.norm(a[:, None] - b[None], axis=-1).min(axis=1)
        assert d.max() < 1e-6
    # points keep their pixels (in order), and the same points stay inside the same boxes
    p0, d0 = project(frame.points[:, :3].astype(np.float64), frame.cameras[0])
    p1, _ = project(f2.points[:, :3].astype(np.float64), f2.cameras[0])
    ahead = d0 > 1.0  # float32 points: the pixel error grows as the depth goes to 0
    assert ahead.sum() > 50 and np.abs(p1 - p0)[ahead].max() < 1e-2
    pts_in = points_in_boxes(frame.points, boxes)
    pts_in2 = points_in_boxes(f2.points, boxes2)
    assert (pts_in != pts_in2).mean() < 1e-3
    assert np.allclose(boxes2[:, 3:6], boxes[:, 3:6] * t.scale)


def test_augmentation_leaves_inputs_untouched(items):
    frame, truth = items[0]
    pts, l2c = frame.points.copy(), frame.cameras[0].lidar2cam.copy()
    apply_global(frame, truth.boxes, draw_global(GlobalAugment(), np.random.default_rng(0)))
    np.testing.assert_array_equal(frame.points, pts)
    np.testing.assert_array_equal(frame.cameras[0].lidar2cam, l2c)


def test_resize_crop_moves_image_content_with_the_calibration(synthetic):
    frame, truth = synthetic(np.random.default_rng(3), frames=1, width=160, height=120)[0]
    calib = frame.cameras[0]
    target = np.array([[8.0, 0.7, 0.2]])  # a point ahead, slightly left
    uv, _ = project(target, calib)
    u, v = uv[0]
    img = np.zeros((120, 160, 3), np.uint8)
    ui, vi = int(round(u)), int(round(v))
    img[vi - 2 : vi + 3, ui - 2 : ui + 3] = 255  # a 5x5 marker centred on the projection
    for scale, x0, y0, hw in ((1.3, 17, 9, (96, 128)), (0.8, -5, 4, (120, 160)), (2.0, 90, 60, (120, 160))):
        out, c2 = resize_crop(img, calib, scale, x0, y0, hw)
        assert out.shape == (*hw, 3) and (c2.height, c2.width) == hw
        uv2, _ = project(target, c2)
        u2, v2 = uv2[0]
        w = out[..., 0].astype(np.float64)
        ys, xs = np.mgrid[: hw[0], : hw[1]]
        cu, cv = (w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()  # centroid of the resized marker
        assert abs(cu - (u2 + (ui - u) * scale)) < 0.05 and abs(cv - (v2 + (vi - v) * scale)) < 0.05


def test_image_augmentation_random_crop_keeps_projection(synthetic):
    frame, truth = synthetic(np.random.default_rng(4), frames=1, width=160, height=120)[0]
    f2 = apply_image(frame, ImageAugment(scale=(1.1, 1.3), out_hw=(100, 140)), np.random.default_rng(1))
    assert f2.images[0].shape == (100, 140, 3)
    pts = np.array([[6.0, 0.3, 0.1], [12.0, -1.0, 0.5]])
    (uv0, _), (uv1, _) = project(pts, frame.cameras[0]), project(pts, f2.cameras[0])
    s = f2.cameras[0].intrinsics[0, 0] / frame.cameras[0].intrinsics[0, 0]
    assert 1.1 <= s <= 1.3
    np.testing.assert_allclose(np.diff(uv1, axis=0), s * np.diff(uv0, axis=0), rtol=1e-9)


def test_detection_dataset_is_reproducible_and_filters_targets(synthetic):
    items = synthetic(np.random.default_rng(5), frames=4)
    cfg = DetectionDataConfig(min_points=10, image_aug=ImageAugment(out_hw=(40, 56)))
    ds = DetectionDataset([items], cfg, seed=3)
    assert len(ds) == 4
    a, b = ds[2], ds[2]
    np.testing.assert_array_equal(a.frame.points, b.frame.points)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    truth = items[2][1]
    assert len(a.boxes) == int((truth.num_points >= 10).sum())
    ds.set_epoch(1)
    assert not np.array_equal(ds[2].frame.points, a.frame.points)
    from perception.data.detection import frame_classes

    classes = frame_classes(ds)
    assert len(classes) == 4
    np.testing.assert_array_equal(classes[2], np.unique(truth.labels[truth.num_points >= 10]))
    batch = collate_detection([ds[0], ds[1]])
    assert len(batch) == 2 and batch.boxes[0].shape[1] == 7 and batch.frames[0].images[0].shape == (40, 56, 3)


def test_class_balanced_sampling_evens_out_classes():
    from perception.data.detection import class_balanced_indices

    rng = np.random.default_rng(0)
    # 90 frames with pedestrians only, 10 with a cyclist too, none with cars
    items = [np.array([0])] * 90 + [np.array([0, 2])] * 10
    idx = class_balanced_indices(items, rng)
    with_cyclist = np.mean([2 in items[i] for i in idx])
    with_ped = np.mean([0 in items[i] for i in idx])
    assert 0.45 < with_cyclist < 0.65 and with_ped == 1.0  # cyclist frames go from 10 % to about half
    assert set(idx.tolist()) <= set(range(100))
    np.testing.assert_array_equal(idx, class_balanced_indices(items, np.random.default_rng(0)))
