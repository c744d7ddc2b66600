import numpy as np
import pytest

from perception.prediction.baselines import constant_velocity, constant_velocity_sampled
from perception.prediction.metrics import displacement_errors, score_calibration, summarize, top_k_modes


def test_min_ade_and_fde_are_chosen_independently_among_top_k():
    T = 4
    gt = np.zeros((1, T, 2))
    a = np.zeros((T, 2))
    a[:, 0] = [0.0, 0.0, 0.0, 3.0]  # ADE 0.75, FDE 3
    b = np.full((T, 2), 0.0)
    b[:, 1] = 1.0  # ADE 1, FDE 1
    c = np.zeros((T, 2))  # perfect, but lowest score
    trajs = np.stack([a, b, c])[None]  # (1, 3, T, 2)
    scores = np.array([[0.5, 0.4, 0.1]])
    ade, fde, miss = displacement_errors(trajs, scores, gt, k=2)
    assert ade[0] == pytest.approx(0.75) and fde[0] == pytest.approx(1.0)  # from different modes
    assert not miss[0]  # b never exceeds 2 m
    ade3, fde3, _ = displacement_errors(trajs, scores, gt, k=3)
    assert ade3[0] == 0 and fde3[0] == 0
    _, _, miss1 = displacement_errors(trajs, scores, gt, k=1)
    assert miss1[0]  # a's last point is 3 m off


def test_top_k_orders_by_score():
    trajs = np.arange(3)[None, :, None, None] * np.ones((1, 3, 2, 2))
    top = top_k_modes(trajs, np.array([[0.2, 0.5, 0.3]]), 2)
    assert top[0, :, 0, 0].tolist() == [1, 2]


def test_metric_shape_mismatch_is_reported():
    with pytest.raises(ValueError, match="do not match"):
        summarize(np.zeros((2, 3, 5, 2)), np.ones((2, 3)), np.zeros((2, 4, 2)), 1)


def test_constant_velocity_is_exact_on_straight_lines():
    t = np.arange(20)[None, :, None]
    v = np.array([[[0.3, -0.2]]])
    track = 1.0 + t * v
    pred = constant_velocity(track[:, :8], 12)
    np.testing.assert_allclose(pred[:, 0], track[:, 8:])
    rng = np.random.default_rng(0)
    trajs, scores = constant_velocity_sampled(track[:, :8], 12, 20, rng)
    np.testing.assert_allclose(trajs[:, 0], track[:, 8:])  # mode 0 is plain CV
    np.testing.assert_allclose(scores.sum(1), 1.0)
    again, _ = constant_velocity_sampled(track[:, :8], 12, 20, np.random.default_rng(0))
    np.testing.assert_array_equal(trajs, again)  # one seed, same samples
    # best-of-20 is never worse than plain CV
    noisy_gt = track[:, 8:] + np.cumsum(rng.normal(0, 0.05, size=(1, 12, 2)), axis=1)
    assert summarize(trajs, scores, noisy_gt, 20)["minADE"] <= summarize(pred, np.ones((1, 1)), noisy_gt, 1)["minADE"]


def _two_mode_samples(truth_mode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mode 0 at y = 0, mode 1 at y = 1 (T = 3); the truth on the given mode of each sample."""
    trajs = np.zeros((len(truth_mode), 2, 3, 2))
    trajs[:, 1, :, 1] = 1.0
    return trajs, trajs[np.arange(len(truth_mode)), truth_mode]


def test_score_calibration_known_answer():
    # two samples at confidence 0.95, both right; two at 0.55, one right: ECE = 0.5 |0.95 - 1| + 0.5 |0.55 - 0.5|
    trajs, gt = _two_mode_samples(np.array([0, 0, 0, 1]))
    scores = np.array([[0.95, 0.05], [0.95, 0.05], [0.55, 0.45], [0.55, 0.45]])
    cal = score_calibration(trajs, scores, gt)
    assert cal["ece"] == pytest.approx(0.05)
    assert cal["accuracy"] == pytest.approx(0.75) and cal["confidence"] == pytest.approx(0.75)
    assert cal["nll"] == pytest.approx(-(2 * np.log(0.95) + np.log(0.55) + np.log(0.45)) / 4)  # closest modes' scores
    # confidence 0.75 in one bin, right 3 times of 4: calibrated
    even = score_calibration(trajs, np.tile([0.75, 0.25], (4, 1)), gt)
    assert even["ece"] == pytest.approx(0.0, abs=1e-12)
    assert even["nll"] == pytest.approx(-(3 * np.log(0.75) + np.log(0.25)) / 4)
    sure = score_calibration(trajs, np.tile([1.0, 0.0], (4, 1)), gt)
    assert sure["ece"] == pytest.approx(0.25) and sure["nll"] == pytest.approx(-np.log(1e-12) / 4)


def test_score_calibration_separates_calibrated_from_overconfident_scores():
    """Truth drawn from the scores: ECE near 0; the same scores sharpened (temperature 1/3): clearly above."""
    rng = np.random.default_rng(0)
    m = 20000
    p0 = rng.uniform(0.0, 1.0, m)
    scores = np.stack([p0, 1 - p0], axis=1)
    trajs, gt = _two_mode_samples((rng.random(m) >= p0).astype(np.int64))
    assert score_calibration(trajs, scores, gt)["ece"] < 0.02
    sharp = scores**3 / (scores**3).sum(axis=1, keepdims=True)
    cal, cal_sharp = score_calibration(trajs, scores, gt), score_calibration(trajs, sharp, gt)
    assert cal_sharp["ece"] > 0.08
    assert cal_sharp["nll"] > cal["nll"]  # over-confidence costs likelihood
    assert cal_sharp["accuracy"] == cal["accuracy"]  # same ranking


def test_score_calibration_rejects_mismatched_shapes():
    trajs, gt = _two_mode_samples(np.array([0, 1]))
    with pytest.raises(ValueError, match="score_calibration"):
        score_calibration(trajs, np.ones((2, 3)) / 3, gt)
