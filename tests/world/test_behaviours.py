"""Behaviours: the social-force kernels against their references, and what walkers, groups, standing people,
path followers and parked cars do in small scenes."""

from __future__ import annotations

import numpy as np
import pytest

from perception.core.boxes import bev_corners
from simval.world import World
from simval.world.paths import Path
from simval.world.social_force import (
    Obstacles,
    SocialForceConfig,
    obstacle_force,
    obstacle_force_reference,
    social_force,
    social_force_reference,
)

CFG = SocialForceConfig()


def random_crowd(seed: int, n: int = 60, m: int = 25):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-12, 12, (n, 2))
    vel = rng.normal(0, 0.8, (n, 2))
    src_pos = rng.uniform(-15, 15, (m, 2))
    src_vel = rng.normal(0, 3.0, (m, 2))
    return pos, vel, src_pos, src_vel


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_social_force_matches_the_reference(seed):
    pos, vel, src_pos, src_vel = random_crowd(seed)
    ref = social_force_reference(CFG, pos, vel, src_pos, src_vel)
    fast = social_force(CFG, pos, vel, src_pos, src_vel)  # no cutoff: only the negligible-pair pruning differs
    assert np.abs(ref).max() > 1.0  # the scene has real interactions
    np.testing.assert_allclose(fast, ref, atol=1e-2)
    cut = social_force(CFG, pos, vel, src_pos, src_vel, cutoff=CFG.interaction_range)
    # far walker pairs dropped: the relative error of the crowd's force field (Frobenius norm over all walkers) is
    # 0.020, 0.008, 0.008 on seeds 0, 1, 2; 0.03 bounds it with a 1.5x margin (a 9 m cutoff gives 0.024 on seed 0,
    # an 8 m one 0.033 on seed 1). Not per walker: where a walker's forces nearly cancel, one dropped 0.15 m/s^2 far
    # pair is 26 % of its total, so a per-walker bound that the right result meets admits such errors everywhere.
    assert np.linalg.norm(cut - ref) / np.linalg.norm(ref) < 0.03
    # the kept pairs exactly: the reference over each walker's neighbours within the cutoff plus every source
    # (differences up to 1.2e-3 from the negligible-pair pruning; a 9 m cutoff differs by 0.05 or more)
    within = []
    for k in range(len(pos)):
        near = np.hypot(*(pos - pos[k]).T) <= CFG.interaction_range
        near[k] = False
        others = np.concatenate([pos[near], src_pos]), np.concatenate([vel[near], src_vel])
        within.append(social_force_reference(CFG, pos[[k]], vel[[k]], *others)[0])
    np.testing.assert_allclose(cut, np.array(within), rtol=0, atol=5e-3)


def test_social_force_repels_and_is_antisymmetric_for_a_still_pair():
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    f = social_force_reference(CFG, pos, np.zeros((2, 2)), np.zeros((0, 2)), np.zeros((0, 2)))
    assert f[0, 0] < 0 < f[1, 0]  # pushed apart along x
    np.testing.assert_allclose(f[0], -f[1], atol=1e-12)
    np.testing.assert_allclose(f[0, 0], -CFG.social_factor * np.exp(-1.0 / CFG.gamma), rtol=1e-12)  # theta = 0


def test_obstacle_distances_and_force_match_the_reference():
    rng = np.random.default_rng(3)
    boxes = np.c_[rng.uniform(-8, 8, (12, 2)), rng.uniform(0.1, 2.0, (12, 2)), rng.uniform(-3, 3, 12)]
    circles = np.c_[rng.uniform(-8, 8, (6, 2)), rng.uniform(0.1, 1.0, 6)]
    obs = Obstacles(boxes, circles)
    pos = rng.uniform(-10, 10, (300, 2))
    np.testing.assert_allclose(obstacle_force(CFG, pos, obs), obstacle_force_reference(CFG, pos, obs), atol=1e-12)
    # a rotated box: outside along its local x, and inside (pushed out through the nearest face)
    box = Obstacles(np.array([[1.0, 2.0, 1.0, 0.5, 0.3]]), np.zeros((0, 3)))
    c, s = np.cos(0.3), np.sin(0.3)
    outside = np.array([[1.0 + 2.0 * c, 2.0 + 2.0 * s]])
    inside = np.array([[1.0 - 0.3 * s, 2.0 + 0.3 * c]])  # local (0, 0.3): nearest face is +y
    dist, dirs = box.nearest(np.vstack([outside, inside]))
    np.testing.assert_allclose(dist[:, 0], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(dirs[0, 0], [c, s], atol=1e-12)
    np.testing.assert_allclose(dirs[1, 0], [-s, c], atol=1e-12)
    assert Obstacles.empty().clearance(pos[:2]).tolist() == [np.inf, np.inf]


def test_walkers_reach_their_goals_and_keep_apart(scenario):
    starts = [[-8.0, -1.0], [-8.0, 0.2], [-8.0, 1.4], [8.0, -0.6], [8.0, 0.6], [8.0, 1.8]]
    goals = [[8.0, -1.0], [8.0, 0.2], [8.0, 1.4], [-8.0, -0.6], [-8.0, 0.6], [-8.0, 1.8]]
    world = World(scenario([{"class": "pedestrian", "behaviour": "walk", "positions": starts, "goals": goals}]))
    closest = np.inf
    for _ in range(250):
        world.step(0.1)
        p = world.state.pos
        d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        np.fill_diagonal(d, np.inf)
        closest = min(closest, d.min())
    assert np.hypot(*(world.state.pos - np.array(goals)).T).max() < 0.4  # two flows crossed and all arrived
    assert closest > 0.5  # centre distance: the crossing flows never touched
    speed = np.hypot(*world.state.vel.T)
    assert speed.max() < 0.2  # and they stop at a final goal


def test_walkers_go_around_obstacles_and_the_robot(scenario):
    # behind the fountain (r = 2.5 m at (0, 10)); a chair stands in the way of the second walker
    agents = [
        {
            "class": "pedestrian",
            "behaviour": "walk",
            "positions": [[0.0, 4.0], [6.0, -2.9]],
            "goals": [[0.3, 16.0], [-6.0, -3.0]],
        }
    ]
    world = World(scenario(agents, robot={"start": [0.0, -3.0, 0.0], "goal": [5.0, 0.0]}))
    clearance, to_robot = np.inf, np.inf
    for _ in range(350):
        world.step(0.1)
        clearance = min(clearance, world.static_obstacles.clearance(world.state.pos[:1])[0])
        to_robot = min(to_robot, np.hypot(*(world.state.pos[1] - [world.robot.x, world.robot.y])))
    assert np.hypot(*(world.state.pos - world.state.goal).T).max() < 0.4
    assert clearance > 0.2
    assert to_robot > 0.8 and not world.collisions


def test_groups_walk_together(scenario):
    world = World(
        scenario(
            [
                {
                    "class": "pedestrian",
                    "behaviour": "walk",
                    "count": 8,
                    "group_size": 4,
                    "spawn": {"center": [-8.0, 0.0], "size": [4.0, 8.0]},
                    "goal": {"center": [9.0, 0.0], "size": [2.0, 8.0]},
                }
            ]
        )
    )
    groups = world.state.group
    assert (groups >= 0).sum() >= 2  # the seed drew at least one group
    spread = 0.0
    for _ in range(100):
        world.step(0.1)
        for g in np.unique(groups[groups >= 0]):
            p = world.state.pos[groups == g]
            spread = max(spread, np.hypot(*(p - p.mean(axis=0)).T).max())
            np.testing.assert_array_equal(world.state.goal[groups == g][0], world.state.goal[groups == g][-1])
    assert spread < 2.5


def test_cyclist_yields_to_a_pedestrian_on_its_path(scenario):
    agents = [
        {"class": "pedestrian", "behaviour": "stand", "positions": [[0.0, -16.0, 0.0]]},
        {
            "class": "cyclist",
            "behaviour": "path",
            "count": 1,
            "path": [[-15.0, -16.0], [15.0, -16.0]],
            "loop": False,
            "speed": [4.0, 4.0],
        },
    ]
    world = World(scenario(agents))
    top = 0.0
    for _ in range(150):
        world.step(0.1)
        top = max(top, world.state.path_speed[1])
    truth = world.truth()
    assert top == pytest.approx(4.0, abs=0.05)  # cruised at its speed first
    assert world.state.path_speed[1] == 0.0  # then stopped
    ped, cyc = bev_corners(truth.boxes_world)
    gap = ped[:, 0].min() - cyc[:, 0].max()
    assert 0.3 < gap < 3.0
    np.testing.assert_allclose(world.state.pos[0], [0.0, -16.0])  # standing still


def test_cars_keep_their_lane_speed_and_slow_in_turns(scenario):
    loop = [[-30.0, -23.6], [30.0, -23.6], [30.0, -26.0], [-30.0, -26.0]]
    agents = [
        {"class": "car", "behaviour": "path", "count": 2, "path": loop, "speed": [7.0, 8.0]},
        {"class": "car", "behaviour": "parked", "positions": [[-12.0, -21.5, 0.0]]},
    ]
    world = World(scenario(agents))
    parked = world.truth().boxes_world[2].copy()
    for _ in range(300):
        world.step(0.1)
    h = world.history
    for tid in (1, 2):
        xy = h[tid][:, 1:3]
        v = np.hypot(*np.diff(xy, axis=0).T) / 0.1
        assert v.max() <= 8.0 + 1e-6
        assert np.all((xy[:, 1] > -26.5) & (xy[:, 1] < -23.1))  # never leaves its lanes
        assert v.min() < 3.0  # slowed down for the U-turns
    np.testing.assert_array_equal(world.truth().boxes_world[2], parked)


def test_path_rounding_keeps_straight_runs_straight():
    path = Path([[0.0, 0.0], [20.0, 0.0], [20.0, 10.0]], loop=False)
    xy, heading = path.pose(np.array([5.0, 10.0, path.length]))
    np.testing.assert_allclose(xy[:2, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(heading[:2], 0.0, atol=1e-9)
    np.testing.assert_allclose(xy[2], [20.0, 10.0], atol=1e-9)
    assert heading[2] == pytest.approx(np.pi / 2, abs=1e-6)
    assert 28.0 < path.length < 30.0  # shortened a little by the rounded corner


def test_limbs_swing_when_walking_only(default_world):
    world = default_world
    hips = []
    for _ in range(5):
        world.step(0.1)
        hips.append(world.data.qpos[world.physics.limb_qpos[:, 0][world.physics.limb_qpos[:, 0] >= 0]].copy())
    hips = np.array(hips)  # (T, pedestrians)
    walking = np.array([a.behaviour.value == "walk" for a in world.agents if a.cls == 0])
    assert np.ptp(hips[:, walking], axis=0).min() > 0.05
    assert np.all(hips[:, ~walking] == 0.0)


def test_vehicles_meeting_at_a_crossing_do_not_deadlock(scenario):
    # a car going east and a cyclist going north reach the same point together: one waits, both get through
    agents = [
        {
            "class": "car",
            "behaviour": "path",
            "count": 1,
            "path": [[-20.0, 0.0], [20.0, 0.0]],
            "loop": False,
            "speed": [5.0, 5.0],
        },
        {
            "class": "cyclist",
            "behaviour": "path",
            "count": 1,
            "path": [[0.0, -20.0], [0.0, 20.0]],
            "loop": False,
            "speed": [5.0, 5.0],
        },
    ]
    world = World(scenario(agents, robot={"start": [-30.0, -30.0, 0.0], "goal": [-25.0, -30.0]}))
    closest = np.inf
    for _ in range(150):
        world.step(0.1)
        car, cyc = world.truth().boxes_world
        closest = min(closest, np.hypot(*(car[:2] - cyc[:2])))
    assert world.state.pos[0, 0] > 15.0 and world.state.pos[1, 1] > 15.0  # both crossed
    assert closest > 2.0  # without touching
