"""The planner's recovery (rotate in place, back up, deadlock), stall detection in the scores, and the check that a
scenario's goal is reachable within its duration."""

from dataclasses import replace

import numpy as np
import pytest

from simval.loop import check_reachable
from simval.metrics.navigation import is_deadlock, stalls
from simval.planner import AgentForecast, CostToGo, PlannerConfig, SamplingPlanner
from simval.planner.sampling import RecoveryConfig, rollout
from simval.world import load_scenario
from simval.world.social_force import Obstacles


def test_stalls_are_the_stretches_spent_in_one_place():
    t = np.arange(0.0, 30.0, 0.1)
    x = np.minimum(t, 10.0) + np.maximum(t - 18.0, 0.0)  # moves 10 s, stands 8 s, moves again
    xy = np.stack([x, np.zeros_like(x)], axis=1)
    found = stalls(t, xy, radius=0.3, min_duration=5.0)
    assert len(found) == 1
    s = found[0]
    # greedy from the first sample: it begins 0.3 m before the stop (still within the radius of where it ends up)
    # and ends at the last sample within 0.3 m of that start
    assert s.start == pytest.approx(9.7, abs=0.11) and s.end == pytest.approx(18.0, abs=0.11)
    assert not is_deadlock(s, t[-1], reached_goal=False)  # it moved on
    assert stalls(t, xy, radius=0.3, min_duration=9.0) == []
    stuck = np.stack([np.minimum(t, 10.0), np.zeros_like(t)], axis=1)  # stands from 10 s to the end
    last = stalls(t, stuck)[-1]
    assert is_deadlock(last, t[-1], reached_goal=False)
    assert not is_deadlock(last, t[-1], reached_goal=True)
    with pytest.raises(ValueError, match="robot_xy"):
        stalls(t, xy[:-1])


def _recover_in_place(planner, pose, route_yaw, seconds, forecast=None, obstacles=None):
    """Call the recovery layer every 0.1 s with the robot held at ``pose`` (the base never moves) and a route heading
    ``route_yaw``; returns the plans."""
    costmap = _uniform_costmap(route_yaw)
    stop = planner.plan_motion(pose, (0.0, 0.0), pose[:2] + 20.0 * np.array([np.cos(route_yaw), np.sin(route_yaw)]))
    plans = []
    for i in range(int(round(seconds / 0.1))):
        goal = pose[:2] + 20.0 * np.array([np.cos(route_yaw), np.sin(route_yaw)])
        plans.append(planner.recover(stop, i * 0.1, pose, (0.0, 0.0), goal, forecast, obstacles, costmap))
    return plans


def _uniform_costmap(yaw):
    class Route:
        def __call__(self, xy):
            return np.full(len(xy), 20.0)  # no progress ever

        def heading(self, xy):
            return np.full(len(xy), yaw)

    return Route()


def test_a_stuck_robot_facing_away_from_its_route_turns_in_place_towards_it():
    planner = SamplingPlanner()
    plans = _recover_in_place(planner, np.array([0.0, 0.0, np.pi]), route_yaw=0.3, seconds=6.0)
    modes = [p.mode for p in plans]
    first = modes.index("rotate")
    assert first * 0.1 == pytest.approx(planner.config.recovery.stuck_time, abs=0.11)
    assert all(m == "track" for m in modes[:first])
    turning = [p for p in plans if p.mode == "rotate"]
    assert all(p.v == 0.0 for p in turning)
    # towards the route the short way: from yaw pi to 0.3 is clockwise (negative omega)
    assert all(p.omega < 0 for p in turning)
    assert max(abs(p.omega) for p in turning) <= planner.config.angular_accel * 0.1 + 1e-12  # from rest, one step
    off = SamplingPlanner(PlannerConfig(recovery=RecoveryConfig(enabled=False)))
    assert off.config.recovery.enabled is False


def _wall_of_people(n=3, x=1.4, spacing=0.6):
    """``n`` people standing side by side across the robot's way at ``x`` (a forecast that never moves)."""
    ys = (np.arange(n) - (n - 1) / 2) * spacing
    trajs = np.zeros((n, 1, 21, 2))
    trajs[..., 0] = x
    trajs[..., 1] = ys[:, None, None]
    return AgentForecast(trajs, np.ones((n, 1)), np.full((n, 2), 0.25), np.zeros(n), np.zeros(n, np.int64), 0.1)


def _corridor():
    """Walls along y = +-1.5 m from x = -10 to 10."""
    boxes = np.array([[0.0, 1.7, 10.0, 0.2, 0.0], [0.0, -1.7, 10.0, 0.2, 0.0]])
    return Obstacles(boxes, np.zeros((0, 3)))


def _drive_blocked(planner, seconds):
    """A kinematic loop in the corridor facing the wall of people, goal beyond them: (plans, poses)."""
    obstacles, forecast = _corridor(), _wall_of_people()
    goal = np.array([8.0, 0.0])
    costmap = CostToGo.build(obstacles, goal, (-10.0, 10.0, -2.0, 2.0), resolution=0.1, inflation=0.6)
    pose, vel = np.array([0.0, 0.0, 0.0]), (0.0, 0.0)
    plans, poses = [], [pose]
    from perception.core.types import Predictions, Tracks
    from simval.planner.api import Observation, RobotState

    for i in range(int(round(seconds / 0.1))):
        obs = Observation(
            time=i * 0.1,
            robot=RobotState(*pose, *vel),
            goal=goal,
            tracks=Tracks(),
            predictions=Predictions(),
            forecast=forecast,
            cost_to_go=costmap,
            obstacles=obstacles,
            goal_tolerance=0.5,
            robot_radius=0.6,
        )
        plan = planner.plan(obs)
        pose = rollout(pose, np.array([plan.v]), np.array([plan.omega]), 1, 0.1)[0, -1]
        vel = (plan.v, plan.omega)
        plans.append(plan)
        poses.append(pose)
    return plans, np.array(poses)


def test_a_robot_blocked_ahead_backs_up_then_reports_a_deadlock():
    planner = SamplingPlanner()
    plans, poses = _drive_blocked(planner, 20.0)
    modes = [p.mode for p in plans]
    assert "reverse" in modes
    rev = [i for i, m in enumerate(modes) if m == "reverse"]
    assert all(plans[i].v < 0 for i in rev)
    backed = poses[rev[0], 0] - poses[rev[-1] + 1, 0]
    r = planner.config.recovery
    assert r.reverse_distance - 0.05 <= backed <= r.reverse_distance + r.reverse_speed * 0.1 + 0.05
    # never closer to the people than contact, never into the walls
    people = _wall_of_people()
    gaps = np.linalg.norm(poses[:, None, :2] - people.trajs[None, :, 0, 0], axis=-1).min(axis=1)
    assert gaps.min() > 0.6 + 0.25
    assert np.abs(poses[:, 1]).max() < 1.5 - 0.6
    assert modes[-1] == "deadlock"  # still blocked 12 s after the stall began
    # the same planner without recovery stands still and never says why
    off, off_poses = _drive_blocked(SamplingPlanner(PlannerConfig(recovery=RecoveryConfig(enabled=False))), 20.0)
    assert {p.mode for p in off} == {"track"}
    assert off_poses[:, 0].min() >= -1e-9


def test_a_fresh_episode_forgets_the_stall():
    planner = SamplingPlanner()
    _recover_in_place(planner, np.array([0.0, 0.0, np.pi]), route_yaw=0.0, seconds=5.0)
    planner.reset(None, 0)
    plans = _recover_in_place(planner, np.array([0.0, 0.0, np.pi]), route_yaw=0.0, seconds=1.0)
    assert {p.mode for p in plans} == {"track"}


def test_recovery_config_is_checked():
    with pytest.raises(ValueError, match="deadlock_time"):
        RecoveryConfig(stuck_time=5.0, deadlock_time=2.0)
    with pytest.raises(ValueError, match="reverse_speed"):
        RecoveryConfig(reverse_speed=0.0)


def test_a_scenario_too_short_for_its_path_is_refused_with_the_figures():
    costmap = CostToGo.build(Obstacles.empty(), (10.0, 0.0), (-5.0, 15.0, -5.0, 5.0), resolution=0.1)
    sc = replace(load_scenario("default"), duration=5.0, source="short.toml")
    with pytest.raises(ValueError, match=r"short\.toml: duration: 5 s is too short .* 10\.0 m, 8\.3 s"):
        check_reachable(sc, costmap, (0.0, 0.0), 1.2)
    check_reachable(replace(sc, duration=9.0), costmap, (0.0, 0.0), 1.2)


def test_a_goal_walled_off_is_refused():
    ring = Obstacles(np.zeros((0, 5)), np.array([[10.0, 0.0, 1.0]]))
    costmap = CostToGo.build(ring, (10.0, 0.0), (-5.0, 15.0, -5.0, 5.0), resolution=0.1)
    sc = replace(load_scenario("default"), source="walled.toml")
    with pytest.raises(ValueError, match=r"walled\.toml: robot\.goal: .* cannot be reached"):
        check_reachable(sc, costmap, (0.0, 0.0), 1.2)


def test_every_shipped_scenario_leaves_time_to_reach_its_goal():
    from simval.loop import ClosedLoop, LoopConfig
    from simval.sweep.spec import SCENARIOS_DIR

    for path in sorted(SCENARIOS_DIR.glob("*.toml")):
        with ClosedLoop(load_scenario(path.stem), LoopConfig(sensors=False)) as loop:  # the check runs here
            assert loop.costmap is not None


def _two_stopped_cars(gap=2.0):
    """Two cars standing across a walled corridor (y in +-3.2 m) at x = 3 m, ``gap`` m apart: wide enough for the
    robot (1.2 m) with a tight margin, closed with the discomfort margin. Tracks (world frame) and their forecast."""
    half_l, half_w = 1.1, 0.9
    cy = gap / 2 + half_l
    boxes = np.array(
        [
            [3.0, -cy, 0.75, 2 * half_l, 2 * half_w, 1.5, np.pi / 2],
            [3.0, cy, 0.75, 2 * half_l, 2 * half_w, 1.5, np.pi / 2],
        ]
    )
    from perception.core.types import Tracks

    tracks = Tracks(boxes, np.array([1, 2]), np.array([1, 1]), np.ones(2), np.zeros((2, 3)))
    trajs = np.repeat(boxes[:, None, None, :2], 13, axis=2)
    forecast = AgentForecast(
        trajs, np.ones((2, 1)), np.array([[half_l, half_w]] * 2), boxes[:, 6], np.ones(2, np.int64), 0.1
    )
    walls = Obstacles(np.array([[3.0, 3.4, 10.0, 0.2, 0.0], [3.0, -3.4, 10.0, 0.2, 0.0]]), np.zeros((0, 3)))
    return tracks, forecast, walls


def test_after_a_while_stuck_the_robot_squeezes_between_two_stopped_cars():
    from perception.core.types import Predictions
    from simval.planner.api import Observation, RobotState
    from simval.planner.costmap import standing_blockers

    tracks, forecast, walls = _two_stopped_cars()
    goal = np.array([9.0, 0.0])
    base = CostToGo.build(walls, goal, (-4.0, 12.0, -4.0, 4.0), resolution=0.1, inflation=0.6)
    pose, vel = np.array([0.0, 0.0, 0.0]), (0.0, 0.0)
    planner = SamplingPlanner()
    modes, poses = [], []
    for i in range(400):
        xy = pose[:2]
        local = base.with_blockers(standing_blockers(tracks, xy), xy, 6.0, 0.6 + 0.5)  # as the loop builds it
        obs = Observation(
            i * 0.1, RobotState(*pose, *vel), goal, tracks, Predictions(), forecast, local, walls, 0.5, 0.6
        )
        plan = planner.plan(obs)
        pose = rollout(pose, np.array([plan.v]), np.array([plan.omega]), 1, 0.1)[0, -1]
        vel = (plan.v, plan.omega)
        modes.append(plan.mode)
        poses.append(pose)
        if planner.reached(pose, goal):
            break
    poses = np.array(poses)
    assert planner.reached(pose, goal)
    first = modes.index("replan")
    r = planner.config.recovery
    assert first * 0.1 >= r.stuck_time + r.replan_time - 0.5  # only once stuck for a while
    # through the gap, never touching a car: the robot's circle against the car boxes
    from simval.planner.obstacles import rect_distance

    rects = np.stack(
        [tracks.boxes[:, 0], tracks.boxes[:, 1], tracks.boxes[:, 3] / 2, tracks.boxes[:, 4] / 2, tracks.boxes[:, 6]], 1
    )
    assert rect_distance(poses[:, :2], rects).min() > 0.6


def test_simval_run_refuses_a_scenario_too_short_with_exit_2(tmp_path, capsys):
    from simval.cli import main
    from simval.sweep.spec import SCENARIOS_DIR

    text = (SCENARIOS_DIR / "default.toml").read_text().replace("duration = 40.0", "duration = 5.0", 1)
    assert "duration = 5.0" in text
    short = tmp_path / "short.toml"
    short.write_text(text)
    rc = main(["run", str(short), "--no-sensors", "--no-record", "--out", str(tmp_path / "out")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "short.toml: duration: 5 s is too short" in err and "30.2 s at 1.2 m/s" in err
