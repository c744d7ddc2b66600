"""Detection AP on crafted cases with hand-computed answers, and the vectorised matching against its reference."""

import numpy as np
import pytest

from perception.core.classes import ObjectClass
from perception.core.types import Detections, Truth
from simval.metrics.detection import (
    LOOSE_IOU,
    DetectionSet,
    RangeFilter,
    centre_ap,
    evaluate_detection,
    kitti_thresholds,
    match_detections,
    pr_curve,
    reference_match,
)

SIZES = {
    ObjectClass.PEDESTRIAN: (0.8, 0.6, 1.7),
    ObjectClass.CAR: (4.2, 1.8, 1.5),
    ObjectClass.CYCLIST: (1.8, 0.6, 1.7),
}


def random_scene(rng, n_frames=40, per_frame=6):
    truths, dets = [], []
    for _ in range(n_frames):
        labels = rng.integers(0, 3, per_frame)
        boxes = np.zeros((per_frame, 7))
        boxes[:, 0] = rng.uniform(0, 14, per_frame)
        boxes[:, 1] = rng.uniform(-9, 9, per_frame)
        boxes[:, 2] = 0.8
        boxes[:, 3:6] = [SIZES[ObjectClass(c)] for c in labels]
        boxes[:, 6] = rng.uniform(-np.pi, np.pi, per_frame)
        pts = rng.integers(0, 200, per_frame)
        truths.append(
            Truth(
                boxes=boxes,
                labels=labels,
                num_points=pts,
                occlusion=rng.integers(0, 3, per_frame),
                visible=np.ones(per_frame),
            )
        )
        d = boxes + np.c_[rng.normal(0, 0.2, (per_frame, 2)), np.zeros((per_frame, 4)), rng.normal(0, 0.1, per_frame)]
        extra = boxes[: per_frame // 2] + [1.0, 0.5, 0, 0, 0, 0, 0.3]
        dets.append(
            Detections(
                boxes=np.r_[d, extra],
                scores=rng.random(per_frame + per_frame // 2),
                labels=np.r_[labels, labels[: per_frame // 2]],
            )
        )
    return truths, dets


def perfect(n=12):
    boxes = np.array([[5.0 + 3 * i, 0.0, 0.8, 4.2, 1.8, 1.5, 0.1 * i] for i in range(n)])
    truth = Truth(
        boxes=boxes,
        labels=np.full(n, int(ObjectClass.CAR)),
        num_points=np.full(n, 100),
        occlusion=np.zeros(n, int),
        visible=np.ones(n),
    )
    return truth, boxes


def test_perfect_detections_give_ap_one_whatever_the_scores():
    truth, boxes = perfect()
    rng = np.random.default_rng(0)
    for scores in (np.linspace(1, 0.1, 12), rng.permutation(12) / 12.0):
        det = Detections(boxes=boxes.copy(), scores=scores, labels=truth.labels.copy())
        r = evaluate_detection(DetectionSet.from_frames([truth], [det]), classes=(ObjectClass.CAR,))
        for mode in ("bev", "3d"):
            for diff in ("easy", "moderate", "hard"):
                assert r.ap("Car", mode, diff, "ap40") == pytest.approx(1.0)
                assert r.ap("Car", mode, diff, "ap11") == pytest.approx(1.0)
        assert [a.ap for a in r.centre["Car"]] == pytest.approx([1.0] * 4)


def test_known_precision_recall_steps():
    # 4 truth; detections by score: TP, FP, TP, FP, TP -> best precision 1 up to recall 1/4, 2/3 up to 1/2, 3/5 to 3/4
    c = pr_curve(np.array([0.9, 0.8, 0.7, 0.6, 0.5]), np.array([1, 0, 1, 0, 1], bool), np.zeros(5, bool), 4)
    expected = np.r_[np.ones(11), np.full(10, 2 / 3), np.full(10, 0.6), np.zeros(10)]
    np.testing.assert_allclose(c.precision, expected)
    assert c.ap40 == pytest.approx((10 + 10 * 2 / 3 + 10 * 0.6) / 40)
    assert c.ap11 == pytest.approx((3 + 3 * 2 / 3 + 2 * 0.6) / 11)
    # ignored detections do not count
    c2 = pr_curve(
        np.array([0.9, 0.85, 0.8, 0.7, 0.6, 0.5]),
        np.array([1, 0, 0, 1, 0, 1], bool),
        np.array([0, 1, 0, 0, 0, 0], bool),
        4,
    )
    np.testing.assert_allclose(c2.precision, expected)


def test_ties_in_scores_form_one_operating_point():
    # two detections with the same score, one TP one FP: precision 1/2 at recall 1/2 (not 1 at 1/2)
    c = pr_curve(np.array([0.5, 0.5]), np.array([0, 1], bool), np.zeros(2, bool), 2)
    assert c.precision[0] == pytest.approx(0.5) and c.precision[20] == pytest.approx(0.5) and c.precision[21] == 0


def test_devkit_sampling_quirk():
    # the devkit's threshold picking with 40 objects: one point per true positive, the last sample unreached
    c = pr_curve(np.linspace(1, 0.1, 40), np.ones(40, bool), np.zeros(40, bool), 40, sampling="devkit")
    assert c.ap40 == pytest.approx(39 / 40)
    assert len(kitti_thresholds(np.linspace(1, 0.1, 4000), 4000)) == 41
    big = pr_curve(np.linspace(1, 0.1, 4000), np.ones(4000, bool), np.zeros(4000, bool), 4000, sampling="devkit")
    assert big.ap40 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="sampling must be"):
        pr_curve(np.ones(1), np.ones(1, bool), np.zeros(1, bool), 1, sampling="coco")


@pytest.mark.parametrize("metric, threshold", [("3d", 0.5), ("bev", 0.7), ("centre", 1.0)])
def test_vectorised_matching_equals_reference(metric, threshold):
    rng = np.random.default_rng(3)
    truths, dets = random_scene(rng)
    data = DetectionSet.from_frames(truths, dets)
    ign = rng.random(len(data.gt_boxes)) < 0.25
    dign = rng.random(len(data.det_boxes)) < 0.1
    scores = np.round(data.det_scores, 1)  # many ties
    args = (data.gt_frame, data.gt_boxes, ign, data.det_frame, data.det_boxes, scores, threshold, metric, dign)
    tp, ignored = match_detections(*args)
    rtp, rignored = reference_match(*args)
    np.testing.assert_array_equal(tp, rtp)
    np.testing.assert_array_equal(ignored, rignored)
    assert tp.sum() > 20 and ignored.sum() > 5


def test_greedy_matching_prefers_higher_score():
    gt = np.array([[0, 0, 0, 4, 2, 1.5, 0.0]])
    dets = np.array([[0.3, 0, 0, 4, 2, 1.5, 0.0], [0.0, 0, 0, 4, 2, 1.5, 0.0]])  # the better box has the lower score
    tp, ignored = match_detections([0], gt, [False], [0, 0], dets, np.array([0.9, 0.1]), 0.5, "bev")
    assert tp.tolist() == [True, False] and not ignored.any()


def test_ignored_truth_and_difficulty():
    truth, boxes = perfect(3)
    truth.num_points = np.array([100, 30, 2])  # easy / moderate / below hard
    det = Detections(boxes=boxes.copy(), scores=np.array([0.9, 0.8, 0.7]), labels=truth.labels.copy())
    r = evaluate_detection(DetectionSet.from_frames([truth], [det]), classes=(ObjectClass.CAR,))
    for diff, n_gt in (("easy", 1), ("moderate", 2), ("hard", 2)):
        c = r.iou["Car"]["3d"][diff]
        assert c.num_gt == n_gt and c.num_det == n_gt  # detections of ignored truth are not counted
        assert c.ap40 == pytest.approx(1.0)


def test_unseen_truth_is_dont_care_and_range_filter():
    truth, boxes = perfect(4)
    truth.num_points = np.array([100, 100, 0, 100])
    truth.visible = np.array([1.0, 1.0, 0.0, 1.0])  # third one: no sensor sees it
    det = Detections(boxes=boxes[[0, 2, 3]].copy(), scores=np.array([0.9, 0.8, 0.7]), labels=truth.labels[:3].copy())
    data = DetectionSet.from_frames([truth], [det])
    r = evaluate_detection(data, classes=(ObjectClass.CAR,))
    c = r.iou["Car"]["3d"]["hard"]
    # truth at x = 5, 8, 14 scored (11 unseen); the detection of the unseen one is ignored, the one at 8 is missed
    assert (c.num_gt, c.num_det) == (3, 2)
    assert c.ap40 == pytest.approx(26 / 40)  # precision 1 up to recall 2/3: sample points 1..26
    # range x <= 10 m: the truth at 14 m is ignored and its detection dropped
    r = evaluate_detection(data, classes=(ObjectClass.CAR,), range_filter=RangeFilter(x_max=10.0))
    c = r.iou["Car"]["3d"]["hard"]
    assert (c.num_gt, c.num_det) == (2, 1)
    assert c.ap40 == pytest.approx(20 / 40)  # recall 1/2 with precision 1


def test_loose_thresholds_accept_shifted_boxes():
    truth, boxes = perfect(5)
    boxes[:, 6] = 0.0
    truth.boxes = boxes.copy()
    shifted = boxes.copy()
    shifted[:, 0] += 1.2  # car IoU ~ 0.56 in BEV: below 0.7, above 0.5
    det = Detections(boxes=shifted, scores=np.linspace(0.9, 0.5, 5), labels=truth.labels.copy())
    data = DetectionSet.from_frames([truth], [det])
    strict = evaluate_detection(data, classes=(ObjectClass.CAR,))
    loose = evaluate_detection(data, iou_thresholds=LOOSE_IOU, classes=(ObjectClass.CAR,))
    assert strict.ap("Car", "bev") == 0.0 and loose.ap("Car", "bev") == pytest.approx(1.0)


def test_centre_ap_nuscenes_clipping():
    # all TP: precision 1 -> AP 1; half of the truth found: recall 0.5 -> (0.5 - 0.1) / 0.9 of the grid above 0.1
    c = centre_ap(np.linspace(1, 0, 10), np.ones(10, bool), np.zeros(10, bool), 10, 1.0)
    assert c.ap == pytest.approx(1.0)
    c = centre_ap(np.linspace(1, 0, 5), np.ones(5, bool), np.zeros(5, bool), 10, 1.0)
    assert c.ap == pytest.approx(np.mean(np.r_[np.full(40, 0.9), np.zeros(50)]) / 0.9)


def test_bad_input_is_named():
    truth, boxes = perfect(2)
    det = Detections(boxes=boxes.copy(), scores=np.array([0.5]), labels=truth.labels.copy())
    with pytest.raises(ValueError, match=r"detection frame 0: scores / labels do not match the 2 boxes"):
        DetectionSet.from_frames([truth], [det])
    bad = boxes.copy()
    bad[1, 2] = np.nan
    det = Detections(boxes=bad, scores=np.array([0.5, 0.4]), labels=truth.labels.copy())
    with pytest.raises(ValueError, match=r"detection frame 0: box 1 is not finite"):
        DetectionSet.from_frames([truth], [det])
    with pytest.raises(ValueError, match=r"got 1 truth frames but 2 detection frames"):
        DetectionSet.from_frames([truth], [det, det])
    with pytest.raises(ValueError, match=r"metric must be"):
        match_detections([0], boxes[:1], [False], [0], boxes[:1], [1.0], 0.5, "giou")


def test_empty_classes_and_frames():
    truth, boxes = perfect(3)
    empty = Detections()
    r = evaluate_detection(DetectionSet.from_frames([truth, Truth()], [empty, empty]))
    assert r.ap("Car") == 0.0 and r.iou["Car"]["3d"]["hard"].num_gt == 3
    assert r.iou["Pedestrian"]["bev"]["easy"].num_gt == 0 and r.ap("Pedestrian") == 0.0
    assert r.centre_map == 0.0  # only Car has truth, and nothing was detected


def test_bench_metrics_smoke(tmp_path, monkeypatch):
    """The benchmark runs and writes its figures; how much faster the vectorised path is belongs to the benchmark's
    table (``simval bench metrics``), not to a test: the reference's clock is stopped here, so a result that
    depended on the timings would fail. The benchmark checks the two matchings for equality itself (it raises
    otherwise); ``test_vectorised_matching_equals_reference`` compares them over every metric."""
    import json
    import time
    from types import SimpleNamespace

    from simval.bench import metrics as bench_metrics
    from simval.cli import main

    stopped = SimpleNamespace(perf_counter=lambda: 0.0, process_time=time.process_time)
    monkeypatch.setattr(bench_metrics, "time", stopped)
    out = tmp_path / "bench.json"
    args = ["bench", "metrics", "--frames", "20", "--boxes", "3", "--repeats", "1", "--reference-frames", "5"]
    assert main(args + ["--skip-tracking", "--json", str(out)]) == 0
    d = json.loads(out.read_text())["detection"]
    assert d["truth_boxes"] == 20 * 3 * 3 and d["median_s"] > 0
    assert {"reference_scaled_s", "speedup_vs_reference"} <= d.keys()
