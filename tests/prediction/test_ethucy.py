import dataclasses

import numpy as np
import pytest

from perception.prediction.baselines import constant_velocity
from perception.prediction.config import ETH_UCY
from perception.prediction.ethucy import (
    SceneTracks,
    frame_step,
    load_split,
    read_scene,
    scene_samples,
    split_files,
    window_starts,
)
from perception.prediction.metrics import summarize


def sgan_reference_count(path, seq_len=20, min_ped=1):
    """The Social-GAN TrajectoryDataset loop, on raw rows: (kept sequences, pedestrians considered)."""
    data = np.loadtxt(path, delimiter="\t")
    frames = np.unique(data[:, 0]).tolist()
    frame_data = [data[data[:, 0] == f] for f in frames]
    num_sequences = len(frames) - seq_len + 1
    seqs, peds = 0, 0
    for idx in range(0, num_sequences + 1):
        curr = np.concatenate(frame_data[idx : idx + seq_len], axis=0)
        considered = 0
        for ped_id in np.unique(curr[:, 1]):
            rows = curr[curr[:, 1] == ped_id]
            pad_front = frames.index(rows[0, 0]) - idx
            pad_end = frames.index(rows[-1, 0]) - idx + 1
            if pad_end - pad_front != seq_len:
                continue
            considered += 1
        if considered > min_ped:
            seqs += 1
            peds += considered
    return seqs, peds


@pytest.mark.parametrize("split", ["eth", "zara1"])
def test_windowing_counts_match_social_gan(shared_data, split):
    path = split_files(shared_data / "eth_ucy", split, "test")[0]
    _, expected_peds = sgan_reference_count(path)
    samples = scene_samples(ETH_UCY, read_scene(path), social_gan=True)
    assert len(samples) == expected_peds


def test_training_windows_never_span_a_time_gap(tmp_path):
    # frames 0..90 every 10, then nobody annotated until 400: a 4-frame window may not join 90 and 400
    frames = np.array([*range(0, 100, 10), *range(400, 500, 10)], dtype=float)
    assert frame_step(frames) == 10.0
    starts = window_starts(frames, 4)
    assert starts == [*range(0, 7), *range(10, 17)]
    assert len(window_starts(frames, 4, gaps=True)) == len(frames) - 3
    cfg = dataclasses.replace(ETH_UCY, obs_len=2, pred_len=2)
    pos = np.zeros((1, len(frames), 2))
    pos[0, :, 0] = frames / 10 * 0.03  # 0.03 m per annotated step: the gap is a 0.93 m step, no jump to filter
    scene = SceneTracks(tmp_path / "gap.txt", frames, np.array([1.0]), pos)
    train = scene_samples(cfg, scene, social_gan=False)
    assert len(train) == 14
    steps = np.diff(np.concatenate([train.obs, train.fut], 1), axis=1)
    assert np.abs(steps).max() < 0.1  # no window holds the gap
    with_gaps = scene_samples(cfg, scene, social_gan=False, gaps=True)
    assert len(with_gaps) == 17
    assert np.abs(np.diff(np.concatenate([with_gaps.obs, with_gaps.fut], 1), axis=1)).max() > 0.9


def test_constant_velocity_reproduces_published_figures(shared_data):
    # Deterministic CV under the Social-GAN protocol (PROVENANCE.md): Hotel 0.32/0.62, Zara1 0.43/0.96, ETH 1.00/2.23
    for split, ade, fde in (("hotel", 0.32, 0.62), ("zara1", 0.43, 0.96), ("eth", 1.00, 2.23)):
        s = load_split(ETH_UCY, shared_data / "eth_ucy", split, "test")
        r = summarize(constant_velocity(s.obs, ETH_UCY.pred_len), np.ones((len(s), 1)), s.fut, 1)
        assert r["minADE"] == pytest.approx(ade, abs=0.005), split
        assert r["minFDE"] == pytest.approx(fde, abs=0.005), split


def test_samples_are_normalised_and_targets_complete(shared_data):
    s = load_split(ETH_UCY, shared_data / "eth_ucy", "hotel", "test")
    np.testing.assert_allclose(s.obs[:, -1], 0.0)
    assert np.all(np.isfinite(s.fut)) and np.all(np.isfinite(s.obs))
    real = s.nbr[s.nbr_mask]  # (n, T, 2) real neighbours: some positions known
    assert (np.abs(real) < 1e3).all(-1).any(-1).all()
    assert (s.nbr[~s.nbr_mask] == ETH_UCY.sentinel).all()


def test_bad_files_and_splits(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1\t2\t3\n")
    with pytest.raises(ValueError, match="bad.txt"):
        read_scene(bad)
    with pytest.raises(ValueError, match="unknown split"):
        split_files(tmp_path, "nowhere", "test")
    (tmp_path / "eth" / "test").mkdir(parents=True)
    with pytest.raises(ValueError, match="no .txt files"):
        split_files(tmp_path, "eth", "test")
