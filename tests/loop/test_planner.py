import numpy as np
import pytest

from simval.planner import AgentForecast, CostToGo, PlannerConfig, SamplingPlanner, obstacle_distance
from simval.planner.sampling import intrusion_cost, intrusion_cost_reference, rollout
from simval.world.social_force import Obstacles


def test_rollout_matches_fine_euler_integration():
    pose = np.array([1.0, -2.0, 0.7])
    v, w = np.array([1.0, 0.8, 0.0]), np.array([0.5, -1.1, 0.0])
    exact = rollout(pose, v, w, steps=10, dt=0.2)
    n = 20000
    x = np.tile(pose, (3, 1))
    h = 2.0 / n
    for _ in range(n):
        x = x + h * np.stack([v * np.cos(x[:, 2]), v * np.sin(x[:, 2]), w], axis=1)
    np.testing.assert_allclose(exact[:, -1, :2], x[:, :2], atol=1e-3)


def test_intrusion_cost_matches_loop_reference():
    rng = np.random.default_rng(0)
    clear = rng.uniform(-0.3, 1.5, size=(6, 3, 4, 5))
    scores = rng.dirichlet(np.ones(4), size=3)
    weights = rng.uniform(0.1, 1.0, size=5)
    np.testing.assert_allclose(
        intrusion_cost(clear, scores, weights, 0.5), intrusion_cost_reference(clear, scores, weights, 0.5), rtol=1e-12
    )


def _drive(planner, start, goal, obstacles=None, agent_fn=None, steps=400, dt=0.1, costmap=None):
    """Kinematic closed loop: the planner's command is applied exactly (unicycle) for dt."""
    pose = np.asarray(start, dtype=np.float64)
    vel = (0.0, 0.0)
    min_gap = np.inf
    for i in range(steps):
        t = i * dt
        forecast = agent_fn(t) if agent_fn else None
        if forecast is not None:
            gap = np.linalg.norm(forecast.trajs[:, 0, 0] - pose[:2], axis=-1).min()
            min_gap = min(min_gap, gap)
        plan = planner.plan(pose, vel, goal, forecast, obstacles, costmap)
        pose = rollout(pose, np.array([plan.v]), np.array([plan.omega]), 1, dt)[0, -1]
        vel = (plan.v, plan.omega)
        if obstacles is not None:
            assert obstacle_distance(obstacles, pose[:2]) > planner.config.robot_radius - 1e-9
        if planner.reached(pose, goal):
            return i + 1, min_gap
    return None, min_gap


def test_reaches_goal_in_free_space_at_about_max_speed():
    planner = SamplingPlanner()
    steps, _ = _drive(planner, (0.0, 0.0, np.pi / 2), (10.0, 0.0))
    assert steps is not None
    # 10 m at 1.2 m/s is 8.3 s; turning and the slow-down near the goal add a little
    assert steps * 0.1 < 13.0


def test_goes_around_a_wall_with_the_cost_to_go():
    obstacles = Obstacles(np.array([[5.0, 0.0, 0.3, 1.5, 0.0]]), np.zeros((0, 3)))
    costmap = CostToGo.build(obstacles, (10.0, 0.0), (-5.0, 15.0, -8.0, 8.0))
    steps, _ = _drive(SamplingPlanner(), (0.0, 0.2, 0.0), (10.0, 0.0), obstacles=obstacles, costmap=costmap)
    assert steps is not None
    # without it, the straight-line progress term stalls in front of the wall (the local minimum the map removes)
    stalled, _ = _drive(SamplingPlanner(), (0.0, 0.2, 0.0), (10.0, 0.0), obstacles=obstacles)
    assert stalled is None


def test_cost_to_go_is_the_path_length_around_a_wall():
    obstacles = Obstacles(np.array([[5.0, 0.0, 0.3, 1.5, 0.0]]), np.zeros((0, 3)))
    c = CostToGo.build(obstacles, (10.0, 0.0), (-5.0, 15.0, -8.0, 8.0), resolution=0.1, inflation=0.5)
    assert c(np.array([10.0, 0.0])) == 0.0
    np.testing.assert_allclose(c(np.array([10.0, 4.0])), 4.0, rtol=0.02)  # free straight line
    # from (0, 0): around the inflated corner (5 +- 0.8, 2.0): at least the two straight legs
    lower = 2 * np.hypot(4.2, 2.0) + 1.6
    assert lower <= c(np.array([0.0, 0.0])) <= lower * 1.1


def _crossing_pedestrian(t, pred_steps=20, dt=0.1):
    """A pedestrian crossing the robot's straight path at 1 m/s, from (5, -4) northwards; predicted exactly (CV)."""
    x0 = np.array([5.0, -4.0 + 1.0 * t])
    future = x0 + np.arange(pred_steps + 1)[:, None] * dt * np.array([0.0, 1.0])
    return AgentForecast(
        future[None, None], np.ones((1, 1)), np.array([[0.3, 0.3]]), np.array([np.pi / 2]), np.array([0]), dt
    )


def test_avoids_a_crossing_pedestrian_it_would_otherwise_hit():
    blind = SamplingPlanner()
    _, gap_blind = _drive(blind, (0.0, 0.0, 0.0), (12.0, 0.0), agent_fn=lambda t: None, steps=200)
    # without the forecast the robot would come within contact distance: check with the true positions
    pose = np.array([0.0, 0.0, 0.0])
    vel = (0.0, 0.0)
    gaps = []
    for i in range(150):
        plan = blind.plan(pose, vel, (12.0, 0.0))
        pose = rollout(pose, np.array([plan.v]), np.array([plan.omega]), 1, 0.1)[0, -1]
        vel = (plan.v, plan.omega)
        gaps.append(np.linalg.norm(_crossing_pedestrian((i + 1) * 0.1).trajs[0, 0, 0] - pose[:2]))
    assert min(gaps) < 0.6 + 0.3  # contact without avoidance

    steps, gap = _drive(SamplingPlanner(), (0.0, 0.0, 0.0), (12.0, 0.0), agent_fn=_crossing_pedestrian)
    assert steps is not None
    assert gap > 0.6 + 0.3  # robot radius + pedestrian half size: no contact


def test_unlikely_mode_costs_less_than_likely_mode():
    planner = SamplingPlanner(PlannerConfig(hard_horizon=0.0))
    pose, goal = np.array([0.0, 0.0, 0.0]), (10.0, 0.0)
    ahead = np.zeros((1, 2, 21, 2))
    ahead[0, 0, :] = [2.0, 0.0]  # mode 0 stands on the robot's path
    ahead[0, 1, :] = [2.0, 5.0]  # mode 1 is far away
    half = np.array([[0.3, 0.3]])
    f_likely = AgentForecast(ahead, np.array([[0.9, 0.1]]), half, np.zeros(1), np.zeros(1, int), 0.1)
    f_unlikely = AgentForecast(ahead, np.array([[0.1, 0.9]]), half, np.zeros(1), np.zeros(1, int), 0.1)
    straight = planner.plan(pose, (1.2, 0.0), goal).rollout  # the rollout it takes with nobody around
    assert abs(straight[-1, 1]) < 1e-6
    c_likely = planner.plan(pose, (1.2, 0.0), goal, f_likely)
    c_unlikely = planner.plan(pose, (1.2, 0.0), goal, f_unlikely)
    assert c_unlikely.costs["intrusion"] < c_likely.costs["intrusion"] or abs(c_likely.omega) > abs(c_unlikely.omega)


def test_bad_input_is_named():
    planner = SamplingPlanner()
    with pytest.raises(ValueError, match="pose"):
        planner.plan([0.0, np.nan, 0.0], (0, 0), (1, 1))
    with pytest.raises(ValueError, match="goal"):
        planner.plan([0.0, 0.0, 0.0], (0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="v_max"):
        PlannerConfig(v_max=-1.0)


def test_local_cost_to_go_bends_around_blockers_and_keeps_the_map_outside():
    free = Obstacles.empty()
    c = CostToGo.build(free, (10.0, 0.0), (-5.0, 15.0, -8.0, 8.0), resolution=0.1)
    blocker = Obstacles(np.array([[3.0, 0.0, 0.3, 0.3, 0.0]]), np.zeros((0, 3)))
    local = c.with_blockers(blocker, (0.0, 0.0), half_size=5.0, inflation=0.9)
    here = np.array([0.0, 0.0])
    assert local(here) > c(here) + 0.05  # the straight line through the blocker is gone
    lower = np.hypot(3.0, 1.2) + np.hypot(7.0, 1.2)  # around the inflated blocker, at best
    assert lower - 0.2 <= local(here) <= lower * 1.08  # 8-connected paths are at most ~8 % longer
    far = np.array([12.0, 3.0])  # outside the window: the map's own value
    assert local(far) == c(far)
    # beyond the blocker (towards the goal) nothing changes
    np.testing.assert_allclose(local(np.array([4.5, 0.0])), c(np.array([4.5, 0.0])), atol=1e-9)


def test_obstacle_distance_matches_the_world_obstacles():
    rng = np.random.default_rng(2)
    boxes = np.column_stack([rng.uniform(-10, 10, (6, 2)), rng.uniform(0.2, 2.0, (6, 2)), rng.uniform(-3, 3, 6)])
    circles = np.column_stack([rng.uniform(-10, 10, (4, 2)), rng.uniform(0.1, 1.0, 4)])
    ob = Obstacles(boxes, circles)
    pts = rng.uniform(-12, 12, (3000, 2))
    ref = ob.nearest(pts)[0].min(axis=1)
    np.testing.assert_allclose(obstacle_distance(ob, pts, chunk=700), ref, atol=1e-9)
    assert np.isinf(obstacle_distance(Obstacles.empty(), pts)).all()
