"""The planner plug-in API: what a planner sees each control period and what it returns.

Any object with these two methods drives the robot in ``simval.loop.ClosedLoop``, ``simval run --planner`` and the
sweeps (``simval.sweep``); the built-in ``SamplingPlanner`` is one implementation::

    class Planner(Protocol):
        def reset(self, scenario: Scenario, seed: int) -> None: ...     # once per episode, before the first plan
        def plan(self, observation: Observation) -> Command: ...       # once per sensor frame (0.1 s)

``plan`` may return a ``Command`` (v, omega) or the richer ``simval.planner.Plan`` (the report then shows its
rollout, candidates and feasibility). Commands are clipped to the wheelchair's limits by the simulator. A planner is
loaded from ``module:Class`` or ``path/to/file.py:Class`` (``load_planner``) and built with no arguments: a planner
that needs settings reads them in its ``__init__`` (defaults) or in ``reset`` (from the scenario).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from perception.core.types import Predictions, Tracks
from simval.planner.costmap import CostToGo
from simval.planner.forecast import AgentForecast
from simval.world.social_force import Obstacles

if TYPE_CHECKING:
    from simval.world.scenario import Scenario


AGENT_PREFIX = "agent:"  # a planner named agent:PATH.zip is a trained policy (``simval.planner.agent``)


@dataclass(frozen=True)
class RobotState:
    """The wheelchair at the frame's time, world frame."""

    x: float  # m
    y: float  # m
    yaw: float  # rad, heading about +z from +x
    v: float  # m/s, current forward speed command
    omega: float  # rad/s, current turn rate command

    @property
    def pose(self) -> np.ndarray:
        """(3,) x, y, yaw."""
        return np.array([self.x, self.y, self.yaw])

    @property
    def velocity(self) -> np.ndarray:
        """(2,) v, omega."""
        return np.array([self.v, self.omega])


@dataclass(frozen=True)
class Observation:
    """Everything a planner is given in one control period (world frame, SI units)."""

    time: float  # s since the episode's start
    robot: RobotState
    goal: np.ndarray  # (2,) world xy, m
    tracks: Tracks  # confirmed tracks of the perception pipeline (boxes, ids, classes, velocities)
    predictions: Predictions  # their predicted futures: trajs (M, K, T, 2), scores (M, K), dt
    forecast: AgentForecast  # tracks joined with predictions, step 0 = now (what the sampling planner consumes)
    cost_to_go: CostToGo  # m to the goal around the map's obstacles and the standing agents near the robot
    obstacles: Obstacles  # the map's static footprints (boxes, circles)
    goal_tolerance: float  # m, the episode counts the goal reached within this distance
    robot_radius: float  # m, circle around the robot's footprint used for clearances


@dataclass(frozen=True)
class Command:
    """A velocity command for the differential-drive base."""

    v: float  # m/s forward
    omega: float  # rad/s, counter-clockwise


@runtime_checkable
class Planner(Protocol):
    """The protocol every planner implements (see the module docstring)."""

    def reset(self, scenario: Scenario, seed: int) -> None: ...

    def plan(self, observation: Observation) -> Command: ...
