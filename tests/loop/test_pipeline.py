import numpy as np
import pytest

from perception.core.boxes import pose_matrix, transform_boxes
from perception.core.types import Detections, Frame
from perception.pipeline import (
    ConstantVelocityPredictor,
    OracleNoise,
    PerceptionMode,
    Pipeline,
    PipelineConfig,
    perturb_detections,
    resample,
    resample_reference,
)


def _scene(t):
    """Robot driving +x at 0.5 m/s; a pedestrian walking -x at 1 m/s and a car driving diagonally (world frame)."""
    ego = pose_matrix(0.5 * t, 0.0, 1.15, 0.0)
    world = np.array(
        [
            [6.0 - 1.0 * t, 1.0, 0.85, 0.6, 0.6, 1.7, np.pi],
            [8.0, -3.0 + 0.5 * t, 0.75, 4.4, 1.8, 1.5, 0.0],
        ]
    )
    ego_boxes = transform_boxes(world, np.linalg.inv(ego))
    return ego, world, Detections(ego_boxes, np.ones(2), np.array([0, 1]))


def _frame(t, ego):
    return Frame(points=np.zeros((0, 5), np.float32), ego_pose=ego, timestamp=t)


def _run(config, frames=30):
    p = Pipeline(config)
    outs = []
    for i in range(frames):
        ego, world, dets = _scene(i * 0.1)
        outs.append((world, p.step(_frame(i * 0.1, ego), oracle=dets)))
    return outs


def test_oracle_tracks_the_truth_and_predicts_its_future():
    outs = _run(PipelineConfig(mode=PerceptionMode.ORACLE, top_k=3))
    world, out = outs[-1]
    assert sorted(out.tracks.track_ids.tolist()) == [0, 1]
    order = np.argsort(out.tracks.track_ids)
    np.testing.assert_allclose(out.tracks.boxes[order, :2], world[:, :2], atol=0.05)
    p = out.predictions
    assert p.trajs.shape == (2, 3, 12, 2) and p.scores.shape == (2, 3)
    np.testing.assert_allclose(p.scores.sum(1), 1.0)
    # constant velocity along the truth: 1.2 s ahead the pedestrian is 1.2 m further in -x
    ped = int(np.nonzero(p.track_ids == out.tracks.track_ids[order[0]])[0][0])
    best = p.scores[ped].argmax()
    np.testing.assert_allclose(p.trajs[ped, best, -1], world[0, :2] + [-1.2, 0.0], atol=0.1)
    t = out.times.as_dict()
    assert all(v >= 0 for v in t.values()) and t["total"] == pytest.approx(t["detect"] + t["track"] + t["predict"])


def test_noisy_oracle_is_seeded_and_zero_noise_is_the_oracle():
    cfg = PipelineConfig(mode=PerceptionMode.NOISY_ORACLE, seed=3)
    a, b = _run(cfg, 10), _run(cfg, 10)
    for (_, x), (_, y) in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.detections.boxes, y.detections.boxes)
    c = _run(PipelineConfig(mode=PerceptionMode.NOISY_ORACLE, seed=4), 10)
    assert any(
        len(x.detections) != len(y.detections) or not np.array_equal(x.detections.boxes, y.detections.boxes)
        for (_, x), (_, y) in zip(a, c, strict=True)
    )
    clean = OracleNoise(position_sigma=0, size_sigma=0, yaw_sigma=0, miss_prob=0, false_positives=0)
    z = _run(PipelineConfig(mode=PerceptionMode.NOISY_ORACLE, noise=clean), 5)
    o = _run(PipelineConfig(mode=PerceptionMode.ORACLE), 5)
    for (_, x), (_, y) in zip(z, o, strict=True):
        np.testing.assert_allclose(x.tracks.boxes, y.tracks.boxes)


def test_perturbation_statistics():
    rng = np.random.default_rng(0)
    n = 4000
    boxes = np.tile([[5.0, 0.0, -0.3, 0.6, 0.6, 1.7, 0.0]], (n, 1))
    dets = Detections(boxes, np.ones(n), np.zeros(n, np.int64))
    noise = OracleNoise(position_sigma=0.2, miss_prob=0.25, false_positives=0.0)
    out = perturb_detections(dets, noise, rng)
    assert abs(len(out) / n - 0.75) < 0.03
    assert abs(np.std(out.boxes[:, 0]) - 0.2) < 0.02
    fps = [len(perturb_detections(Detections(), OracleNoise(false_positives=2.0), rng)) for _ in range(2000)]
    assert abs(np.mean(fps) - 2.0) < 0.15
    fp = perturb_detections(Detections(), OracleNoise(false_positives=50.0), rng, ego_height=1.15)
    lo = OracleNoise().fp_range
    assert (fp.boxes[:, 0] >= lo[0]).all() and (fp.boxes[:, 0] <= lo[1]).all()
    np.testing.assert_allclose(fp.boxes[:, 2] - fp.boxes[:, 5] / 2, -1.15)  # on the ground


def test_constant_velocity_predictor_is_exact_on_a_line():
    t = np.arange(8) * 0.1
    hist = np.stack([1.0 + 2.0 * t, -1.0 * t], -1)[None]  # (1, 8, 2)
    p = ConstantVelocityPredictor(num_modes=3).predict(hist, [0])
    np.testing.assert_allclose(p.trajs[0, 0, -1], hist[0, -1] + 1.2 * np.array([2.0, -1.0]), atol=1e-9)
    assert p.scores[0, 0] == p.scores[0].max()


def test_history_is_resampled_to_the_predictor_step():
    times = np.array([0.0, 0.2, 0.3])  # 0.1 s missing: interpolated between its neighbours
    pos = np.array([[[0.0, 0.0], [2.0, 0.0], [3.0, 1.0]], [[0.0, 0.0], [np.nan, np.nan], [3.0, 1.0]]])
    want = 0.3 - np.arange(8)[::-1] * 0.1
    h = resample(times, pos, want)
    np.testing.assert_allclose(h[0, -4:], [[0, 0], [1, 0], [2, 0], [3, 1]])
    assert np.isnan(h[0, :-4]).all()
    assert np.isnan(h[1, -3:-1]).all() and np.allclose(h[1, -1], [3, 1]) and np.allclose(h[1, -4], [0, 0])


def test_resample_matches_loop_reference():
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.05, 0.2, size=12))
    pos = rng.normal(size=(5, 12, 2))
    pos[rng.random((5, 12)) < 0.2] = np.nan
    want = np.concatenate([times[[2, 5, 11]], rng.uniform(times[0] - 0.3, times[-1] + 0.3, size=20)])
    np.testing.assert_allclose(resample(times, pos, want), resample_reference(times, pos, want), equal_nan=True)


def test_constant_velocity_predictor_skips_missing_positions():
    t = np.arange(8) * 0.1
    hist = np.stack([1.0 + 2.0 * t, 0.5 * t], -1)[None].copy()  # (1, 8, 2)
    hist[0, 5] = np.nan
    hist[0, :2] = np.nan
    p = ConstantVelocityPredictor().predict(hist, [0])
    np.testing.assert_allclose(p.trajs[0, 0, 0], hist[0, -1] + 0.1 * np.array([2.0, 0.5]), atol=1e-9)
    one = np.full((1, 8, 2), np.nan)
    one[0, -1] = [3.0, 4.0]
    np.testing.assert_allclose(ConstantVelocityPredictor().predict(one, [0]).trajs[0, 0], np.tile([3.0, 4.0], (12, 1)))


def test_full_mode_feeds_the_detector_output_to_the_tracker():
    def detector(frame):  # a Frame -> Detections callable is a detector; this one sees the scene exactly
        _, _, dets = _scene(frame.timestamp)
        return dets

    full = Pipeline(PipelineConfig(mode=PerceptionMode.FULL), detector=detector)
    oracle = Pipeline(PipelineConfig(mode=PerceptionMode.ORACLE))
    for i in range(12):
        ego, _, dets = _scene(i * 0.1)
        a = full.step(_frame(i * 0.1, ego))
        b = oracle.step(_frame(i * 0.1, ego), oracle=dets)
    np.testing.assert_allclose(a.tracks.boxes, b.tracks.boxes)
    np.testing.assert_allclose(a.predictions.trajs, b.predictions.trajs)


def test_model_runs_on_the_nearest_tracks_only_when_capped():
    capped = _run(PipelineConfig(mode=PerceptionMode.ORACLE, top_k=3, model_agents=1), 20)
    _, out = capped[-1]
    p = out.predictions
    # the nearest agent (the pedestrian) gets the model's modes; the car gets the tracker's velocity in one mode
    ped = int(np.argmin(np.hypot(*(out.tracks.boxes[:, :2] - [0.5 * 1.9, 0.0]).T)))
    car = 1 - ped
    assert p.scores[car, 0] == 1.0 and (p.scores[car, 1:] == 0).all()
    assert (p.scores[ped] > 0).sum() == 3
    np.testing.assert_allclose(p.trajs[car, 0, -1], out.tracks.boxes[car, :2] + 1.2 * out.tracks.velocities[car, :2])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="needs a detector"):
        Pipeline(PipelineConfig(mode=PerceptionMode.FULL))
    with pytest.raises(ValueError, match="unknown perception mode 'fast'"):
        PerceptionMode.parse("fast")
    with pytest.raises(ValueError, match="miss_prob"):
        OracleNoise(miss_prob=1.5)
    with pytest.raises(ValueError, match="oracle="):
        Pipeline(PipelineConfig()).step(_frame(0.0, np.eye(4)))


def test_weight_files_that_do_not_fit_are_refused_with_the_file_named(tmp_path):
    """Empty, truncated, garbage and foreign weights: a one-line ValueError naming the file, never a traceback from
    torch; RTMCT weights that do not predict every tracked class (the pedestrian-only ETH/UCY models) are refused."""
    from perception.pipeline import load_detector, load_predictor
    from simval.loop import RTMCT_WEIGHTS

    eth = RTMCT_WEIGHTS.parent / "eth.pt"
    with pytest.raises(ValueError, match=r"eth\.pt: RTMCT config 'eth_ucy' does not predict CAR, CYCLIST"):
        load_predictor(eth)
    good = RTMCT_WEIGHTS.read_bytes()
    for name, data, msg in (
        ("empty.pt", b"", "empty file"),
        ("garbage.pt", b"\x00garbage" * 50, "not a readable torch file"),
        ("cut.pt", good[: len(good) // 2], "not a readable torch file"),
    ):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ValueError, match=msg) as err:
            load_predictor(tmp_path / name)
        assert name in str(err.value)
        with pytest.raises(ValueError) as err:
            load_detector(tmp_path / name)
        assert name in str(err.value)
    with pytest.raises(ValueError, match=r"rtmct\.pt: not a simval-unimt-checkpoint file"):
        load_detector(_copy(RTMCT_WEIGHTS, tmp_path / "rtmct.pt"))


def _copy(src, dst):
    dst.write_bytes(src.read_bytes())
    return dst
