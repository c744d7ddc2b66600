import numpy as np

from perception.core.iou import reference_iou
from simval.metrics.overlap import (
    box_iou_2d,
    may_reach_iou,
    nearby_same_frame_pairs,
    pair_iou,
    pair_iou_bev_3d,
    reference_same_frame_pairs,
    same_frame_pairs,
)


def random_boxes(rng, n, spread=4.0):
    b = np.zeros((n, 7))
    b[:, :2] = rng.uniform(-spread, spread, (n, 2))
    b[:, 2] = rng.uniform(0, 1, n)
    b[:, 3:6] = rng.uniform(0.4, 4.5, (n, 3))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return b


def test_same_frame_pairs_equals_double_loop():
    rng = np.random.default_rng(0)
    fa, fb = rng.integers(0, 12, 60), rng.integers(3, 15, 45)
    ia, ib = same_frame_pairs(fa, fb)
    ra, rb = reference_same_frame_pairs(fa, fb)
    assert sorted(zip(ia.tolist(), ib.tolist(), strict=True)) == sorted(zip(ra.tolist(), rb.tolist(), strict=True))
    assert len(same_frame_pairs(fa, np.zeros(0, int))[0]) == 0


def test_pair_ious_match_the_clipping_reference():
    rng = np.random.default_rng(1)
    a, b = random_boxes(rng, 2000), random_boxes(rng, 2000)
    bev, iou3 = pair_iou_bev_3d(a, b)
    ref_bev = np.array([reference_iou(x, y, "bev") for x, y in zip(a, b, strict=True)])
    ref_3d = np.array([reference_iou(x, y, "3d") for x, y in zip(a, b, strict=True)])
    np.testing.assert_allclose(bev, ref_bev, atol=1e-9)
    np.testing.assert_allclose(iou3, ref_3d, atol=1e-9)
    np.testing.assert_allclose(pair_iou(a, b, "3d"), ref_3d, atol=1e-9)
    assert (ref_bev > 0).sum() > 200  # the sample has real overlaps
    same, same3 = pair_iou_bev_3d(a, a)
    np.testing.assert_allclose(same, 1.0, atol=1e-12)
    np.testing.assert_allclose(same3, 1.0, atol=1e-12)


def test_may_reach_iou_never_drops_a_pair_that_reaches_it():
    rng = np.random.default_rng(2)
    a, b = random_boxes(rng, 5000, 2.0), random_boxes(rng, 5000, 2.0)
    idx = np.arange(5000)
    bev, iou3 = pair_iou_bev_3d(a, b)
    for t in (0.1, 0.25, 0.5, 0.7):
        keep = may_reach_iou(a, b, idx, idx, t)
        assert not np.any(~keep & ((bev >= t) | (iou3 >= t)))
        assert keep.sum() < len(a)  # and it prunes


def test_box_iou_2d():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10]])
    np.testing.assert_allclose(box_iou_2d(a, b), [[50 / 150, 0.0, 1.0]])


def test_nearby_pairs_equal_filtered_same_frame_pairs():
    rng = np.random.default_rng(4)
    fa, fb = rng.integers(0, 8, 400), rng.integers(0, 8, 300)
    xa, xb = rng.uniform(-20, 20, (400, 2)), rng.uniform(-20, 20, (300, 2))
    for radius in (0.5, 3.0, 50.0):
        ia, ib = nearby_same_frame_pairs(fa, xa, fb, xb, radius)
        ra, rb = same_frame_pairs(fa, fb)
        keep = np.hypot(*(xa[ra] - xb[rb]).T) < radius
        assert sorted(zip(ia.tolist(), ib.tolist(), strict=True)) == sorted(
            zip(ra[keep].tolist(), rb[keep].tolist(), strict=True)
        )
