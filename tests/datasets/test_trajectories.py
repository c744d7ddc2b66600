"""Trajectory samples from sequences of truth (RTMCT sampling rules)."""

import numpy as np
import pytest

from perception.core.boxes import pose_matrix
from perception.core.types import Truth
from perception.data.trajectories import TrajectoryDataset, frame_step, samples_from_sequences, trajectory_samples
from perception.prediction.config import RTMCTConfig
from perception.prediction.preprocess import to_world

CFG = RTMCTConfig(
    name="t",
    obs_len=4,
    pred_len=4,
    dt=0.1,
    classes=(0, 2),
    radii=(2.0, 3.0),
    robot_radius=2.0,
    speed_scale=(0.2, 0.6),
    max_neighbors=4,
)


def _truths(frames=12, dt=0.1, walker_gap=None):
    """A pedestrian walking +x at 1.2 m/s, a cyclist walking -y beside it, a car (not a predicted class)."""
    out = []
    for f in range(frames):
        t = f * dt
        rows, ids, labels = [], [], []
        if walker_gap is None or f not in walker_gap:
            rows.append([1.2 * t, 0.0])
            ids.append(1)
            labels.append(0)
        rows.append([1.0, 1.5 - 2.0 * t])
        ids.append(2)
        labels.append(2)
        rows.append([20.0 + 5 * t, 5.0])
        ids.append(3)
        labels.append(1)
        n = len(rows)
        bw = np.c_[np.array(rows), np.zeros(n), np.ones((n, 3)), np.zeros(n)]
        out.append(
            Truth(
                boxes=bw.copy(),
                labels=np.array(labels),
                track_ids=np.array(ids),
                boxes_world=bw,
                velocities=np.zeros((n, 3)),
                num_points=np.full(n, 5),
                visible=np.ones(n),
                occlusion=np.zeros(n, np.int64),
                ego_pose=pose_matrix(-3.0 + 0.1 * f, 0, 0, 0),
                timestamp=t,
            )
        )
    return out


def test_windows_and_futures():
    s = trajectory_samples(_truths(), CFG)
    # 12 frames, windows of 8: 5 start frames, two agents of predicted classes each
    assert len(s) == 10
    assert set(s.cls.tolist()) == {0, 1}  # class slots, the car is left out
    ped = np.flatnonzero(s.cls == 0)
    fut_world = to_world(s.fut[ped].astype(np.float64), s.origin[ped], s.angle[ped])  # (M, T_pred, 2)
    first = fut_world[0]
    np.testing.assert_allclose(first[:, 0], 1.2 * 0.1 * np.arange(4, 8), atol=1e-5)
    np.testing.assert_allclose(first[:, 1], 0.0, atol=1e-5)
    # the cyclist passes within its radius: it is the pedestrian's neighbour, the robot too
    assert s.nbr_mask[ped].any(axis=1).all()


def test_gaps_follow_the_sampling_rules():
    s = trajectory_samples(_truths(walker_gap={5}), CFG)
    ped_windows = int((s.cls == 0).sum())
    # frame 5 missing: windows whose future holds frame 5 (t0 = 0, 1) or whose current/previous slot is 5
    # (t0 = 2: current = 5) are dropped; t0 = 3 (previous = 5) dropped; t0 = 4 keeps it as an earlier observed slot
    assert ped_windows == 1


def test_rate_mismatch_and_subsampling():
    assert frame_step(np.arange(5) * 0.05, 0.1) == 2
    with pytest.raises(ValueError, match="cannot be sampled"):
        frame_step(np.arange(5) * 0.03, 0.1)
    s = trajectory_samples(_truths(frames=24, dt=0.05), CFG)  # 20 Hz frames sampled at 10 Hz
    assert len(s) == 10


def test_samples_from_sequences_and_dataset():
    s = samples_from_sequences([_truths(), _truths()], CFG)
    assert len(s) == 20 and set(s.scene.tolist()) == {0, 1}
    item = TrajectoryDataset(s)[0]
    assert item[0].shape == (4, 2) and item[5].shape == (4, 2)
    with pytest.raises(ValueError, match="no trajectory sample"):
        samples_from_sequences([_truths(frames=5)], CFG)
