"""The simulated world: scenario files, MjSpec scene assembly, agent behaviours, the wheelchair and ground truth."""

from simval.world.robot import DiffDrive, WheelchairConfig, mount_matrix
from simval.world.scenario import AgentGroup, Behaviour, Region, RobotSpec, Scenario, load_scenario, parse_scenario
from simval.world.simulation import Simulation
from simval.world.world import ROBOT_ID, STATIC_ID, AgentInfo, CollisionEvent, World

__all__ = [
    "AgentGroup",
    "AgentInfo",
    "Behaviour",
    "CollisionEvent",
    "DiffDrive",
    "ROBOT_ID",
    "Region",
    "RobotSpec",
    "STATIC_ID",
    "Scenario",
    "Simulation",
    "WheelchairConfig",
    "World",
    "load_scenario",
    "mount_matrix",
    "parse_scenario",
]
