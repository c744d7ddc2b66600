"""The KITTI devkit's detection AP (OpenPCDet ``kitti_object_eval_python``): the vectorised matching against the
per-frame loop of ``compute_statistics_jit``, crafted cases of its rules, and the 404-frame reference case."""

import json

import numpy as np
import pytest

from simval.metrics.detection import (
    NUM_SAMPLE_POINTS,
    devkit_pr_curve,
    kitti_thresholds,
    reference_devkit_counts,
)


def _reference_curve(frames, min_overlap):
    """The devkit's eval_class for one class / difficulty / overlap from per-frame (overlaps, gt_ign, det_ign, s)."""
    tp_scores = []
    for ov, gi, di, s in frames:
        tp_scores += reference_devkit_counts(ov, gi, di, s, min_overlap)[3]
    num_gt = sum(int((~gi).sum()) for _, gi, _, _ in frames)
    thr = kitti_thresholds(np.array(tp_scores), num_gt) if num_gt else np.zeros(0)
    prec, rec = np.zeros(NUM_SAMPLE_POINTS), np.zeros(NUM_SAMPLE_POINTS)
    for t, th in enumerate(thr):
        tp = fp = fn = 0
        for ov, gi, di, s in frames:
            a, b, c, _ = reference_devkit_counts(ov, gi, di, s, min_overlap, thresh=th, compute_fp=True)
            tp, fp, fn = tp + a, fp + b, fn + c
        prec[t] = tp / max(tp + fp, 1)
        rec[t] = tp / max(tp + fn, 1)
    return np.maximum.accumulate(prec[::-1])[::-1], np.maximum.accumulate(rec[::-1])[::-1], thr


def _flatten(frames, min_overlap):
    gf, gi, s, di, pg, pd, po = [], [], [], [], [], [], []
    g0 = d0 = 0
    for f, (ov, gign, dign, sc) in enumerate(frames):
        j, i = np.nonzero(ov > min_overlap)
        pg.append(i + g0)
        pd.append(j + d0)
        po.append(ov[j, i])
        gf.append(np.full(len(gign), f))
        gi.append(gign)
        s.append(sc)
        di.append(dign)
        g0, d0 = g0 + len(gign), d0 + len(sc)
    c = np.concatenate
    return c(gf), c(gi), c(s), c(di), c(pg), c(pd), c(po)


@pytest.mark.parametrize("seed", range(6))
def test_devkit_pr_curve_equals_the_per_frame_loop(seed):
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(40):
        G, D = rng.integers(0, 7), rng.integers(0, 9)
        ov = np.round(rng.uniform(0, 1, (D, G)) * rng.uniform(0, 1, (D, G)) ** 0.3, 1)  # ties on purpose
        frames.append((ov, rng.uniform(size=G) < 0.25, rng.uniform(size=D) < 0.2, np.round(rng.uniform(size=D), 2)))
    prec, rec, thr = _reference_curve(frames, 0.5)
    c = devkit_pr_curve(*_flatten(frames, 0.5))
    assert len(thr) > 5
    np.testing.assert_array_equal(c.thresholds, thr)
    np.testing.assert_allclose(c.precision, prec, atol=1e-12)
    np.testing.assert_allclose(c.recall, rec, atol=1e-12)


def test_devkit_rules_crafted():
    # one frame: an ignored truth box listed first absorbs the detection that a later scored box also overlaps
    ov = np.array([[0.8, 0.9]])  # (D, G)
    c = devkit_pr_curve(*_flatten([(ov, np.array([True, False]), np.array([False]), np.array([0.9]))], 0.5))
    assert c.num_gt == 1 and c.ap40 == 0.0 and len(c.thresholds) == 0
    # the same with the scored box first: a TP, AP 1 (one threshold at recall 1 stands for every sample point <= 1)
    c = devkit_pr_curve(*_flatten([(ov[:, ::-1], np.array([False, True]), np.array([False]), np.array([0.9]))], 0.5))
    assert c.ap11 == pytest.approx(1 / 11) and c.precision[0] == 1.0
    # an ignored (too small) detection matched to scored truth: neither TP nor FN nor FP
    c = devkit_pr_curve(*_flatten([(np.array([[0.9]]), np.array([False]), np.array([True]), np.array([0.9]))], 0.5))
    assert c.num_gt == 1 and c.num_det == 0 and len(c.thresholds) == 0


def test_kitti_devkit_reference_case(shared_data):
    """404 KITTI frames with noisy detections: every figure of OpenPCDet's evaluation to 0.01 AP."""
    from simval.commands.score import score_detection

    root = shared_data / "kitti_detection_devkit"
    expected = json.loads((root / "expected_openpcdet_eval.json").read_text())
    seen = 0
    for setting in ("strict", "loose"):
        r = score_detection(root / "label_2", root / "pred", loose=setting == "loose")
        assert r.rules.startswith("KITTI devkit") and r.levels[0].startswith("easy: 2-D height > 40 px")
        car = r.iou["Car"]["3d"]
        assert (car["easy"].num_gt, car["moderate"].num_gt, car["hard"].num_gt) == (327, 826, 994)
        for cls, modes in r.iou.items():
            for mode, diffs in modes.items():
                for diff, curve in diffs.items():
                    exp = expected[f"{setting}/{cls}/{mode}/{diff}"]
                    assert 100 * curve.ap11 == pytest.approx(exp["ap11"], abs=0.01), (setting, cls, mode, diff)
                    assert 100 * curve.ap40 == pytest.approx(exp["ap40"], abs=0.01), (setting, cls, mode, diff)
                    seen += 1
    assert seen == len(expected) == 36
