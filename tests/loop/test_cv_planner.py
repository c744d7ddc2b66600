"""The constant-velocity baseline: the sampling planner with the tracks extrapolated instead of the predictions."""

import numpy as np

from perception.core.types import Predictions, Tracks
from simval.planner import ConstantVelocityPlanner, CostToGo, load_planner
from simval.planner.api import Observation, RobotState
from simval.planner.constant_velocity import cv_forecast
from simval.world.social_force import Obstacles


def _tracks():
    boxes = np.array([[3.0, 1.0, 0.9, 0.6, 0.5, 1.7, 0.2], [-2.0, 4.0, 0.9, 4.5, 1.9, 1.5, 1.0]])
    vel = np.array([[0.0, -1.0, 0.0], [2.0, 0.5, 0.0]])
    return Tracks(boxes, np.array([4, 9]), np.array([0, 1]), np.ones(2), vel)


def test_cv_forecast_moves_every_track_with_its_velocity():
    f = cv_forecast(_tracks(), steps=12, dt=0.1)
    assert f.trajs.shape == (2, 1, 13, 2)
    np.testing.assert_allclose(f.trajs[:, 0, 0], [[3.0, 1.0], [-2.0, 4.0]])
    np.testing.assert_allclose(f.trajs[:, 0, 12], [[3.0, 1.0 - 1.2], [-2.0 + 2.4, 4.0 + 0.6]])
    np.testing.assert_allclose(f.scores, 1.0)
    np.testing.assert_allclose(f.half_sizes, [[0.3, 0.25], [2.25, 0.95]])
    assert len(cv_forecast(Tracks(), 12, 0.1)) == 0


def test_the_cv_planner_plans_against_its_own_forecast_not_the_predictions():
    tracks = _tracks()
    # predictions that put both agents far away: the CV planner must not use them
    far = np.full((2, 3, 8, 2), 100.0)
    preds = Predictions(np.array([4, 9]), np.array([0, 1]), far, np.full((2, 3), 1 / 3), dt=0.2)
    seen = {}

    class Spy(ConstantVelocityPlanner):
        def plan_motion(self, pose, velocity, goal, forecast=None, obstacles=None, costmap=None, **kw):
            seen["forecast"] = forecast
            return super().plan_motion(pose, velocity, goal, forecast, obstacles, costmap, **kw)

    goal = np.array([10.0, 0.0])
    obs = Observation(
        time=0.0,
        robot=RobotState(0.0, 0.0, 0.0, 0.0, 0.0),
        goal=goal,
        tracks=tracks,
        predictions=preds,
        forecast=None,
        cost_to_go=CostToGo.build(Obstacles.empty(), goal, (-5.0, 15.0, -8.0, 8.0)),
        obstacles=Obstacles.empty(),
        goal_tolerance=0.5,
        robot_radius=0.6,
    )
    Spy().plan(obs)
    f = seen["forecast"]
    assert f.trajs.shape == (2, 1, 9, 2) and f.dt == 0.2  # the predictor's horizon and step
    np.testing.assert_allclose(f.trajs, cv_forecast(tracks, 8, 0.2).trajs)
    assert isinstance(load_planner("simval.planner:ConstantVelocityPlanner"), ConstantVelocityPlanner)
