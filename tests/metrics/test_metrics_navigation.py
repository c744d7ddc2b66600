import numpy as np
import pytest

from simval.metrics.navigation import NavigationConfig, navigation_metrics, summarize_navigation

CFG = NavigationConfig(goal_radius=0.3, robot_radius=0.3, agent_radius=0.3, discomfort_distance=0.2)


def straight_run(n=101, agent_y=2.0):
    t = np.linspace(0, 10, n)  # 0.1 s steps
    robot = np.c_[np.linspace(0, 10, n), np.zeros(n)]
    agents = np.zeros((n, 1, 2))
    agents[:, 0, 0] = 5.0
    agents[:, 0, 1] = agent_y
    return t, robot, agents


def test_clear_run_reaches_goal():
    t, robot, agents = straight_run()
    r = navigation_metrics(t, robot, agents, [10.0, 0.0], CFG)
    assert r.success and r.reached_goal and r.collision_count == 0
    assert r.time_to_goal == pytest.approx(9.7)  # within 0.3 m of the goal at x = 9.7
    assert r.path_length == pytest.approx(9.7)
    assert r.min_separation == pytest.approx(2.0 - 0.6)
    assert r.discomfort_time == 0.0


def test_collision_and_discomfort_from_geometry():
    t, robot, agents = straight_run(agent_y=0.5)  # centre distance 0.5 < 0.6: overlap while passing
    r = navigation_metrics(t, robot, agents, [10.0, 0.0], CFG)
    assert r.collision_count == 1 and not r.success and r.reached_goal
    assert r.min_separation == pytest.approx(-0.1)
    # clearance < 0.2 while |x - 5| < sqrt(0.8^2 - 0.5^2) = 0.6245: x in 4.4 .. 5.6 -> 13 samples of 0.1 s
    assert r.discomfort_time == pytest.approx(1.3)
    assert r.collision_rate == pytest.approx(1 / (10 / 60))


def test_simulator_collision_flags_and_absent_agents():
    t, robot, agents = straight_run()
    agents[:50] = np.nan  # the agent appears half way
    flags = np.zeros(len(t), bool)
    flags[[10, 11, 12, 40]] = True  # two contacts
    r = navigation_metrics(t, robot, agents, [10.0, 0.0], CFG, collisions=flags)
    assert r.collision_count == 2 and not r.success
    assert r.min_separation == pytest.approx(1.4)


def test_goal_not_reached_within_time_limit():
    t, robot, agents = straight_run()
    r = navigation_metrics(t, robot, agents, [10.0, 0.0], NavigationConfig(time_limit=5.0))
    assert not r.reached_goal and np.isnan(r.time_to_goal) and r.path_length == pytest.approx(10.0)
    s = summarize_navigation([r, navigation_metrics(t, robot, agents, [10.0, 0.0], CFG)])
    assert s["success_rate"] == 0.5 and s["time_to_goal"] == pytest.approx(9.7)


def test_bad_input():
    t, robot, agents = straight_run()
    with pytest.raises(ValueError, match="times: must increase strictly"):
        navigation_metrics(t[::-1], robot, agents, [0, 0])
    with pytest.raises(ValueError, match=r"agents_xy: expected shape \(101, A, 2\)"):
        navigation_metrics(t, robot, agents[:, :, :1], [0, 0])
    with pytest.raises(ValueError, match="robot_xy: expected finite"):
        navigation_metrics(t, robot * np.nan, agents, [0, 0])
    with pytest.raises(ValueError, match="no episodes"):
        summarize_navigation([])
