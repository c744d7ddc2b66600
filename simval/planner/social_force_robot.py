"""Social-force baseline planner: the wheelchair as one more social-force agent (Helbing and Molnar 1995).

Each control period the robot's holonomic velocity ``v`` (its actual one, ``v (cos yaw, sin yaw)``) is integrated
over one period, ``u = cap(v + dt F)``, under the sum of the forces the pedestrians of the world feel
(``simval.world.social_force``, reused as it is):

- the desired force ``(v0 e - v) / tau`` with ``e`` the cost-to-go's descent at the robot (straight at the goal
  within ``approach_distance``) and ``v0`` the preferred speed (``simval.planner.orca.preferred_velocity``, with its
  ``descent_direction``);
- the social force of Moussaid et al. (2009), the pedestrians' form of the repulsion, from every tracked agent at its
  current position and velocity; long agents push from several points (the disc centres of
  ``simval.planner.orca.agent_discs``: two along a car, three along a cyclist), as the walkers see the path followers;
- the obstacle force ``exp(-(d - r) / sigma)`` of the map's boxes and circles, with ``r`` the robot's radius.

``u`` becomes a (v, omega) command with ``simval.planner.orca.unicycle_command``, as for ORCA.

What differs from a pedestrian: the robot's radius (0.6 m) is larger than the pedestrian's the model was fitted with
(``SocialForceConfig.radius``, 0.35 m). The social force depends on the centre distance only, so each source is moved
towards the robot by the difference, ``robot_radius - pedestrian_radius`` (0.25 m; never closer than 1 cm): the
force at a given gap between the bodies is the one two pedestrians feel at that gap. The obstacle force measures the
gap from the robot's own radius. Parked cars (tracks inside a static obstacle) push through their footprint only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from simval.planner.api import Command, Observation
from simval.planner.orca import GoalApproach, UnicycleLimits, preferred_velocity, track_discs, unicycle_command
from simval.world.social_force import Obstacles, SocialForceConfig, desired_force, obstacle_force, social_force


@dataclass(frozen=True)
class SocialForceRobotConfig:
    robot_radius: float = 0.6  # m, circle around the 1.1 x 0.65 m footprint (as PlannerConfig)
    pedestrian_radius: float = 0.35  # m, the radius the social force was fitted for (SocialForceConfig.radius)
    tau: float = 0.5  # s, relaxation time of the desired force
    social_factor: float = 5.1  # m/s^2, strength of the agents' social force (PySocialForce's)
    obstacle_factor: float = 10.0  # m/s^2, strength of the obstacle force at contact
    obstacle_sigma: float = 0.2  # m, decay length of the obstacle force
    obstacle_threshold: float = 3.0  # m beyond the robot's radius, obstacles farther exert nothing
    approach: GoalApproach = field(default_factory=GoalApproach)  # the desired velocity towards the goal
    unicycle: UnicycleLimits = field(default_factory=UnicycleLimits)  # limits of the (v, omega) command

    @property
    def v_max(self) -> float:
        """m/s, the preferred speed and the cap of the integrated velocity."""
        return self.unicycle.v_max

    @property
    def social(self) -> SocialForceConfig:
        """The world's social-force parameters with the robot's relaxation time, strengths and radius."""
        return replace(
            SocialForceConfig(),
            radius=self.robot_radius,
            tau=self.tau,
            social_factor=self.social_factor,
            obstacle_factor=self.obstacle_factor,
            obstacle_sigma=self.obstacle_sigma,
            obstacle_threshold=self.obstacle_threshold,
        )


def shifted_sources(position: np.ndarray, sources: np.ndarray, shift: float) -> np.ndarray:
    """(M, 2) source positions moved ``shift`` m towards ``position`` (2,), never closer to it than 1 cm."""
    d = position[None] - sources  # (M, 2)
    dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    step = np.clip(np.minimum(shift, dist - 0.01), 0.0, None)
    return sources + d * (step / dist)[:, None]


def social_force_velocity(
    position,
    velocity,
    preferred,
    source_positions: np.ndarray,
    source_velocities: np.ndarray,
    obstacles: Obstacles | None = None,
    config: SocialForceRobotConfig | None = None,
) -> np.ndarray:
    """(2,) the robot's holonomic velocity after one control period under the social forces: at ``position`` (2,)
    moving at ``velocity`` (2,), preferring ``preferred`` (2,), among agents at (M, 2) ``source_positions`` moving at
    (M, 2) ``source_velocities``, beside the static ``obstacles``. Its speed is capped at ``v_max``."""
    c = config or SocialForceRobotConfig()
    sf = c.social
    pos = np.asarray(position, dtype=np.float64).reshape(1, 2)
    vel = np.asarray(velocity, dtype=np.float64).reshape(1, 2)
    pref = np.asarray(preferred, dtype=np.float64)
    speed = float(np.hypot(*pref))
    e = pref / speed if speed > 1e-9 else np.zeros(2)
    # a goal one metre along the preferred direction (beyond the goal threshold), at the preferred speed
    force = desired_force(sf, pos, vel, pos + e, np.array([speed]))
    src = np.asarray(source_positions, dtype=np.float64).reshape(-1, 2)
    if len(src):
        src = shifted_sources(pos[0], src, c.robot_radius - c.pedestrian_radius)
        src_vel = np.asarray(source_velocities, dtype=np.float64).reshape(-1, 2)
        force = force + social_force(sf, pos, vel, src, src_vel)
    if obstacles is not None:
        force = force + obstacle_force(sf, pos, obstacles)
    u = vel[0] + c.unicycle.control_period * force[0]
    norm = float(np.hypot(*u))
    return u * (c.v_max / norm) if norm > c.v_max else u


class SocialForceRobot:
    """The social-force robot (``simval.planner.api.Planner``). Keeps no state between periods except ``last`` (the
    latest holonomic velocity, for inspection)."""

    def __init__(self, config: SocialForceRobotConfig | None = None):
        self.config = config or SocialForceRobotConfig()
        self.last: np.ndarray | None = None

    def reset(self, scenario, seed: int) -> None:
        self.last = None

    def plan(self, observation: Observation) -> Command:
        c, o = self.config, observation
        r = o.robot
        velocity = r.v * np.array([math.cos(r.yaw), math.sin(r.yaw)])
        preferred = preferred_velocity(o, c.v_max, c.approach)
        discs = track_discs(o.tracks, o.obstacles)
        self.last = social_force_velocity(
            (r.x, r.y), velocity, preferred, discs.centres, discs.velocities, o.obstacles, c
        )
        v, omega = unicycle_command(self.last, r.yaw, r.v, r.omega, c.unicycle)
        return Command(v, omega)
