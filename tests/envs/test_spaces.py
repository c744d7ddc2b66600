"""Observation spaces: bounded, float32 (or MultiBinary / uint8), values clipped into them, classes one-hot."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.wrappers import FlattenObservation

from perception.core.classes import ObjectClass
from perception.core.types import Frame, Predictions, Tracks
from perception.pipeline import PipelineOutput, StageTimes
from simval.envs.observations import (
    RELATIVE_LIMIT,
    WORLD_LIMIT,
    LidarObservation,
    PredictionObservation,
    RobotObservation,
    TrackObservation,
)
from simval.envs.state import EnvState
from simval.envs.wheelchair import EnvConfig, WheelchairEnv


def _output(boxes=None, labels=(), trajs=None):
    boxes = np.zeros((0, 7)) if boxes is None else boxes
    trajs = np.zeros((0, 1, 1, 2)) if trajs is None else trajs
    n = len(boxes)
    ids = np.arange(n, dtype=np.int64)
    tracks = Tracks(np.asarray(boxes, float), ids, np.asarray(labels, np.int64), np.ones(n), np.zeros((n, 3)))
    k = trajs.shape[1]
    preds = Predictions(ids, np.asarray(labels, np.int64), np.asarray(trajs, float), np.full((n, k), 1.0 / k), 0.1)
    return PipelineOutput(None, tracks, preds, StageTimes())


def _state(robot=(0.0, 0.0, 0.0, 0.0, 0.0), goal=(5.0, 0.0), output=None, points=None):
    frame = Frame(np.zeros((0, 5), np.float32) if points is None else points)
    return EnvState(np.array(robot, float), np.array(goal, float), frame, output or _output(), 3, 1)


def test_every_space_of_a_sensor_env_is_bounded_and_flattens_to_float32():
    env = WheelchairEnv(EnvConfig(scenario="default", lidar_points=64, camera=True))
    for key, space in env.observation_space.spaces.items():
        assert isinstance(space, spaces.Box | spaces.MultiBinary), key
        if isinstance(space, spaces.Box):
            assert space.dtype in (np.float32, np.uint8), key
            assert np.isfinite(space.low).all() and np.isfinite(space.high).all(), key
    flat = FlattenObservation(env)
    assert flat.observation_space.dtype == np.float32
    obs, _ = flat.reset(seed=0)
    assert obs.dtype == np.float32 and obs in flat.observation_space
    assert env.observation_space["lidar"].high[0].tolist() == [150.0, 150.0, 150.0, 1.0]  # the RS16's max range
    env.close()


def test_robot_and_goal_are_clipped_to_their_documented_bounds():
    obs_type = RobotObservation(max_speed=1.5, max_reverse=0.5, max_omega=1.2)
    box = spaces.Dict(obs_type.space())
    inside = obs_type.observe(_state(robot=(3.0, -2.0, 3 * math.pi, 0.7, -0.2), goal=(-1.0, -1.0)))
    np.testing.assert_allclose(inside["robot"], [3.0, -2.0, math.pi, 0.7, -0.2], atol=1e-6)  # yaw wrapped
    np.testing.assert_allclose(inside["goal"], [4.0, -1.0, math.hypot(4.0, 1.0)], atol=1e-5)  # heading -x
    far = obs_type.observe(_state(robot=(500.0, 0.0, 0.0, 2.0, 0.0), goal=(-500.0, 0.0)))
    assert far in box
    np.testing.assert_allclose(far["robot"][[0, 3]], [WORLD_LIMIT, 1.5])
    np.testing.assert_allclose(far["goal"], [-RELATIVE_LIMIT, 0.0, RELATIVE_LIMIT], rtol=1e-6)


def test_predictions_are_nearest_first_clipped_with_one_hot_classes():
    obs_type = PredictionObservation(max_agents=3, num_modes=2, pred_len=4)
    box = spaces.Dict(obs_type.space())
    boxes = np.zeros((4, 7))
    boxes[:, 0] = [9.0, 2.0, 5.0, 30.0]  # nearest first: 2, 5, 9 (the one at 30 m does not fit)
    labels = [ObjectClass.PEDESTRIAN, ObjectClass.CYCLIST, ObjectClass.CAR, ObjectClass.PEDESTRIAN]
    trajs = np.broadcast_to(boxes[:, None, None, :2], (4, 2, 4, 2)).copy()
    trajs[2, :, -1, 0] = 1e4  # a wild prediction of the car
    obs = obs_type.observe(_state(output=_output(boxes, labels, trajs)))
    assert obs in box
    np.testing.assert_allclose(obs["trajs"][:, 0, 0, 0], [2.0, 5.0, 9.0])
    assert obs["trajs"][1, 0, -1, 0] == pytest.approx(RELATIVE_LIMIT)
    np.testing.assert_array_equal(obs["classes"], [[0, 0, 1], [0, 1, 0], [1, 0, 0]])  # cyclist, car, pedestrian
    np.testing.assert_array_equal(obs["mask"], [1, 1, 1])
    empty = obs_type.observe(_state())
    assert empty in box and not empty["mask"].any() and not empty["classes"].any()


def test_tracked_agents_are_in_the_robot_frame_in_the_prediction_slots():
    boxes = np.zeros((3, 7))
    boxes[:, :2] = [[1.0, 4.0], [1.0, 1.0], [-9.0, 1.0]]  # nearest the robot at (1, 0) first: 1, 0, 2
    out = _output(boxes, [0, 0, 0], np.broadcast_to(boxes[:, None, None, :2], (3, 1, 2, 2)).copy())
    out.tracks.velocities[:] = [[0.0, 1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    state = _state(robot=(1.0, 0.0, math.pi / 2, 0.0, 0.0), output=out)  # facing +y: world +y is forward
    obs = TrackObservation(max_agents=2).observe(state)
    assert obs in spaces.Dict(TrackObservation(2).space())
    # slot 0: the agent at (1, 1) is 1 m ahead, moving at 2 m/s along world +x = the robot's right (-y)
    np.testing.assert_allclose(obs["agents"], [[1.0, 0.0, 0.0, -2.0], [4.0, 0.0, 1.0, 0.0]], atol=1e-6)
    preds = PredictionObservation(max_agents=2, num_modes=1, pred_len=2).observe(state)
    np.testing.assert_allclose(preds["trajs"][:, 0, 0], obs["agents"][:, :2], atol=1e-6)  # the same slots
    assert not TrackObservation(2).observe(_state())["agents"].any()


def test_lidar_points_are_sampled_deterministically_and_bounded():
    obs_type = LidarObservation(max_points=8, max_range=10.0)
    box = spaces.Dict(obs_type.space())
    pts = np.zeros((20, 5), np.float32)
    pts[:, 0] = np.arange(20)  # x up to 19 m, beyond the 10 m bound
    pts[:, 3] = 0.5
    a, b = obs_type.observe(_state(points=pts)), obs_type.observe(_state(points=pts))
    assert a in box and a["lidar_mask"].sum() == 8
    np.testing.assert_array_equal(a["lidar"], b["lidar"])
    assert a["lidar"][:, 0].max() == 10.0
    few = obs_type.observe(_state(points=pts[:3]))
    np.testing.assert_array_equal(few["lidar_mask"], [1, 1, 1, 0, 0, 0, 0, 0])


def test_classes_in_a_scene_are_one_hot(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(
        'map = "campus"\nduration = 5.0\n[robot]\nstart = [-16.0, 1.0, 0.0]\ngoal = [-10.0, 1.0]\n'
        '[[agents]]\nclass = "pedestrian"\nbehaviour = "stand"\npositions = [[-14.0, 3.0, 0.0]]\n'
        '[[agents]]\nclass = "car"\nbehaviour = "parked"\npositions = [[-16.0, -5.0, 0.0]]\n'
    )
    env = gym.make("simval/WheelchairPlaza-v0", scenario=str(p))
    obs, _ = env.reset(seed=0)
    for _ in range(3):  # tracks confirm after a few frames
        obs, *_ = env.step(np.zeros(2, np.float32))
    np.testing.assert_array_equal(obs["mask"][:3], [1, 1, 0])
    np.testing.assert_array_equal(obs["classes"][:2], [[1, 0, 0], [0, 1, 0]])  # the pedestrian is nearer
    env.close()
