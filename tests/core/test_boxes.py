import numpy as np
import pytest

from perception.core.boxes import (
    bev_corners,
    check_boxes,
    corners_3d,
    points_in_boxes,
    pose_matrix,
    transform_boxes,
    wrap_angle,
)
from perception.core.classes import ObjectClass, class_from_name


def test_wrap_angle_interval_is_half_open_at_minus_pi():
    a = np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi + 1e-3, 0.0, 7.0])
    w = wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    assert w[0] == pytest.approx(np.pi)


def test_corners_follow_heading_and_length():
    box = np.array([[1.0, 2.0, 0.5, 4.0, 2.0, 1.0, np.pi / 2]])
    c = bev_corners(box)[0]
    # length along +y after a 90 degree yaw: front-left corner at (1 - 1, 2 + 2)
    np.testing.assert_allclose(c[0], [0.0, 4.0], atol=1e-12)
    c3 = corners_3d(box)[0]
    assert c3[:4, 2].max() == pytest.approx(0.0) and c3[4:, 2].min() == pytest.approx(1.0)


def test_transform_round_trip_and_points_in_boxes():
    rng = np.random.default_rng(0)
    boxes = np.column_stack([rng.uniform(-5, 5, (10, 3)), rng.uniform(0.5, 3, (10, 3)), rng.uniform(-3, 3, 10)])
    T = pose_matrix(3.0, -2.0, 0.5, 0.7)
    back = transform_boxes(transform_boxes(boxes, T), np.linalg.inv(T))
    np.testing.assert_allclose(back[:, :6], boxes[:, :6], atol=1e-12)
    np.testing.assert_allclose(np.cos(back[:, 6] - boxes[:, 6]), 1.0, atol=1e-12)
    # every box contains its own centre and corners; the transformed centres stay inside the transformed boxes
    inside = points_in_boxes(boxes[:, :3], boxes)
    assert inside.diagonal().all()
    moved = transform_boxes(boxes, T)
    assert points_in_boxes(corners_3d(moved)[0], moved[:1]).all()


def test_check_boxes_names_the_bad_row():
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        check_boxes(np.zeros((3, 6)))
    bad = np.ones((3, 7))
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="row 1"):
        check_boxes(bad)
    bad = np.ones((2, 7))
    bad[1, 4] = 0
    with pytest.raises(ValueError, match="row 1 has a non-positive size"):
        check_boxes(bad, "det")


def test_class_names():
    assert class_from_name("Pedestrian") is ObjectClass.PEDESTRIAN
    assert class_from_name(" car ") is ObjectClass.CAR
    with pytest.raises(ValueError, match="'Truck'"):
        class_from_name("Truck")
