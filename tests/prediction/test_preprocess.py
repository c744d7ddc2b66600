import numpy as np
import pytest

from perception.prediction.config import CODA
from perception.prediction.preprocess import (
    build_agent_batch,
    fill_history,
    min_distances,
    normalization,
    reciprocal,
    select_neighbors,
    select_neighbors_loop,
    to_local,
    to_world,
)


def test_fill_history_backfills_from_next_valid():
    h = np.full((1, 6, 2), np.nan)
    h[0, 2] = [1.0, 1.0]
    h[0, 4] = [2.0, 2.0]
    h[0, 5] = [3.0, 3.0]
    filled, valid = fill_history(h)
    np.testing.assert_array_equal(filled[0, :, 0], [1, 1, 1, 2, 2, 3])  # leading: earliest valid; gap: next valid
    np.testing.assert_array_equal(valid[0], [False, False, True, False, True, True])


def test_fill_history_needs_current_position():
    h = np.zeros((2, 4, 2))
    h[1, -1] = np.nan
    with pytest.raises(ValueError, match="history 1: the current"):
        fill_history(h)


def test_normalisation_round_trip_and_orientation():
    rng = np.random.default_rng(0)
    hist = np.cumsum(rng.normal(size=(20, 8, 2)), axis=1) + rng.uniform(-50, 50, size=(20, 1, 2))
    origin, angle = normalization(hist)
    local = to_local(hist, origin, angle)
    np.testing.assert_allclose(local[:, -1], 0.0, atol=1e-9)  # last point at the origin
    np.testing.assert_allclose(local[:, 0, 1], 0.0, atol=1e-9)  # earliest point on the x axis ...
    assert np.all(local[:, 0, 0] > 0)  # ... on its positive side
    np.testing.assert_allclose(to_world(local, origin, angle), hist, atol=1e-9)
    fut = rng.normal(size=(20, 3, 12, 2))  # any extra dims
    np.testing.assert_allclose(to_world(to_local(fut, origin, angle), origin, angle), fut, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(local, axis=-1), np.linalg.norm(hist - origin[:, None], axis=-1))


def test_reciprocal_maps_sentinel_to_zero_and_keeps_sign():
    v = np.array([1e9, -1e9, 0.5, -0.5, 0.0])
    r = reciprocal(v)
    assert abs(r[0]) < 1e-8 and abs(r[1]) < 1e-8
    np.testing.assert_allclose(r[2:4], [1 / 0.5001, -1 / 0.5001])
    assert r[4] == pytest.approx(1e4)


def test_neighbours_follow_the_max_radius_rule():
    # CODa radii: ped 2 m, car 5 m, cyclist 3 m, robot 2 m. Slots: 0 ped, 1 car, 2 cyc, 3 robot.
    T = 4
    xs = {"ped": 0.0, "ped_far": 3.5, "car": 4.5, "cyc": -2.5}
    pos = np.zeros((4, T, 2))
    pos[:, :, 0] = np.array(list(xs.values()))[:, None]
    radius = np.array([2.0, 2.0, 5.0, 3.0])  # ped, ped, car, cyclist
    nbr = select_neighbors(pos, np.ones((4, T), bool), radius, 4, 8)
    # ped-ped at 3.5 m > max(2, 2): no; ped-car at 4.5 m < max(2, 5): yes (both ways); ped-cyc 2.5 < 3: yes
    assert set(nbr[0][nbr[0] >= 0]) == {2, 3}
    assert set(nbr[1][nbr[1] >= 0]) == {2}  # ped_far: car at 1 m; cyclist at 6 m > 3
    assert set(nbr[2][nbr[2] >= 0]) == {0, 1}  # car: both peds (<5), cyclist at 7 m > 5
    assert list(nbr[0][:2]) == [3, 2]  # nearest first


def test_neighbours_use_same_time_distance_only():
    pos = np.zeros((2, 3, 2))
    pos[0, :, 0] = [0.0, 1.0, 2.0]
    pos[1, :, 0] = [2.0, 10.0, 20.0]  # passes through the ped's *later* position, never near at the same time
    nbr = select_neighbors(pos, np.ones((2, 3), bool), np.array([1.0, 1.0]), 2, 4)
    assert (nbr == -1).all()


def test_vectorised_neighbours_equal_loop():
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 10, size=(30, 6, 2))
    valid = rng.random((30, 6)) > 0.2
    radius = rng.choice([2.0, 3.0, 5.0], size=30)
    for k in (3, 40):
        np.testing.assert_array_equal(
            select_neighbors(pos, valid, radius, 20, k), select_neighbors_loop(pos, valid, radius, 20, k)
        )


def test_agent_batch_sentinels_robot_and_padding():
    cfg = CODA
    T = cfg.obs_len
    hist = np.full((2, T, 2), np.nan)
    hist[0] = np.stack([np.linspace(-1.5, 0, T), np.zeros(T)], axis=1)  # pedestrian walking along +x
    hist[1, -3:] = [[1.0, 0.0], [1.0, 0.1], [1.0, 0.2]]  # short history: 3 positions
    robot = np.full((1, T, 2), np.nan)
    robot[0, -2:] = [[0.0, 1.5], [0.0, 1.5]]
    b = build_agent_batch(cfg, hist, np.array([0, 2]), robot, np.array([cfg.robot_slot]))
    np.testing.assert_allclose(b.obs[:, -1], 0.0)
    np.testing.assert_allclose(b.obs[1, : T - 3], b.obs[1, T - 3][None].repeat(T - 3, 0))  # padded with earliest
    assert b.nbr_mask[0].sum() == 2  # the cyclist (1 m) and the robot (1.5 m)
    robot_slot = int(np.flatnonzero(b.nbr_cls[0] == cfg.robot_slot)[0])
    assert np.all(b.nbr[0, robot_slot, : T - 2] == cfg.sentinel)  # missing robot slots are sentinels
    assert np.all(np.abs(b.nbr[0, robot_slot, -2:]) < 10)
    # pedestrian moves toward -x in its normalised frame; the robot on its left (+y world) is at -y after rotating by pi
    np.testing.assert_allclose(b.nbr[0, robot_slot, -1], [0.0, -1.5], atol=1e-6)


def test_min_distances_equal_a_pairwise_loop():
    """Minimum same-time distance over the slots where both agents are valid, inf when there is none."""
    rng = np.random.default_rng(3)
    pos = rng.normal(0, 4, size=(9, 6, 2))
    pos[rng.random((9, 6)) < 0.3] = np.nan
    pos[4, :3], pos[5, 3:] = np.nan, np.nan  # never seen at the same time
    valid = np.isfinite(pos).all(-1)
    expected = np.full((5, 9), np.inf)
    for i in range(5):
        for j in range(9):
            both = [t for t in range(6) if valid[i, t] and valid[j, t]]
            if both:
                expected[i, j] = min(np.hypot(*(pos[i, t] - pos[j, t])) for t in both)
    np.testing.assert_allclose(min_distances(pos, valid, 5), expected, rtol=1e-12)
    assert np.isinf(min_distances(pos, valid)[4, 5])
