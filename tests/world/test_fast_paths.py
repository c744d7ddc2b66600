"""Pruned fast paths of the world's behaviour kernels against their dense references (exact equality)."""

from __future__ import annotations

import numpy as np
import pytest

from simval.world.paths import (
    CAR_DRIVING,
    CYCLIST_DRIVING,
    stack_configs,
    yield_speed,
    yield_speed_pruned,
    yield_speed_reference,
)


def random_traffic(seed: int, k: int = 30, extra: int = 120, size: float = 60.0):
    """K followers (cyclists and cars) among ``extra`` other movers; the followers are also among the others."""
    rng = np.random.default_rng(seed)
    cfg = stack_configs([CAR_DRIVING if c else CYCLIST_DRIVING for c in rng.random(k) < 0.5])
    pos = rng.uniform(-size / 2, size / 2, (k, 2))
    heading = rng.uniform(-np.pi, np.pi, k)
    speed = rng.uniform(0.0, 10.0, k)
    vel = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    half_length = np.where(cfg.look_ahead > 20, 2.2, 0.9)
    half_width = np.where(cfg.look_ahead > 20, 0.9, 0.3)
    others_pos = np.concatenate([pos, rng.uniform(-size / 2, size / 2, (extra, 2))])
    others_vel = np.concatenate([vel, rng.normal(0.0, 1.5, (extra, 2))])
    others_radius = np.concatenate([half_width, rng.uniform(0.2, 0.6, extra)])
    order = rng.permutation(k + extra)  # followers anywhere among the others
    where = np.argsort(order)[:k]
    self_index = np.where(rng.random(k) < 0.9, where, -1)  # a few followers not listed among the others
    return (
        cfg,
        pos,
        heading,
        half_length,
        half_width,
        others_pos[order],
        others_radius[order],
        self_index,
        vel,
        (others_vel[order]),
    )


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("with_velocities", [True, False])
def test_pruned_yield_speed_equals_the_dense_reference(seed, with_velocities):
    cfg, pos, heading, hl, hw, opos, orad, self_index, vel, ovel = random_traffic(seed)
    if not with_velocities:
        vel = ovel = None
    fast = yield_speed_pruned(cfg, pos, heading, hl, hw, opos, orad, self_index, vel=vel, others_vel=ovel)
    ref = yield_speed_reference(cfg, pos, heading, hl, hw, opos, orad, self_index.copy(), vel=vel, others_vel=ovel)
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(yield_speed(cfg, pos, heading, hl, hw, opos, orad, self_index, vel, ovel), ref)
    assert np.isfinite(ref).sum() >= 5 and np.isinf(ref).sum() >= 1  # some yield, some have a free road


@pytest.mark.parametrize("seed", range(3))
def test_pruned_yield_speed_at_the_edge_of_the_candidate_radius(seed):
    """Others placed just inside and outside look-ahead + corridor and the crossing reach: still exact."""
    rng = np.random.default_rng(100 + seed)
    cfg, pos, heading, hl, hw, _, _, _, vel, _ = random_traffic(seed, k=8, extra=0)
    ring = []
    for p, h, la, l_half in zip(pos, heading, cfg.look_ahead, hl, strict=True):
        for d in la + l_half + rng.uniform(-0.5, 0.5, 20):  # around the end of the look-ahead
            a = h + rng.uniform(-0.3, 0.3)
            ring.append(p + d * np.array([np.cos(a), np.sin(a)]))
    opos = np.concatenate([pos, np.array(ring)])
    ovel = np.concatenate([vel, rng.normal(0.0, 4.0, (len(ring), 2))])
    orad = np.concatenate([hw, np.full(len(ring), 0.4)])
    self_index = np.arange(len(pos))
    fast = yield_speed_pruned(cfg, pos, heading, hl, hw, opos, orad, self_index, vel=vel, others_vel=ovel)
    ref = yield_speed_reference(cfg, pos, heading, hl, hw, opos, orad, self_index, vel=vel, others_vel=ovel)
    np.testing.assert_array_equal(fast, ref)
    assert np.isfinite(ref).any()


def test_yield_speed_with_nothing_to_yield_to():
    cfg = stack_configs([CAR_DRIVING])
    out = yield_speed_pruned(
        cfg, np.zeros((1, 2)), np.zeros(1), np.ones(1), np.ones(1), np.zeros((0, 2)), np.zeros(0), np.array([-1])
    )
    assert out.shape == (1,) and np.isinf(out[0])


@pytest.mark.parametrize("t_meet", [0.5, 1.5, 2.9])
def test_pruned_yield_speed_keeps_crossing_conflicts_from_beyond_the_look_ahead(t_meet):
    """A fast follower and a fast crosser that meet in ``t_meet`` s start farther apart than the look-ahead (at
    the longer meetings): only the crossing part of the candidate radius keeps the pair."""
    cfg = stack_configs([CYCLIST_DRIVING, CYCLIST_DRIVING])
    v = 12.0  # m/s
    meet = np.array([v * t_meet, 0.0])  # both reach it at t_meet
    pos = np.array([[0.0, 0.0], [0.0, 50.0]])  # the second follower is far from everything
    heading = np.array([0.0, 0.0])
    vel = np.array([[v, 0.0], [1.0, 0.0]])
    crossers = np.stack([meet + [0.0, -v * t_meet], meet + [-0.3, -v * t_meet]])  # (2, 2) coming up from -y
    opos = np.concatenate([pos, crossers])
    ovel = np.concatenate([vel, [[0.0, v], [0.0, v]]])
    orad = np.array([0.3, 0.3, 0.3, 0.3])
    args = (cfg, pos, heading, np.array([0.9, 0.9]), np.array([0.3, 0.3]), opos, orad, np.array([0, 1]))
    ref = yield_speed_reference(*args, vel=vel, others_vel=ovel)
    fast = yield_speed_pruned(*args, vel=vel, others_vel=ovel)
    assert np.array_equal(yield_speed(*args, vel=vel, others_vel=ovel), ref)  # (dense for so few pairs)
    np.testing.assert_array_equal(fast, ref)
    assert np.isfinite(ref[0]) and np.isinf(ref[1])  # the first yields to the crosser, the second has a free road


@pytest.mark.parametrize("seed", range(4))
def test_social_force_mirrored_walker_pairs_equal_both_directions(seed):
    """Walker pairs are evaluated once and mirrored (the force on j from i is exactly -f): bit for bit the
    evaluation of both directions, summed in the same order."""
    from scipy.spatial import cKDTree

    from simval.world.social_force import SocialForceConfig, _pair_forces, social_force

    cfg = SocialForceConfig()
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-10, 10, (80, 2))
    vel = rng.normal(0, 1.0, (80, 2))
    pos[1] = pos[0]  # coincident walkers and equal velocities: the degenerate cases
    vel[3] = vel[2]
    src_pos, src_vel = rng.uniform(-12, 12, (10, 2)), rng.normal(0, 3.0, (10, 2))
    fast = social_force(cfg, pos, vel, src_pos, src_vel, cfg.interaction_range)
    pairs = cKDTree(pos).query_pairs(cfg.interaction_range, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    n = len(pos)
    px, py = _pair_forces(
        cfg, pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], vel[j, 0] - vel[i, 0], vel[j, 1] - vel[i, 1]
    )
    fx, fy = np.bincount(i, weights=px, minlength=n), np.bincount(i, weights=py, minlength=n)
    si, sj = np.divmod(np.arange(n * len(src_pos)), len(src_pos))  # every source pair (negligible ones give 0)
    sx, sy = _pair_forces(
        cfg,
        pos[si, 0] - src_pos[sj, 0],
        pos[si, 1] - src_pos[sj, 1],
        src_vel[sj, 0] - vel[si, 0],
        src_vel[sj, 1] - vel[si, 1],
    )
    fx = fx + np.bincount(si, weights=sx, minlength=n)
    fy = fy + np.bincount(si, weights=sy, minlength=n)
    ref = cfg.social_factor * np.stack([fx, fy], axis=1)
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    walkers_only = social_force(cfg, pos, vel, np.zeros((0, 2)), np.zeros((0, 2)), cfg.interaction_range)
    both = cfg.social_factor * np.stack(
        [np.bincount(i, weights=px, minlength=n), np.bincount(i, weights=py, minlength=n)], 1
    )
    np.testing.assert_array_equal(walkers_only, both)  # exact without sources
    assert np.abs(fast).max() > 1.0


def test_pair_forces_pre_test_keeps_every_value():
    """The distance pre-test of _pair_forces (many pairs) against the same pairs evaluated in small chunks (no
    pre-test): exactly equal."""
    from simval.world.social_force import PRE_TEST_MIN_PAIRS, SocialForceConfig, _pair_forces

    cfg = SocialForceConfig()
    rng = np.random.default_rng(7)
    p = 4 * PRE_TEST_MIN_PAIRS
    dx, dy = rng.uniform(-12, 12, p), rng.uniform(-12, 12, p)
    dvx, dvy = rng.normal(0, 2.0, p), rng.normal(0, 2.0, p)
    dx[:5] = dy[:5] = 0.0  # coincident pairs
    fx, fy = _pair_forces(cfg, dx, dy, dvx, dvy)
    chunk = PRE_TEST_MIN_PAIRS // 2
    parts = [_pair_forces(cfg, *(v[s : s + chunk] for v in (dx, dy, dvx, dvy))) for s in range(0, p, chunk)]
    np.testing.assert_array_equal(fx, np.concatenate([q[0] for q in parts]))
    np.testing.assert_array_equal(fy, np.concatenate([q[1] for q in parts]))
    assert 0.1 * p < np.count_nonzero(fx) < 0.9 * p  # the pre-test drops some pairs and keeps others


def test_windowed_futures_equal_interpolating_the_whole_history():
    """``GroundTruth.futures`` reads only the samples around its window; it equals ``np.interp`` over
    ``history()`` (the reference), inside the history, across its end (validity) and for a single agent."""
    from simval.world import World, load_scenario

    world = World(load_scenario("default"))
    world.step(4.0)
    gt, hist = world.ground_truth, world.history
    ids = np.array(sorted(hist))[::2]
    for t0, steps, dt in ((0.0, 12, 0.1), (1.3, 12, 0.1), (2.05, 7, 0.25), (3.5, 12, 0.1), (3.9, 3, 0.1)):
        fut, valid = gt.futures(ids, t0, steps, dt)
        want = t0 + dt * np.arange(1, steps + 1)
        for n, tid in enumerate(ids):
            h = hist[int(tid)]
            np.testing.assert_array_equal(fut[n, :, 0], np.interp(want, h[:, 0], h[:, 1]))
            np.testing.assert_array_equal(fut[n, :, 1], np.interp(want, h[:, 0], h[:, 2]))
            np.testing.assert_array_equal(valid[n], want <= h[-1, 0] + 1e-6)
    assert not gt.futures(ids, 3.9, 3, 0.1)[1].all() and gt.futures(ids, 1.0, 12, 0.1)[1].all()
    assert gt.futures(ids[:1], 1.0, 12, 0.1)[0].shape == (1, 12, 2)
    assert gt.futures(np.zeros(0, np.int64), 1.0, 12, 0.1)[0].shape == (0, 12, 2)


def test_history_rows_equal_the_boxes_and_pose_of_every_sample():
    """The history keeps its samples in one growing array per series (``_Rows``, capacity doubling from 16): over
    40 samples, past two growths, every row equals the boxes and robot pose at its sample."""
    from simval.world import World, load_scenario

    world = World(load_scenario("default"))
    period = world.scenario.frame_period
    want_boxes, want_robot = [world.ground_truth.boxes_world()], [(world.time, world.robot.x, world.robot.y)]
    for _ in range(39):
        world.step(period)
        want_boxes.append(world.ground_truth.boxes_world())
        want_robot.append((world.time, world.robot.x, world.robot.y))
    hist, robot = world.history, world.robot_history
    assert robot.shape == (40, 4)
    np.testing.assert_array_equal(robot[:, :3], np.array(want_robot))
    boxes = np.stack(want_boxes)  # (40, N, 7)
    for a, tid in enumerate(world.ground_truth.state.track_id):
        h = hist[int(tid)]
        np.testing.assert_array_equal(h[:, 1:], boxes[:, a][:, [0, 1, 6]])
        np.testing.assert_allclose(h[:, 0], robot[:, 0])
    robot[0, 1] = 1e9  # a copy: the history stays
    assert world.robot_history[0, 1] != 1e9
