import numpy as np
import pytest

from perception.prediction.config import SIM
from perception.prediction.data import TrajectorySamples, samples_from_tracks
from perception.prediction.preprocess import to_world


def test_samples_from_tracks_windows_and_targets():
    F = 30
    t = np.arange(F)[:, None]
    walker = np.concatenate([t * 0.12, np.zeros((F, 1))], axis=1)
    parked = np.full((F, 2), [1.0, 1.0])
    late = walker + [0.0, 5.0]
    late[:10] = np.nan  # appears at frame 10
    xy = np.stack([walker, parked, late])
    labels = np.array([0, 1, 2])
    robot = walker + [0.0, -1.0]
    s = samples_from_tracks(SIM, xy, labels, robot, stride=1, min_motion=0.2)
    windows = F - SIM.obs_len - SIM.pred_len + 1  # 11
    # walker in every window; parked car never (static); the late cyclist once its current and previous are known
    late_windows = sum(1 for w in range(windows) if w + SIM.obs_len - 2 >= 10)
    assert len(s) == windows + late_windows
    assert set(np.unique(s.cls)) == {0, 2}
    # futures go back to the world exactly
    w0 = s.subset(np.flatnonzero(s.cls == 0)[:1])
    np.testing.assert_allclose(to_world(w0.fut.astype(float), w0.origin, w0.angle)[0], walker[8:20], atol=1e-5)
    # the robot (1 m away) is the walker's neighbour
    assert (w0.nbr_cls[w0.nbr_mask] == SIM.robot_slot).any()


def test_sample_file_round_trip_and_bad_file(tmp_path):
    rng = np.random.default_rng(0)
    xy = np.cumsum(rng.normal(0, 0.1, size=(3, 25, 2)), axis=1)
    s = samples_from_tracks(SIM, xy, np.array([0, 1, 2]))
    s.save(tmp_path / "s.npz")
    back = TrajectorySamples.load(tmp_path / "s.npz")
    np.testing.assert_array_equal(back.nbr, s.nbr)
    np.savez(tmp_path / "bad.npz", obs=np.zeros(3))
    with pytest.raises(ValueError, match="bad.npz.*missing arrays"):
        TrajectorySamples.load(tmp_path / "bad.npz")


def test_recording_from_the_simulator(tmp_path):
    from simval.datasets.trajectories import TrackRecording, load_samples, record_tracks
    from simval.paths import SCENARIOS_DIR

    rec = record_tracks(SCENARIOS_DIR / "default.toml", seed=5, duration=3.0)
    assert rec.xy.shape[1] == len(rec.times) == rec.robot_xy.shape[0] == 31
    assert np.isfinite(rec.xy).all() and set(np.unique(rec.labels)) <= {0, 1, 2}
    rec.save(tmp_path / "seed_5.npz")
    again = TrackRecording.load(tmp_path / "seed_5.npz")
    np.testing.assert_array_equal(again.xy, rec.xy)
    s = load_samples(SIM, tmp_path)
    assert len(s) > 0 and np.isfinite(s.fut).all()
    # determinism: the same seed records the same tracks
    np.testing.assert_array_equal(record_tracks(SCENARIOS_DIR / "default.toml", seed=5, duration=3.0).xy, rec.xy)
