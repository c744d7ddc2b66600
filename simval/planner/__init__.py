"""Baseline avoidance planner of the closed loop: a sampling planner that consumes predicted trajectories."""

from simval.planner.costmap import CostToGo
from simval.planner.forecast import AgentForecast, forecast_from
from simval.planner.obstacles import obstacle_distance
from simval.planner.sampling import Plan, PlannerConfig, SamplingPlanner

__all__ = [
    "AgentForecast",
    "CostToGo",
    "Plan",
    "PlannerConfig",
    "SamplingPlanner",
    "forecast_from",
    "obstacle_distance",
]
