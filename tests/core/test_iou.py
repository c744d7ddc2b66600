import numpy as np
import pytest
import torch
from shapely.geometry import Polygon

from perception.core.boxes import bev_corners
from perception.core.iou import (
    bev_iou,
    iou_3d,
    iou_pairs,
    pairwise_diou_3d,
    pairwise_giou_3d,
    pairwise_giou_bev,
    reference_iou,
)


def random_boxes(rng, n):
    b = np.zeros((n, 7))
    b[:, :2] = rng.uniform(-2, 2, (n, 2))
    b[:, 2] = rng.uniform(-0.5, 0.5, n)
    b[:, 3:6] = rng.uniform(0.3, 3.0, (n, 3))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return b


def shapely_bev(a, b):
    pa, pb = Polygon(bev_corners(a[None])[0]), Polygon(bev_corners(b[None])[0])
    union = pa.union(pb)
    inter = pa.intersection(pb).area
    return inter, union.area, union.convex_hull.area


def test_bev_and_3d_iou_match_polygon_library_on_random_pairs():
    rng = np.random.default_rng(0)
    a, b = random_boxes(rng, 70), random_boxes(rng, 70)  # 4,900 pairs
    bev = bev_iou(a, b).numpy()
    d3 = iou_3d(a, b).numpy()
    giou = pairwise_giou_bev(a, b).numpy()
    for i in range(len(a)):
        for j in range(len(b)):
            inter, union, hull = shapely_bev(a[i], b[j])
            assert bev[i, j] == pytest.approx(inter / union, abs=1e-6)
            assert giou[i, j] == pytest.approx(inter / union - (hull - union) / hull, abs=1e-6)
            lo = max(a[i, 2] - a[i, 5] / 2, b[j, 2] - b[j, 5] / 2)
            hi = min(a[i, 2] + a[i, 5] / 2, b[j, 2] + b[j, 5] / 2)
            inter3 = inter * max(hi - lo, 0)
            union3 = np.prod(a[i, 3:6]) + np.prod(b[j, 3:6]) - inter3
            assert d3[i, j] == pytest.approx(inter3 / union3, abs=1e-6)


def test_fast_path_equals_clipping_reference():
    rng = np.random.default_rng(1)
    a, b = random_boxes(rng, 30), random_boxes(rng, 30)
    fast = bev_iou(a, b).numpy()
    fast3 = iou_3d(a, b).numpy()
    for i in range(30):
        for j in range(30):
            assert fast[i, j] == pytest.approx(reference_iou(a[i], b[j], "bev"), abs=1e-9)
            assert fast3[i, j] == pytest.approx(reference_iou(a[i], b[j], "3d"), abs=1e-9)
    pairs = iou_pairs(a, b, "3d").numpy()
    np.testing.assert_allclose(pairs, np.diag(fast3), atol=1e-12)


def test_identical_and_degenerate_configurations():
    rng = np.random.default_rng(2)
    a = random_boxes(rng, 20)
    np.testing.assert_allclose(bev_iou(a, a).diagonal().numpy(), 1.0, atol=1e-12)
    np.testing.assert_allclose(iou_3d(a, a).diagonal().numpy(), 1.0, atol=1e-12)
    np.testing.assert_allclose(pairwise_giou_bev(a, a).diagonal().numpy(), 1.0, atol=1e-12)
    np.testing.assert_allclose(pairwise_giou_3d(a, a).diagonal().numpy(), 1.0, atol=1e-12)
    np.testing.assert_allclose(pairwise_diou_3d(a, a).diagonal().numpy(), 1.0, atol=1e-12)
    # shared edges, touching boxes, a box rotated by 90 degrees onto itself (square)
    c = np.array([[0, 0, 0, 2, 2, 1, 0], [1, 0, 0, 2, 2, 1, 0], [2, 0, 0, 2, 2, 1, 0], [0, 0, 0, 2, 2, 1, np.pi / 2]])
    iou = bev_iou(c, c).numpy()
    assert iou[0, 1] == pytest.approx(1 / 3)
    assert iou[0, 2] == pytest.approx(0.0, abs=1e-12)
    assert iou[0, 3] == pytest.approx(1.0)
    # separated boxes: GIoU negative, 3D IoU zero when only z differs
    far = np.array([[0, 0, 0, 1, 1, 1, 0], [3, 0, 0, 1, 1, 1, 0], [0, 0, 5, 1, 1, 1, 0]])
    assert pairwise_giou_bev(far, far)[0, 1] == pytest.approx(0 - (4 - 2) / 4)
    assert iou_3d(far, far)[0, 2] == 0.0
    assert bev_iou(far, far)[0, 2] == pytest.approx(1.0)


def test_diou_uses_vertical_centre_distance():
    a = np.array([[0, 0, 0, 2, 2, 2, 0.0]])
    b = np.array([[0, 0, 1, 2, 2, 2, 0.0]])  # same BEV footprint, shifted up 1 m
    d = pairwise_diou_3d(a, b).item()
    iou = 1 / 3  # overlap 1 m of 2 m heights: 4 / (8 + 8 - 4)
    diag2 = 2**2 + 2**2 + 3**2
    assert d == pytest.approx(iou - 1 / diag2)


def test_empty_inputs_and_devices():
    a = np.zeros((0, 7))
    b = np.array([[0, 0, 0, 1, 1, 1, 0.0]])
    assert bev_iou(a, b).shape == (0, 1)
    assert pairwise_giou_bev(b, a).shape == (1, 0)
    t = torch.tensor(b, dtype=torch.float32)
    assert bev_iou(t, t).dtype == torch.float32
    with pytest.raises(ValueError, match="mode"):
        iou_pairs(b, b, mode="2d")
