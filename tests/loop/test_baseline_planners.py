"""The baseline planners: ORCA (``simval.planner.orca``) and the social-force robot
(``simval.planner.social_force_robot``), against brute-force references and in the closed loop."""

import math

import numpy as np
import pytest

from perception.core.types import Predictions, Tracks
from simval.loop import ClosedLoop, LoopConfig
from simval.planner import AgentForecast, CostToGo, Observation, Planner, RobotState, obstacle_distance
from simval.planner.load import load_planner
from simval.planner.orca import (
    OrcaConfig,
    OrcaPlanner,
    UnicycleLimits,
    agent_discs,
    descent_direction,
    linear_program,
    orca_velocity,
    preferred_velocity,
    unicycle_command,
)
from simval.planner.social_force_robot import SocialForceRobot, social_force_velocity
from simval.world import load_scenario
from simval.world.social_force import Obstacles

V_MAX = 1.2
H = 0.01  # m/s, spacing of the brute-force velocity grid
TOL = H / math.sqrt(2) + 1e-9  # every velocity lies within this of a grid point


@pytest.fixture(scope="module")
def grid():
    """Velocities on a square grid covering the speed disc and ``TOL`` beyond it, and their speeds."""
    g = np.arange(-V_MAX - H, V_MAX + 1.5 * H, H)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    return pts, np.hypot(pts[:, 0], pts[:, 1])


def violation(points, directions, v):
    """(V, L): how far each velocity (V, 2) lies right of each directed line (positive: violated)."""
    w = points[None] - v[:, None]
    return directions[None, :, 0] * w[..., 1] - directions[None, :, 1] * w[..., 0]


def random_lines(rng, n, feasible: bool):
    ang = rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    left = np.stack([-d[:, 1], d[:, 0]], axis=1)  # the permitted side's normal
    if feasible:  # every line keeps a common point z inside the disc on its permitted side
        z = rng.uniform(-0.6, 0.6, 2)
        return z - rng.uniform(0.0, 0.8, n)[:, None] * left, d
    return rng.uniform(-1.0, 1.0, (n, 2)) + 0.8 * left, d


def test_linear_program_is_the_closest_permitted_velocity(grid):
    pts, speed = grid
    rng = np.random.default_rng(0)
    for _ in range(40):
        p, d = random_lines(rng, int(rng.integers(1, 9)), feasible=True)
        pref = rng.uniform(-1.8, 1.8, 2)
        v, feasible = linear_program(p, d, V_MAX, pref)
        assert feasible
        assert violation(p, d, v[None]).max() <= 1e-9 and np.hypot(*v) <= V_MAX + 1e-9
        viol = violation(p, d, pts).max(axis=1)
        best = np.linalg.norm(pts[(viol <= 0) & (speed <= V_MAX)] - pref, axis=1).min()
        # the grid relaxed by TOL holds a point within TOL of the true optimum
        relaxed = np.linalg.norm(pts[(viol <= TOL) & (speed <= V_MAX + TOL)] - pref, axis=1).min()
        assert relaxed - TOL <= np.linalg.norm(v - pref) <= best + 1e-9


@pytest.mark.parametrize("num_hard", [0, 1, 2])
def test_linear_program_minimises_the_largest_violation_when_infeasible(grid, num_hard):
    pts, speed = grid
    rng = np.random.default_rng(num_hard)
    checked = 0
    while checked < 15:
        n = int(rng.integers(max(2, num_hard + 1), 9))
        p, d = random_lines(rng, n, feasible=False)
        pref = rng.uniform(-1.8, 1.8, 2)
        viol = violation(p, d, pts)
        if ((viol.max(axis=1) <= 0) & (speed <= V_MAX)).any():
            continue  # feasible after all
        hard = viol[:, :num_hard].max(axis=1, initial=-np.inf)
        if num_hard and not ((hard <= 0) & (speed <= V_MAX)).any():
            continue  # the hard lines alone leave nothing
        v, feasible = linear_program(p, d, V_MAX, pref, num_hard=num_hard)
        assert not feasible and np.hypot(*v) <= V_MAX + 1e-9
        own = violation(p, d, v[None])[0]
        assert own[:num_hard].max(initial=-1.0) <= 1e-9  # the hard lines are kept
        soft = viol[:, num_hard:].max(axis=1)
        best = soft[(hard <= 0) & (speed <= V_MAX)].min()
        relaxed = soft[(hard <= TOL) & (speed <= V_MAX + TOL)].min()
        assert relaxed - TOL <= own[num_hard:].max() <= best + 1e-9
        checked += 1


def min_distance(p, w, horizon):
    """Smallest |p + t w| over t in [0, horizon]."""
    t = np.clip(-np.dot(p, w) / max(np.dot(w, w), 1e-12), 0.0, horizon)
    return float(np.hypot(*(p + t * w)))


@pytest.mark.parametrize("offset", [0.0, 0.2, -0.4])
def test_orca_head_on_agents_are_collision_free_over_the_horizon(offset):
    cfg = OrcaConfig(time_horizon=3.0)
    pa, va, ra = np.array([0.0, 0.0]), np.array([1.0, 0.0]), 0.7
    pb, vb, rb = np.array([6.0, offset]), np.array([-1.0, 0.0]), 0.5
    a = orca_velocity(pa, va, (1.2, 0.0), pb[None], vb[None], [rb], 0.5, config=cfg, radius=ra)
    b = orca_velocity(pb, vb, (-1.2, 0.0), pa[None], va[None], [ra], 0.5, config=cfg, radius=rb)
    assert a.feasible and b.feasible
    # on their current velocities they would collide within the horizon; on the new ones they do not
    assert min_distance(pb - pa, vb - va, cfg.time_horizon) < ra + rb
    assert min_distance(pb - pa, b.velocity - a.velocity, cfg.time_horizon) >= ra + rb - 1e-6
    assert a.velocity[0] > 0.0 and b.velocity[0] < 0.0  # they still make progress
    assert np.sign(a.velocity[1]) == -np.sign(b.velocity[1]) != 0  # and pass on opposite sides


def test_orca_pairs_are_collision_free_over_the_horizon():
    cfg = OrcaConfig(time_horizon=2.0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        pa, pb = rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 2)
        ra, rb = rng.uniform(0.3, 0.8, 2)
        if np.hypot(*(pb - pa)) <= ra + rb:
            continue
        va, vb = rng.uniform(-0.8, 0.8, (2, 2))
        a = orca_velocity(pa, va, rng.uniform(-1, 1, 2), pb[None], vb[None], [rb], 0.5, config=cfg, radius=ra)
        b = orca_velocity(pb, vb, rng.uniform(-1, 1, 2), pa[None], va[None], [ra], 0.5, config=cfg, radius=rb)
        if a.feasible and b.feasible:
            assert min_distance(pb - pa, b.velocity - a.velocity, cfg.time_horizon) >= ra + rb - 1e-6


@pytest.mark.parametrize("pref_angle", [0.0, 0.4, -0.8, 1.2])
def test_orca_does_not_drive_into_a_wall_within_the_obstacle_horizon(pref_angle):
    cfg = OrcaConfig()
    wall = Obstacles(np.array([[2.0, 0.0, 0.2, 5.0, 0.0], [3.0, 4.0, 1.0, 0.3, 0.3]]), np.array([[1.7, -1.2, 0.3]]))
    radius = cfg.robot_radius + cfg.obstacle_margin
    times = np.linspace(0.0, cfg.time_horizon_obstacle, 101)
    for heading in (0.0, pref_angle, 0.9):
        velocity = 1.0 * np.array([math.cos(heading), math.sin(heading)])
        pref = V_MAX * np.array([math.cos(pref_angle), math.sin(pref_angle)])
        res = orca_velocity((0.0, 0.0), velocity, pref, np.zeros((0, 2)), np.zeros((0, 2)), [], obstacles=wall)
        assert res.feasible and res.obstacle_lines >= 1
        path = times[:, None] * res.velocity[None]
        assert obstacle_distance(wall, path).min() >= radius - 1e-9
        assert res.velocity[0] <= (2.0 - 0.2 - radius) / cfg.time_horizon_obstacle + 1e-9


def test_orca_without_neighbours_keeps_the_preferred_velocity():
    none = np.zeros((0, 2))
    res = orca_velocity((1.0, 2.0), (0.3, 0.0), (0.5, -0.7), none, none, [], obstacles=Obstacles.empty())
    assert res.feasible and res.neighbours == 0
    np.testing.assert_allclose(res.velocity, [0.5, -0.7], atol=1e-12)
    fast = orca_velocity((1.0, 2.0), (0.3, 0.0), (3.0, 4.0), none, none, [])
    np.testing.assert_allclose(fast.velocity, [0.72, 0.96], atol=1e-12)  # clipped to v_max along it


def test_agent_discs_cover_their_boxes():
    rng = np.random.default_rng(1)
    boxes = np.zeros((20, 7))
    boxes[:, :2] = rng.uniform(-5, 5, (20, 2))
    boxes[:, 3] = rng.uniform(0.3, 5.0, 20)
    boxes[:, 4] = rng.uniform(0.3, 2.0, 20)
    boxes[:, 6] = rng.uniform(-np.pi, np.pi, 20)
    discs = agent_discs(boxes, np.zeros((20, 3)), np.zeros(20, np.int64))
    for i, b in enumerate(boxes):
        local = rng.uniform(-0.5, 0.5, (200, 2)) * b[3:5]
        c, s = math.cos(b[6]), math.sin(b[6])
        pts = b[:2] + local @ np.array([[c, s], [-s, c]])
        mine = discs.owner == i
        gap = np.linalg.norm(pts[:, None] - discs.centres[mine][None], axis=-1) - discs.radii[mine]
        assert (gap.min(axis=1) <= 1e-9).all()
    pedestrian = agent_discs(np.array([[0, 0, 0, 0.86, 0.64, 1.7, 0]]), np.zeros((1, 2)), [0])
    assert len(pedestrian) == 1 and pedestrian.radii[0] == pytest.approx(0.5 * math.hypot(0.86, 0.64))


def test_unicycle_command_respects_the_limits():
    lim = UnicycleLimits()
    dv, dw = lim.accel * lim.control_period, lim.angular_accel * lim.control_period
    rng = np.random.default_rng(2)
    for _ in range(500):
        u = rng.uniform(-2, 2, 2)
        v0, w0 = rng.uniform(0.0, lim.v_max), rng.uniform(-lim.omega_max, lim.omega_max)
        v, w = unicycle_command(u, rng.uniform(-np.pi, np.pi), v0, w0, lim)
        assert lim.v_min <= v <= lim.v_max and abs(w) <= lim.omega_max
        assert abs(v - v0) <= dv + 1e-12 and abs(w - w0) <= dw + 1e-12


def test_unicycle_turns_in_place_for_a_goal_behind():
    lim = UnicycleLimits()
    v, w = unicycle_command((-1.0, 0.1), 0.0, 0.0, 0.0, lim)
    assert v == 0.0 and w == pytest.approx(lim.angular_accel * lim.control_period)  # left, as fast as it may
    v, w = unicycle_command((-1.0, -0.1), 0.0, 0.0, -1.0, lim)
    assert v == 0.0 and w == -lim.omega_max
    v, w = unicycle_command((1.0, 0.0), 0.0, 0.5, 0.0, lim)  # ahead: straight on, faster
    assert v == pytest.approx(0.6) and w == 0.0
    # with reversing allowed, a slow velocity behind is driven backwards
    v, w = unicycle_command((-0.3, 0.0), 0.0, 0.0, 0.0, UnicycleLimits(v_min=-0.5))
    assert v == pytest.approx(-0.1) and w == 0.0


def test_descent_direction_aims_along_the_path_not_the_grid():
    costmap = CostToGo.build(Obstacles.empty(), (10.0, 1.0), (-2.0, 12.0, -4.0, 5.0))
    for y in (-0.6, 0.0, 0.4, 3.0):
        e = descent_direction(costmap, (0.0, y))
        assert np.hypot(*e) == pytest.approx(1.0)
        assert abs(np.arctan2(e[1], e[0]) - np.arctan2(1.0 - y, 10.0)) < 0.08  # the 8-way heading is 45 degrees apart
    wall = Obstacles(np.array([[5.0, 0.0, 0.3, 1.5, 0.0]]), np.zeros((0, 3)))
    costmap = CostToGo.build(wall, (10.0, 0.0), (-5.0, 15.0, -8.0, 8.0))
    for x in (0.0, 2.0, 3.5):
        p = np.array([x, 0.2])
        e = descent_direction(costmap, p)
        ray = p + np.linspace(0.0, 3.0, 31)[:, None] * e
        assert e[1] > 0.3 and obstacle_distance(wall, ray).min() > 0.6  # around the wall's nearer end, clear of it


def observation(x, y, yaw, goal, costmap, tracks=None):
    return Observation(
        time=0.0,
        robot=RobotState(x, y, yaw, 0.0, 0.0),
        goal=np.asarray(goal, dtype=np.float64),
        tracks=tracks if tracks is not None else Tracks(),
        predictions=Predictions(),
        forecast=AgentForecast.empty(),
        cost_to_go=costmap,
        obstacles=Obstacles.empty(),
        goal_tolerance=0.5,
        robot_radius=0.6,
    )


def test_preferred_velocity_slows_down_and_heads_straight_for_a_near_goal():
    costmap = CostToGo.build(Obstacles.empty(), (10.0, 0.0), (-2.0, 12.0, -4.0, 4.0))
    far = preferred_velocity(observation(0.0, 0.0, 0.0, (10.0, 0.0), costmap), V_MAX)
    np.testing.assert_allclose(far, [V_MAX, 0.0], atol=1e-9)
    near = preferred_velocity(observation(9.0, 0.3, 0.0, (10.0, 0.0), costmap), V_MAX)
    d = math.hypot(1.0, 0.3)
    np.testing.assert_allclose(near, V_MAX * d / 1.5 * np.array([1.0, -0.3]) / d, atol=1e-9)
    # someone standing on the line: the robot aims beside them, along the path the local map bends around them
    person = Tracks(boxes=np.array([[4.0, 0.0, 0.9, 0.6, 0.6, 1.7, 0.0]]), velocities=np.zeros((1, 3)))
    blockers = Obstacles(np.array([[4.0, 0.0, 0.3, 0.3, 0.0]]), np.zeros((0, 3)))
    local = costmap.with_blockers(blockers, (0.0, 0.0), 6.0, 1.1)
    around = preferred_velocity(observation(0.0, 0.0, 0.0, (10.0, 0.0), local, person), V_MAX)
    assert abs(around[1]) > 0.15 and np.hypot(*around) == pytest.approx(V_MAX)


@pytest.mark.parametrize("planner", [OrcaPlanner, SocialForceRobot])
def test_the_baselines_plan_without_tracks(planner):
    costmap = CostToGo.build(Obstacles.empty(), (10.0, 0.0), (-2.0, 12.0, -4.0, 4.0))
    p = planner()
    p.reset(None, 0)
    ahead = p.plan(observation(0.0, 0.0, 0.0, (10.0, 0.0), costmap))
    assert ahead.v == pytest.approx(0.1) and ahead.omega == pytest.approx(0.0)  # accelerating straight at the goal
    behind = p.plan(observation(0.0, 0.0, np.pi - 0.2, (10.0, 0.0), costmap))
    assert behind.v == 0.0 and behind.omega == pytest.approx(-0.2)  # turning in place, the shorter way round


def test_social_force_robot_pushes_away_from_a_person_in_front():
    none = np.zeros((0, 2))
    alone = social_force_velocity((0.0, 0.0), (1.0, 0.0), (1.2, 0.0), none, none)
    np.testing.assert_allclose(alone, [1.0 + 0.1 * (1.2 - 1.0) / 0.5, 0.0])  # the desired force only
    near = social_force_velocity((0.0, 0.0), (1.0, 0.0), (1.2, 0.0), np.array([[1.5, 0.3]]), np.zeros((1, 2)))
    assert near[0] < alone[0] - 0.05  # slows down
    assert near[1] < -0.01  # and turns away from the person (on its left)
    wall = Obstacles(np.array([[0.0, 1.2, 5.0, 0.2, 0.0]]), np.zeros((0, 3)))
    beside = social_force_velocity((0.0, 0.0), (1.0, 0.0), (1.2, 0.0), none, none, wall)
    assert beside[1] < -0.05  # pushed off the wall


def test_social_force_robot_heads_for_the_goal_alone():
    none = np.zeros((0, 2))
    u = social_force_velocity((0.0, 0.0), (0.0, 0.0), (0.6, 0.8), none, none)
    np.testing.assert_allclose(u / np.hypot(*u), [0.6, 0.8], atol=1e-12)
    fast = social_force_velocity((0.0, 0.0), (2.0, 0.0), (1.2, 0.0), none, none)
    assert np.hypot(*fast) <= V_MAX + 1e-12


@pytest.mark.parametrize(
    ("spec", "cls"),
    [
        ("simval.planner.orca:OrcaPlanner", OrcaPlanner),
        ("simval.planner.social_force_robot:SocialForceRobot", SocialForceRobot),
    ],
)
def test_the_baselines_load_by_name(spec, cls):
    planner = load_planner(spec)
    assert isinstance(planner, cls) and isinstance(planner, Planner)


COSTMAPS: dict = {}  # the default scenario's cost-to-go, built once for both runs


@pytest.mark.parametrize("planner", [OrcaPlanner, SocialForceRobot])
def test_the_baselines_drive_the_closed_loop(planner):
    sc = load_scenario("default")
    with ClosedLoop(sc, LoopConfig(sensors=False, frames=60), seed=1, planner=planner(), costmaps=COSTMAPS) as loop:
        start = loop.costmap(np.array([loop.world.robot.x, loop.world.robot.y]))
        result = loop.run()
        end = loop.costmap(np.array([result.world.robot.x, result.world.robot.y]))
    assert len(result.records) == 60
    assert start - end > 2.0  # 6 s at up to 1.2 m/s towards the goal
    assert result.world.collisions == []
