import numpy as np
import pytest
import torch

from perception.core.iou import giou_pairs, iou_3d, pairwise_giou_3d, pairwise_giou_bev
from perception.tracking.association import gain_matrix, gain_matrix_full, greedy, hungarian, match
from perception.tracking.config import Affinity, Matching
from perception.tracking.nms import nms_keep, reference_nms_keep
from perception.tracking.reference import reference_affinity, reference_match

SIZES = np.array([[0.8, 0.6, 1.7], [4.5, 1.8, 1.5], [1.8, 0.6, 1.7]])  # per class (l, w, h), metres


def scene(rng, n, spread=8.0):
    """Boxes of random classes, clustered so that many pairs overlap, touch or are near."""
    labels = rng.integers(0, 3, n)
    b = np.zeros((n, 7))
    b[:, :2] = rng.uniform(-spread, spread, (n, 2))
    b[:, 2] = rng.uniform(-0.3, 0.3, n)
    b[:, 3:6] = SIZES[labels] * rng.uniform(0.7, 1.3, (n, 3))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return torch.as_tensor(b), torch.as_tensor(labels)


def jitter(rng, boxes, scale):
    out = boxes.clone()
    out[:, :3] += torch.as_tensor(rng.normal(0, scale, (len(boxes), 3)))
    out[:, 6] += torch.as_tensor(rng.normal(0, 0.2, len(boxes)))
    return out


@pytest.mark.parametrize(
    "affinities, thresholds",
    [
        ((Affinity.DIOU_3D,) * 3, (-0.2, -0.2, -0.2)),
        ((Affinity.DIOU_3D,) * 3, (-0.6, 0.1, -0.9)),
        ((Affinity.DIOU_3D,) * 3, (-1.0, -1.5, -0.05)),
        ((Affinity.GIOU_3D,) * 3, (-0.5, -0.5, -0.5)),
        ((Affinity.GIOU_BEV, Affinity.GIOU_3D, Affinity.GIOU_BEV), (-0.8, -0.3, -0.95)),
        ((Affinity.IOU_BEV, Affinity.IOU_3D, Affinity.IOU_BEV), (0.0, 0.1, 0.01)),
        ((Affinity.CENTRE_DISTANCE, Affinity.DIOU_3D, Affinity.GIOU_3D), (-2.0, -0.2, -0.5)),
    ],
)
def test_sparse_gain_equals_full_matrix(affinities, thresholds):
    rng = np.random.default_rng(0)
    thr = torch.tensor(thresholds, dtype=torch.float64)
    for spread, n, m in [(8.0, 40, 35), (3.0, 25, 30), (30.0, 60, 50)]:
        trk, trk_labels = scene(rng, m, spread)
        det = jitter(rng, trk, 0.6)
        det_labels = trk_labels.clone()
        extra, extra_labels = scene(rng, n - m if n > m else 0, spread)
        det, det_labels = torch.cat([det, extra]), torch.cat([det_labels, extra_labels])
        fast = gain_matrix(det, det_labels, trk, trk_labels, affinities, thr[det_labels])
        full = gain_matrix_full(det, det_labels, trk, trk_labels, affinities, thr[det_labels])
        assert (full > 0).sum() > 10  # the case exercises real matches
        torch.testing.assert_close(fast, full, atol=1e-9, rtol=0)
        # never a positive gain across classes
        assert not (fast[det_labels[:, None] != trk_labels[None, :]] > 0).any()


def test_giou_bound_is_tight_enough_to_matter():
    # two disjoint cars side by side: GIoU well above -0.5 although they do not overlap; the fast path must keep it
    a = torch.tensor([[0.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.0]], dtype=torch.float64)
    b = torch.tensor([[0.0, 2.2, 0.0, 4.5, 1.8, 1.5, 0.0]], dtype=torch.float64)
    lab = torch.tensor([1])
    thr = torch.tensor([-0.5, -0.5, -0.5], dtype=torch.float64)
    g = gain_matrix(a, lab, b, lab, (Affinity.GIOU_3D,) * 3, thr[lab])
    assert g.item() > 0.3
    torch.testing.assert_close(g, gain_matrix_full(a, lab, b, lab, (Affinity.GIOU_3D,) * 3, thr[lab]))


def test_diou_distance_bound_keeps_every_passing_pair():
    # a car against copies of itself moved out along many directions and turned: disjoint pairs that still pass
    # (side by side, DIoU about -0.13) and pairs just beyond the reach of the bound; sparse == full at every threshold
    rng = np.random.default_rng(3)
    car = torch.tensor([[0.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.3]], dtype=torch.float64)
    angle = rng.uniform(-np.pi, np.pi, 400)
    radius = rng.uniform(0.0, 14.0, 400)
    trk = car.repeat(400, 1)
    trk[:, 0] = torch.as_tensor(radius * np.cos(angle))
    trk[:, 1] = torch.as_tensor(radius * np.sin(angle))
    trk[:, 2] = torch.as_tensor(rng.normal(0.0, 0.5, 400))
    trk[:, 3:6] *= torch.as_tensor(rng.uniform(0.6, 1.4, (400, 3)))
    trk[:, 6] = torch.as_tensor(rng.uniform(-np.pi, np.pi, 400))
    lab = torch.ones(1, dtype=torch.long)
    trk_lab = torch.ones(400, dtype=torch.long)
    for t in (-0.95, -0.5, -0.2, -0.05, 0.0, 0.3):
        thr = torch.tensor([t], dtype=torch.float64)
        fast = gain_matrix(car, lab, trk, trk_lab, (Affinity.DIOU_3D,) * 3, thr)
        full = gain_matrix_full(car, lab, trk, trk_lab, (Affinity.DIOU_3D,) * 3, thr)
        torch.testing.assert_close(fast, full, atol=1e-9, rtol=0)
        if t == -0.2:
            disjoint = iou_3d(car, trk)[0] == 0
            assert (fast[0, disjoint] > 0).sum() > 5  # the distance term alone lets them pass


def test_giou_pairs_equal_pairwise_diagonal():
    rng = np.random.default_rng(3)
    a, _ = scene(rng, 50, 3.0)
    b = jitter(rng, a, 1.0)
    torch.testing.assert_close(giou_pairs(a, b, "bev"), pairwise_giou_bev(a, b).diagonal(), atol=1e-12, rtol=0)
    torch.testing.assert_close(giou_pairs(a, b, "3d"), pairwise_giou_3d(a, b).diagonal(), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="mode"):
        giou_pairs(a, b, "2d")
    with pytest.raises(ValueError, match="equal shapes"):
        giou_pairs(a, b[:3])


@pytest.mark.parametrize("metric", list(Affinity))
def test_fast_affinity_equals_per_pair_reference(metric):
    rng = np.random.default_rng(4)
    trk, labels = scene(rng, 12, 3.0)
    det = jitter(rng, trk, 0.5)
    labels[:] = 1
    thr = torch.full((3,), -10.0 if metric not in (Affinity.IOU_BEV, Affinity.IOU_3D) else 0.0, dtype=torch.float64)
    gain = gain_matrix(det, labels, trk, labels, (metric,) * 3, thr[labels]).numpy()
    for i in range(12):
        for j in range(12):
            expected = max(reference_affinity(det[i].numpy(), trk[j].numpy(), metric) - thr[0].item(), 0.0)
            assert gain[i, j] == pytest.approx(expected, abs=1e-9)


def test_greedy_and_hungarian_equal_reference_matchers():
    rng = np.random.default_rng(5)
    for _ in range(30):
        n, m = rng.integers(0, 25, 2)
        g = rng.uniform(-1, 1, (n, m)).clip(0)  # about half the pairs invalid
        got_g = list(zip(*[t.tolist() for t in greedy(g)], strict=True))
        assert sorted(got_g) == sorted(reference_match(g, Matching.GREEDY))
        got_h = list(zip(*[t.tolist() for t in hungarian(g)], strict=True))
        assert sorted(got_h) == sorted(reference_match(g, Matching.HUNGARIAN))


def test_hungarian_maximises_total_margin_not_raw_affinity():
    # raw-affinity assignment would take the diagonal and then drop (1, 1); the thresholded gain matches both rows
    gain = np.array([[0.9, 0.1], [0.1, 0.0]])
    d, t = hungarian(gain)
    assert list(zip(d.tolist(), t.tolist(), strict=True)) == [(0, 0)]
    gain = np.array([[0.9, 0.5], [0.5, 0.0]])
    d, t = hungarian(gain)
    assert list(zip(d.tolist(), t.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_mixed_matchers_split_by_class():
    rng = np.random.default_rng(6)
    trk, labels = scene(rng, 40, 6.0)
    det = jitter(rng, trk, 0.5)
    thr = torch.tensor([-0.5, -0.5, -0.5], dtype=torch.float64)
    g = gain_matrix(det, labels, trk, labels, (Affinity.GIOU_BEV,) * 3, thr[labels]).numpy()
    matchings = (Matching.GREEDY, Matching.HUNGARIAN, Matching.GREEDY)
    d, t = match(g, labels.numpy(), matchings)
    expected = []
    for c in range(3):
        rows = cols = np.flatnonzero(labels.numpy() == c)
        expected += [(rows[a], cols[b]) for a, b in reference_match(g[np.ix_(rows, cols)], matchings[c])]
    assert sorted(zip(d.tolist(), t.tolist(), strict=True)) == sorted((int(a), int(b)) for a, b in expected)


def test_nms_equals_sequential_reference():
    rng = np.random.default_rng(7)
    for _ in range(10):
        boxes, labels = scene(rng, 40, 4.0)
        boxes = torch.cat([boxes, jitter(rng, boxes, 0.3)])
        labels = torch.cat([labels, labels])
        scores = torch.as_tensor(rng.uniform(0, 1, len(boxes)))
        thr = [0.25, 0.1, None]
        thr_t = torch.tensor([0.25, 0.1, float("nan")], dtype=torch.float64)
        keep = nms_keep(boxes, scores, labels, thr_t).numpy()
        ref = reference_nms_keep(boxes.numpy(), scores.numpy(), labels.numpy(), thr)
        np.testing.assert_array_equal(keep, ref)
        assert not keep.all()
        assert keep[labels.numpy() == 2].all()  # NMS off for that class
