"""Planners of the closed loop: the plug-in protocol (``simval.planner.api``), the built-in sampling planner that
consumes predicted trajectories, and baselines through the same protocol: the sampling planner on constant-velocity
forecasts (``ConstantVelocityPlanner``), ORCA (``OrcaPlanner``) and a social-force robot (``SocialForceRobot``); a
trained policy is ``agent:PATH`` (``simval.planner.agent``)."""

from simval.planner.api import Command, Observation, Planner, RobotState
from simval.planner.constant_velocity import ConstantVelocityPlanner
from simval.planner.costmap import CostToGo
from simval.planner.forecast import AgentForecast, forecast_from
from simval.planner.load import DEFAULT_PLANNER, load_planner, planner_class
from simval.planner.obstacles import obstacle_distance
from simval.planner.orca import GoalApproach, OrcaConfig, OrcaPlanner, UnicycleLimits
from simval.planner.sampling import Plan, PlannerConfig, RecoveryConfig, SamplingPlanner
from simval.planner.social_force_robot import SocialForceRobot, SocialForceRobotConfig

__all__ = [
    "DEFAULT_PLANNER",
    "GoalApproach",
    "AgentForecast",
    "Command",
    "ConstantVelocityPlanner",
    "CostToGo",
    "Observation",
    "OrcaConfig",
    "OrcaPlanner",
    "Plan",
    "Planner",
    "PlannerConfig",
    "RecoveryConfig",
    "RobotState",
    "SamplingPlanner",
    "SocialForceRobot",
    "SocialForceRobotConfig",
    "UnicycleLimits",
    "forecast_from",
    "load_planner",
    "obstacle_distance",
    "planner_class",
]
