"""Gymnasium environment: the wheelchair in a simulated scenario, observing the predicted trajectories of the agents.

Each step applies the action for one sensor frame (0.1 s at the scenarios' 10 Hz), runs the perception pipeline
(``oracle`` by default: truth boxes into the tracker and predictor) and returns a Dict observation (``observations``).
The action is normalised, (2,) in [-1, 1]: ``a[0]`` scales the speed (1: ``max_speed`` 1.5 m/s forward, -1:
``max_reverse`` 0.5 m/s backward, 0: stop), ``a[1]`` the turn rate (+-1: +-``max_omega`` 1.2 rad/s, + to the left);
``info["command"]`` is the (v m/s, omega rad/s) applied.
Reward terms (``info["reward_terms"]``): ``progress`` (metres of cost-to-go gained around the static obstacles),
``goal`` (on arrival), ``collision`` (a new contact with an agent or an obstacle), ``discomfort`` (per second with a
true clearance below ``discomfort_distance``) and ``intrusion`` (score-weighted intrusion of the robot's position into
the agents' predicted positions over the horizon, as the planner's cost). The episode terminates at the goal or on a
collision and is truncated after the scenario's duration (or ``max_steps``); a step after either raises
``gymnasium.error.ResetNeeded`` until ``reset()``. ``info["is_success"]``: the goal reached without a collision;
the last step of an episode adds ``info["episode_stats"]`` (``EpisodeStats``).

``reset(seed=...)`` seeds ``self.np_random``; the world's seed (agents' draws) comes from it and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from perception.pipeline import PerceptionMode, Pipeline, PipelineConfig
from simval.envs.actions import command_from_action
from simval.envs.observations import (
    CameraObservation,
    LidarObservation,
    PredictionObservation,
    RobotObservation,
    TrackObservation,
)
from simval.envs.render import bev_image
from simval.envs.state import EnvState
from simval.loop import ClosedLoop, LoopConfig, build_pipeline
from simval.planner import PlannerConfig, forecast_from
from simval.planner.costmap import UNREACHABLE
from simval.planner.obstacles import rect_distance
from simval.planner.sampling import agent_clearance, intrusion_cost, near_agents
from simval.world import WheelchairConfig, load_scenario


@dataclass(frozen=True)
class RewardConfig:
    progress: float = 1.0  # per metre of cost-to-go gained
    goal: float = 10.0  # on reaching the goal
    collision: float = -10.0  # on a new contact
    discomfort: float = -1.0  # per second with a true clearance below discomfort_distance
    intrusion: float = -0.5  # per unit of discounted expected intrusion into predicted positions
    discomfort_distance: float = 0.2  # m, CrowdNav's danger zone


@dataclass(frozen=True)
class EnvConfig:
    scenario: str = "crowd"  # scenario name in scenes/scenarios/ or a path
    perception: PipelineConfig = field(default_factory=PipelineConfig)
    max_agents: int = 8  # M, agents in the observation (nearest first)
    max_steps: int | None = None  # truncation; None: the scenario's duration
    lidar_points: int = 0  # > 0: observe this many LiDAR points (casts a sweep every step)
    camera: bool = False  # observe the front camera image (renders every step)
    render_size: int = 256  # px of render()
    reward: RewardConfig = field(default_factory=RewardConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # robot radius and intrusion cost shape

    def __post_init__(self):
        if self.max_agents < 1:
            raise ValueError(f"EnvConfig.max_agents must be >= 1, got {self.max_agents}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"EnvConfig.max_steps must be >= 1 or None, got {self.max_steps}")
        if self.lidar_points < 0:
            raise ValueError(f"EnvConfig.lidar_points must be >= 0, got {self.lidar_points}")
        if self.render_size < 16:
            raise ValueError(f"EnvConfig.render_size must be >= 16 px, got {self.render_size}")
        if self.perception.mode is PerceptionMode.FULL and not (self.lidar_points or self.camera):
            raise ValueError("EnvConfig: perception mode 'full' needs the sensors (lidar_points > 0 or camera)")


@dataclass(frozen=True)
class EpisodeStats:
    """``info["episode_stats"]`` on the last step of an episode (``asdict``)."""

    steps: int
    time: float  # s simulated
    reward: float  # sum of the step rewards
    reached_goal: bool
    collisions: int  # contact onsets
    path_length: float  # m driven
    min_clearance: float  # m, smallest true clearance (robot circle to agent box); inf with no agent present
    discomfort_time: float  # s with a true clearance below RewardConfig.discomfort_distance


class WheelchairEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides):
        self.config = cfg = replace(config or EnvConfig(), **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        if cfg.perception.model_agents is None:  # the observation holds max_agents: predict those with the model
            cfg = self.config = replace(cfg, perception=replace(cfg.perception, model_agents=cfg.max_agents))
        self.scenario = load_scenario(cfg.scenario)
        self.metadata = {**type(self).metadata, "render_fps": self.scenario.sensor_rate}  # one frame per step
        self.pipeline: Pipeline
        self.pipeline, self.notes = build_pipeline(cfg.perception)
        sensors = cfg.lidar_points > 0 or cfg.camera
        self.loop_config = LoopConfig(
            perception=cfg.perception,
            planner=cfg.planner,
            sensors=sensors,
            camera_every=1 if cfg.camera else 0,
            stop_at_goal=False,
            keep_points_every=0,
        )
        self.wheelchair = wc = WheelchairConfig()
        self.obs_types = [
            RobotObservation(wc.max_speed, wc.max_reverse, wc.max_omega),
            PredictionObservation(cfg.max_agents, cfg.perception.top_k, self.pipeline.pred_len),
            TrackObservation(cfg.max_agents),
        ]
        if cfg.lidar_points:
            from simval.sensors.rig import SensorRigConfig

            self.obs_types.append(LidarObservation(cfg.lidar_points, SensorRigConfig().lidar.max_range))
        if cfg.camera:
            from simval.sensors.camera import CameraConfig

            intr = CameraConfig().intrinsics
            self.obs_types.append(CameraObservation(intr.height, intr.width))
        self.observation_space = spaces.Dict({k: v for o in self.obs_types for k, v in o.space().items()})
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)  # normalised (v, omega): command_from_action
        self.max_steps = cfg.max_steps or self.scenario.num_frames
        self.loop: ClosedLoop | None = None
        self._costmaps: dict = {}  # cost-to-go maps, reused across resets
        self._ended = True  # no episode yet: step() needs a reset() first

    # ------------------------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.loop is not None:
            self.loop.close()
        self.world_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.loop = ClosedLoop(
            self.scenario, self.loop_config, seed=self.world_seed, pipeline=self.pipeline, costmaps=self._costmaps
        )
        self.steps = 0
        self._collisions_seen = 0
        self._return = self._path = self._discomfort_time = 0.0
        self.frame, self.truth, _, self.output, _ = self.loop.perceive()
        self._min_clearance = self._true_clearance()
        self._togo = self._cost_to_go(None)
        self._ended = False
        return self._observe(), self._info({}, 0.0, (0.0, 0.0), reached=False)

    def step(self, action):
        if self._ended:
            raise gym.error.ResetNeeded(
                "step() after the episode ended (terminated or truncated) or before the first reset(): call reset()"
            )
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            got = np.asarray(action).tolist()
            raise ValueError(f"action must be 2 finite numbers in [-1, 1] (speed, turn), got {got}")
        command = command_from_action(a, self.wheelchair)
        world = self.loop.world
        x0, y0 = world.robot.x, world.robot.y
        world.set_robot_command(*command)
        self.frame, self.truth, _, self.output, _ = self.loop.perceive()
        self.steps += 1
        rc = self.config.reward
        togo = self._cost_to_go(self._togo)
        new_collisions = len(world.collisions) - self._collisions_seen
        self._collisions_seen = len(world.collisions)
        reached = self.loop.at_goal()
        dt = self.scenario.frame_period
        clearance = self._true_clearance()
        uncomfortable = clearance < rc.discomfort_distance
        terms = {
            "progress": rc.progress * (self._togo - togo),
            "goal": rc.goal * float(reached),
            "collision": rc.collision * float(new_collisions > 0),
            "discomfort": rc.discomfort * dt * float(uncomfortable),
            "intrusion": rc.intrusion * self._intrusion(),
        }
        self._togo = togo
        reward = float(sum(terms.values()))
        self._return += reward
        self._path += math.hypot(world.robot.x - x0, world.robot.y - y0)
        self._min_clearance = min(self._min_clearance, clearance)
        self._discomfort_time += dt * float(uncomfortable)
        terminated = reached or new_collisions > 0
        truncated = not terminated and self.steps >= self.max_steps
        self._ended = terminated or truncated
        return self._observe(), reward, terminated, truncated, self._info(terms, reward, command, reached)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the environment with render_mode='rgb_array'")
            return None
        if self.loop is None:
            raise gym.error.ResetNeeded("render() before the first reset(): call reset()")
        w = self.loop.world
        return bev_image(
            np.array([w.robot.x, w.robot.y, w.robot.yaw]),
            self.loop.goal,
            w.obstacles,
            self.truth,
            self.output.predictions,
            size=self.config.render_size,
            robot_radius=self.config.planner.robot_radius,
        )

    def close(self):
        if self.loop is not None:
            self.loop.close()
            self.loop = None
        self._ended = True

    # ------------------------------------------------------------------------------------------------ internals
    def _state(self) -> EnvState:
        r = self.loop.world.robot
        return EnvState(
            robot=np.array([r.x, r.y, r.yaw, r.v, r.omega]),
            goal=self.loop.goal.copy(),
            frame=self.frame,
            output=self.output,
            world_seed=self.world_seed,
            step=self.steps,
        )

    def _observe(self) -> dict[str, np.ndarray]:
        state = self._state()
        obs: dict[str, np.ndarray] = {}
        for o in self.obs_types:
            obs.update(o.observe(state))
        return obs

    def _info(self, terms: dict, reward: float, command: tuple[float, float], reached: bool) -> dict:
        """Deterministic values only (per-stage timings: ``self.output.times``)."""
        w = self.loop.world
        info = {
            "reward_terms": dict(terms),
            "command": np.array(command),  # (v m/s, omega rad/s) applied
            "time": float(w.time),
            "collisions": len(w.collisions),
            "distance_to_goal": float(np.hypot(*(self.loop.goal - [w.robot.x, w.robot.y]))),
            "is_success": bool(reached and not w.collisions),
        }
        if self._ended:
            stats = EpisodeStats(
                steps=self.steps,
                time=float(w.time),
                reward=self._return,
                reached_goal=bool(reached),
                collisions=len(w.collisions),
                path_length=self._path,
                min_clearance=self._min_clearance,
                discomfort_time=self._discomfort_time,
            )
            info["episode_stats"] = asdict(stats)
        return info

    def _cost_to_go(self, last: float | None) -> float:
        """m to the goal around the static obstacles. Inside a cell the map blocks (within the robot's radius of an
        obstacle, where a wall-hugging robot can be) ``last`` is kept (when given), so ``progress`` is 0 there
        instead of a jump of ``UNREACHABLE`` (1e6 m) into and out of it."""
        r = self.loop.world.robot
        togo = float(self.loop.costmap(np.array([r.x, r.y])))
        return last if togo >= UNREACHABLE and last is not None else togo

    def _true_clearance(self) -> float:
        """m between the robot's circle and the nearest true agent box."""
        bw = self.truth.boxes_world
        if not len(bw):
            return float("inf")
        r = self.loop.world.robot
        rects = np.stack([bw[:, 0], bw[:, 1], bw[:, 3] / 2, bw[:, 4] / 2, bw[:, 6]], axis=1)
        return float(rect_distance(np.array([r.x, r.y]), rects).min() - self.config.planner.robot_radius)

    def _intrusion(self) -> float:
        """Discounted score-weighted intrusion of the robot's current position into the predicted positions."""
        pc = self.config.planner
        r = self.loop.world.robot
        f = forecast_from(self.output.tracks, self.output.predictions)
        f = near_agents(f, np.array([r.x, r.y]), pc.robot_radius + pc.discomfort_distance)  # the others add 0
        if not len(f):
            return 0.0
        times = np.arange(f.trajs.shape[2]) * f.dt
        xy = np.broadcast_to(np.array([r.x, r.y]), (1, len(times), 2))
        clear = agent_clearance(xy, f, times, pc.robot_radius)  # (1, M, K, T)
        weights = pc.time_discount**times * f.dt
        return float(intrusion_cost(clear, f.scores, weights, pc.discomfort_distance)[0])
