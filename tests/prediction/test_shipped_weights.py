"""The shipped weights in weights/rtmct/ load and beat constant velocity on held-out data (fast subsets)."""

import numpy as np
import pytest

from perception.prediction.baselines import constant_velocity
from perception.prediction.ethucy import SPLITS, load_split
from perception.prediction.metrics import summarize
from perception.prediction.predictor import Predictor, load_model
from perception.prediction.train import predict_samples
from simval.paths import WEIGHTS_DIR

RTMCT_WEIGHTS = WEIGHTS_DIR / "rtmct"
SUBSET = 400  # test samples per scene


@pytest.mark.parametrize("split", SPLITS)
def test_ethucy_weights_beat_constant_velocity(shared_data, split):
    model = load_model(RTMCT_WEIGHTS / f"{split}.pt")
    samples = load_split(model.cfg, shared_data / "eth_ucy", split, "test")
    samples = samples.subset(np.random.default_rng(0).permutation(len(samples))[:SUBSET])
    trajs, scores = predict_samples(model, samples)
    np.testing.assert_allclose(scores.sum(1), 1.0, rtol=1e-5)
    ours = summarize(trajs, scores, samples.fut, 20)
    cv = summarize(constant_velocity(samples.obs, model.cfg.pred_len), np.ones((len(samples), 1)), samples.fut, 1)
    assert ours["minADE"] < cv["minADE"] and ours["minFDE"] < cv["minFDE"], (ours, cv)


def test_sim_weights_beat_constant_velocity_per_class(tmp_path):
    """The goal of `simval bench prediction-sim` (minADE_5 at least 25 % below constant velocity for every class) on a
    short held-out sequence. Measured with the shipped sim.pt: pedestrians 0.71, cars 0.30, cyclists 0.32 of CV."""
    from simval.datasets.trajectories import SPLIT_SEED_BASE, load_samples, record_tracks
    from simval.paths import SCENARIOS_DIR

    model = load_model(RTMCT_WEIGHTS / "sim.pt")
    seed = SPLIT_SEED_BASE["test"] + 999  # a sequence no weight file was trained or validated on
    record_tracks(SCENARIOS_DIR / "default.toml", seed, duration=10.0).save(tmp_path / "seq.npz")
    samples = load_samples(model.cfg, tmp_path)
    trajs, scores = predict_samples(model, samples)
    cv = constant_velocity(samples.obs, model.cfg.pred_len)
    for slot, cls in enumerate(model.cfg.classes):
        sel = samples.cls == slot
        assert sel.sum() >= 20, cls
        ours = summarize(trajs[sel], scores[sel], samples.fut[sel], 5)
        base = summarize(cv[sel], np.ones((int(sel.sum()), 1)), samples.fut[sel], 1)
        assert ours["minADE"] <= 0.75 * base["minADE"], (cls.name, ours, base)


@pytest.mark.parametrize("weights", ["zara1.pt", "sim.pt"])
def test_padded_short_history_predicts_like_the_full_one(weights):
    """A walker seen for only T_min positions (padded with its earliest) vs the same straight motion seen in full:
    the expected positions (score-weighted over the modes) at the horizon are close, and both continue forward."""
    predictor = Predictor.from_file(RTMCT_WEIGHTS / weights)
    cfg = predictor.cfg
    step = cfg.speed_scale[0]  # metres per frame: a typical pedestrian
    t = np.arange(cfg.obs_len)[:, None]
    full = np.concatenate([t * step, np.zeros((cfg.obs_len, 1))], axis=1) + [3.0, -2.0]
    short = full.copy()
    short[: -cfg.min_obs] = np.nan
    p = predictor.predict(np.stack([full, short]), [0, 0])
    expected_end = (p.trajs[:, :, -1] * p.scores[..., None]).sum(axis=1) - full[-1]  # (2, 2) relative to now
    travelled = step * cfg.pred_len
    assert np.linalg.norm(expected_end[0] - expected_end[1]) < 0.25 * travelled, expected_end
    assert np.all(expected_end[:, 0] > 0.5 * travelled), expected_end  # forward (+x), as the motion went
    assert np.all(np.abs(expected_end[:, 1]) < 0.25 * travelled), expected_end  # no sideways drift


def test_fast_path_gives_the_shipped_predictions():
    """The predictor's fast path (RTMCT.forward_fast on compacted neighbour slots) and the readable reference path
    (RTMCT.forward_reference on cfg.max_neighbors slots) give the same world-frame predictions with the shipped
    simulator weights, in float32, for a crowded frame with young tracks and the robot."""
    model = load_model(RTMCT_WEIGHTS / "sim.pt")
    fast, reference = Predictor(model, top_k=49), Predictor(model, top_k=49, fast=False)
    cfg = model.cfg
    rng = np.random.default_rng(0)
    m = 60
    labels = np.asarray(cfg.classes)[rng.integers(0, cfg.num_classes, m)]
    vel = rng.normal(0.0, 0.3, size=(m, 1, 2))
    hist = rng.uniform(-12, 12, size=(m, 1, 2)) + np.arange(cfg.obs_len)[None, :, None] * vel
    hist[rng.random(m) < 0.3, : cfg.obs_len // 2] = np.nan
    robot = np.stack([np.linspace(-1, 0, cfg.obs_len), np.zeros(cfg.obs_len)], -1)
    a = fast.predict(hist, labels, robot_history=robot)
    b = reference.predict(hist, labels, robot_history=robot)
    np.testing.assert_allclose(a.scores, b.scores, atol=1e-5)
    np.testing.assert_allclose(a.trajs, b.trajs, atol=1e-5)
