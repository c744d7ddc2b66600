"""Planners of the closed loop: the plug-in protocol (``simval.planner.api``) and the built-in sampling planner that
consumes predicted trajectories."""

from simval.planner.api import Command, Observation, Planner, RobotState
from simval.planner.costmap import CostToGo
from simval.planner.forecast import AgentForecast, forecast_from
from simval.planner.load import DEFAULT_PLANNER, load_planner, planner_class
from simval.planner.obstacles import obstacle_distance
from simval.planner.sampling import Plan, PlannerConfig, SamplingPlanner

__all__ = [
    "DEFAULT_PLANNER",
    "AgentForecast",
    "Command",
    "CostToGo",
    "Observation",
    "Plan",
    "Planner",
    "PlannerConfig",
    "RobotState",
    "SamplingPlanner",
    "forecast_from",
    "load_planner",
    "obstacle_distance",
    "planner_class",
]
