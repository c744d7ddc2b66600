from dataclasses import replace

import numpy as np
import pytest

from perception.core.classes import ObjectClass
from perception.tracking import paper_diou_config
from simval.bench import tracking_kitti as tk


@pytest.fixture(scope="module")
def kitti_root(shared_data):
    return tk.data_root(shared_data / "kitti_tracking")


def test_ground_truth_detections_are_tracked_almost_perfectly(kitti_root):
    """KITTI truth fed as detections through the world frame (oxts poses) and back into camera boxes must score
    nearly perfectly: the chain of frames, poses, box conversions and life cycle loses nothing."""
    from simval.metrics.kitti_eval import kitti_mot_sequence
    from simval.metrics.tracking import evaluate_amota

    seq = tk.load_sequence(kitti_root, "0003", 144)
    gt = seq.gt
    cars = gt.select((gt.type_name == "Car") & (gt.track_id >= 0))
    # varied confidences (logits): with one constant score the evaluation's per-track score means fall on either side
    # of its own thresholds by rounding
    logits = np.random.default_rng(0).uniform(0.0, 8.0, len(cars))
    seq.detections = replace(cars, score=logits)
    car_cfg = replace(paper_diou_config().for_class(ObjectClass.CAR), min_hits=1)
    cfg = paper_diou_config().with_class(ObjectClass.CAR, car_cfg)
    out, wall, cpu = tk.track_sequence(seq, cfg, (ObjectClass.CAR,))
    assert wall > 0 and cpu > 0
    assert len(out) >= 0.97 * len(cars)
    res = evaluate_amota([kitti_mot_sequence(gt, out, "car", seq.num_frames)], iou_threshold=0.5, mode="3d")
    assert res.best.mota > 0.98 and res.best.recall > 0.98
    assert res.best.id_switches == 0 and res.best.fp == 0


def test_projected_2d_boxes_cover_the_detectors_boxes(kitti_root):
    """The 2D boxes written for the evaluation (projection of the 3D box) agree with PointRCNN's own 2D boxes."""
    seq = tk.load_sequence(kitti_root, "0012", 78)
    det = seq.detections
    ours = tk.project_2d(det.boxes_cam, seq.calib.P2)
    theirs = det.bbox2d
    inter_w = np.clip(np.minimum(ours[:, 2], theirs[:, 2]) - np.maximum(ours[:, 0], theirs[:, 0]), 0, None)
    inter_h = np.clip(np.minimum(ours[:, 3], theirs[:, 3]) - np.maximum(ours[:, 1], theirs[:, 1]), 0, None)
    area = lambda b: (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])  # noqa: E731
    iou = inter_w * inter_h / (area(ours) + area(theirs) - inter_w * inter_h)
    assert np.median(iou) > 0.9


def test_written_scores_return_to_the_detector_logits():
    logits = np.array([-0.85, 0.0, 2.2, 6.1])
    np.testing.assert_allclose(tk._logit(1.0 / (1.0 + np.exp(-logits))), logits, atol=1e-9)
    decayed = tk._logit(np.array([0.0, 1e-20, 1.0]))  # a fully decayed score stays finite and ordered
    assert np.isfinite(decayed).all() and decayed[0] <= decayed[1] < decayed[2]
