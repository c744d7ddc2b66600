"""ORCA baseline planner: optimal reciprocal collision avoidance for the differential-drive wheelchair.

The algorithm is that of van den Berg, Guy, Lin and Manocha, "Reciprocal n-body collision avoidance" (ISRR 2011), as
the RVO2 library implements it: every neighbour contributes a half-plane of permitted velocities (its ORCA line), and
the new velocity is the one closest to the preferred velocity inside all half-planes and the speed disc
(``linear_program2``, a 2-D incremental linear program); when the half-planes leave nothing, the velocity that
minimises the largest violation of the agents' half-planes while keeping the obstacles' (``linear_program3``).

What differs from RVO2:

- Neighbours are the tracked agents, covered by discs: an agent's (l x w) box is split along its length into
  ``n = max(1, round(l / w))`` equal parts, each covered by the disc of its half diagonal (a walking pedestrian's
  0.86 x 0.64 m stride box: one disc of 0.54 m; a car: two discs of 1.3 m; a cyclist: three of 0.4 m). The discs enclose
  the box, so a velocity outside their velocity obstacles cannot touch it.
- Responsibility: the people do not run ORCA, they walk the social-force model (which the robot's presence pushes),
  so a walking pedestrian takes half of the avoidance as in ORCA (``responsibility_walking`` = 0.5): the robot's
  half-plane is shifted by half of ``u``. Cars and cyclists follow their paths and only brake, and standing agents do
  not move, so the robot takes all of it for them (``responsibility_vehicle`` = 1.0).
- Static obstacles (the map's boxes and circles, parked cars included) are not polygons of segments: each nearby
  obstacle gives one half-plane, the velocity obstacle (truncated at ``time_horizon_obstacle``, full responsibility)
  of the half-plane beyond the tangent line at the obstacle's nearest point: the speed towards that point may not
  exceed ``(d - r) / time_horizon_obstacle``. Boxes and circles are convex, so the tangent line separates the
  obstacle from the robot and keeping to the half-plane keeps the robot clear of the obstacle over the horizon. The
  same formula, continued below ``d = r``, asks for the speed away that restores the clearance within the horizon.
  Tracks whose centre lies inside an obstacle (parked cars) are left to their footprint.
- The robot is a unicycle: the holonomic ORCA velocity ``u`` becomes a (v, omega) command with ``unicycle_command``
  (turn towards ``u``, drive at ``|u| cos(error)``, turn in place when the error is large, acceleration limits per
  control period); the current velocity fed to ORCA is the robot's actual one, ``v (cos yaw, sin yaw)``.
- The preferred velocity follows the cost-to-go around the static map (``preferred_velocity``): towards the farthest
  visible point of its descent within 8 m rather than along the grid's 8-way heading, which zig-zags
  (``descent_direction``).

``linear_program`` solves one problem from (L, 2) line points and unit directions; ``orca_velocity`` is the whole
velocity choice as a pure function; ``OrcaPlanner`` is the ``simval.planner.api.Planner``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from perception.core.boxes import wrap_angle
from perception.core.classes import ObjectClass
from perception.core.types import Tracks
from simval.planner.api import Command, Observation
from simval.planner.costmap import UNREACHABLE, CostToGo, standing_blockers
from simval.planner.obstacles import obstacle_distance
from simval.world.social_force import Obstacles

EPSILON = 1e-9  # parallel-line test of the linear programs


# --- the unicycle ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class UnicycleLimits:
    """How a holonomic velocity becomes a (v, omega) command (``unicycle_command``)."""

    v_max: float = 1.2  # m/s, forward speed limit (the sampling planner's)
    v_min: float = 0.0  # m/s, slowest command (negative: reversing; the base allows -0.5)
    omega_max: float = 1.2  # rad/s
    accel: float = 1.0  # m/s^2, change of v reachable per second
    angular_accel: float = 2.0  # rad/s^2
    control_period: float = 0.1  # s, a new command every sensor frame
    heading_gain: float = 2.0  # 1/s, omega per rad of heading error (before the limits)
    turn_in_place: float = 1.2  # rad, heading errors beyond this are turned in place (v = 0)


def unicycle_command(u, yaw: float, v0: float, omega0: float, limits: UnicycleLimits) -> tuple[float, float]:
    """Holonomic velocity ``u`` (2,) world frame -> (v, omega) of a unicycle heading ``yaw`` at (v0, omega0) now.

    omega: ``heading_gain`` times the heading error, no faster than the rate from which the turn stops at the target
    (``sqrt(2 angular_accel |error|)``); v: ``|u| max(0, cos(error))``, 0 beyond ``turn_in_place``. With reversing
    allowed (``v_min < 0``), a ``u`` behind the robot no faster than ``-v_min`` is driven backwards instead (the error
    is then the rear's). Both then move from the current command by at most one control period of acceleration and
    are clipped to the limits."""
    c = limits
    ux, uy = float(u[0]), float(u[1])
    speed = math.hypot(ux, uy)
    if speed < 1e-6:
        v_des, w_des = 0.0, 0.0
    else:
        err = float(wrap_angle(math.atan2(uy, ux) - yaw))
        backward = c.v_min < 0.0 and math.cos(err) < 0.0 and speed <= -c.v_min
        if backward:
            err = float(wrap_angle(err - math.pi))
        rate = min(c.omega_max, c.heading_gain * abs(err), math.sqrt(2 * c.angular_accel * abs(err)))
        w_des = math.copysign(rate, err)
        v_des = 0.0 if abs(err) > c.turn_in_place else speed * max(0.0, math.cos(err))
        v_des = -v_des if backward else v_des
    dv, dw = c.accel * c.control_period, c.angular_accel * c.control_period
    v = min(max(v_des, v0 - dv), v0 + dv)
    omega = min(max(w_des, omega0 - dw), omega0 + dw)
    return min(max(v, c.v_min), c.v_max), min(max(omega, -c.omega_max), c.omega_max)


def descent_direction(
    cost_to_go: CostToGo, xy, lookahead: float = 8.0, blockers: Obstacles | None = None, clearance: float = 0.0
) -> np.ndarray:
    """(2,) unit direction towards the farthest point of the cost-to-go's descent from ``xy`` (followed for up to
    ``lookahead`` m) before the first that the robot cannot see: the straight line to it crosses a blocked cell or
    passes within ``clearance`` of one of the ``blockers``. ``lookahead`` 0: the map's own heading at ``xy``.

    The map's heading is that of the cheapest of the 8 neighbouring cells, so on a straight path that is not one of
    the 8 directions it alternates between two of them (and its 8-connected path lengths overestimate the distance by
    up to 8 %, which tilts any local descent towards the diagonals). Following that descent cell by cell and aiming
    at the farthest visible point of it (string pulling) gives the straight line in the open and cuts corners only as
    far as the blocked cells (the obstacles' inflation) and the blockers allow. A robot already too close to
    something sees past it until its line reaches a free point."""
    p = np.asarray(xy, dtype=np.float64)
    theta = float(cost_to_go.heading(p))
    heading = np.array([math.cos(theta), math.sin(theta)])
    if lookahead <= 0.0:
        return heading
    r = cost_to_go.resolution
    q = cost_to_go.origin + np.round((p - cost_to_go.origin) / r) * r  # the robot's cell centre
    path = [q]
    for _ in range(int(math.ceil(lookahead / r))):
        t = float(cost_to_go.heading(q))
        step = np.array([math.cos(t), math.sin(t)])
        q = q + r * step / max(abs(step[0]), abs(step[1]))  # to the neighbouring cell's centre
        if np.hypot(*(q - p)) > lookahead:
            break
        path.append(q)
    cost = cost_to_go(np.array(path))
    descending = np.flatnonzero(np.diff(cost) >= 0.0)  # the descent ends at the goal (or a local minimum)
    path = path[1 : 1 + (descending[0] if len(descending) else len(path))]
    if not path:
        return heading
    ends = np.array(path)  # (K, 2)
    samples = int(math.ceil(2.0 * lookahead / r)) + 1
    t = np.linspace(0.0, 1.0, samples)
    seg = p + t[None, :, None] * (ends - p)[:, None, :]  # (K, S, 2)
    free = cost_to_go(seg) < UNREACHABLE
    if blockers is not None and len(blockers):
        free &= obstacle_distance(blockers, seg) > clearance
    visible = ~(~free & (np.cumsum(free, axis=1) > 0)).any(axis=1)  # (K,)
    seen = int(np.argmin(visible)) if not visible.all() else len(visible)  # the path's points up to the first hidden
    if seen == 0:
        return heading
    e = ends[seen - 1] - p
    n = float(np.hypot(*e))
    return e / n if n > 1e-9 else heading


def planar_velocities(velocities, n: int) -> np.ndarray:
    """(n, 2) world-frame vx, vy of ``n`` tracks from their (n, 2) or (n, 3) velocities."""
    if n == 0:
        return np.zeros((0, 2))
    return np.asarray(velocities, dtype=np.float64).reshape(n, -1)[:, :2]


@dataclass(frozen=True)
class GoalApproach:
    """How a baseline heads for its goal (``preferred_velocity``; ORCA and the social-force robot share it)."""

    slow_down_distance: float = 1.5  # m, the preferred speed falls in proportion to the goal distance inside this
    approach_distance: float = 2.0  # m, within this the preferred velocity points straight at the goal
    lookahead: float = 8.0  # m of the cost-to-go's descent the robot aims along (0: the map's 8-way heading)


def preferred_velocity(
    observation: Observation,
    v_max: float,
    approach: GoalApproach | None = None,
    standing_speed: float = 0.3,
) -> np.ndarray:
    """(2,) m/s: ``v_max`` along the cost-to-go's descent at the robot (``descent_direction``, seeing past neither the
    map's obstacles nor the standing tracks by the robot's radius; straight at the goal within
    ``approach.approach_distance``), scaled by ``min(1, distance / approach.slow_down_distance)`` near the goal."""
    o, a = observation, approach or GoalApproach()
    p = np.array([o.robot.x, o.robot.y])
    to_goal = np.asarray(o.goal, dtype=np.float64) - p
    dist = float(np.hypot(*to_goal))
    if dist <= 1e-9:
        return np.zeros(2)
    if dist < a.approach_distance:
        e = to_goal / dist
    else:
        standing = standing_blockers(o.tracks, p, standing_speed, window=math.inf)
        blockers = Obstacles(np.concatenate([o.obstacles.boxes, standing.boxes]), o.obstacles.circles)
        e = descent_direction(o.cost_to_go, p, a.lookahead, blockers, o.robot_radius)
    return v_max * min(1.0, dist / a.slow_down_distance) * e


# --- the neighbours -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Discs:
    """Tracked agents as discs (several per elongated agent), world frame."""

    centres: np.ndarray  # (D, 2) m
    velocities: np.ndarray  # (D, 2) m/s, the owner's
    radii: np.ndarray  # (D,) m
    owner: np.ndarray  # (D,) index of the track
    labels: np.ndarray  # (D,) ObjectClass of the owner

    def __len__(self) -> int:
        return len(self.radii)


def agent_discs(boxes: np.ndarray, velocities: np.ndarray, labels: np.ndarray) -> Discs:
    """(N, 7) world boxes [x, y, z, l, w, h, yaw], (N, 2 or 3) velocities, (N,) labels -> the discs covering them:
    ``max(1, round(l / w))`` equal parts along the length, each in the disc of its half diagonal."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    vel = planar_velocities(velocities, len(boxes))
    length, width = boxes[:, 3], boxes[:, 4]
    n = np.clip(np.round(length / np.maximum(width, 1e-3)), 1, 8).astype(np.int64)  # (N,)
    owner = np.repeat(np.arange(len(boxes)), n)  # (D,)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(n) - n, n)  # part index within its owner
    part = length[owner] / n[owner]
    along = (k + 0.5) * part - length[owner] / 2  # m from the box centre along its heading
    yaw = boxes[owner, 6]
    centres = boxes[owner, :2] + along[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    radii = 0.5 * np.hypot(part, width[owner])
    return Discs(centres, vel[owner], radii, owner, np.asarray(labels, dtype=np.int64).reshape(-1)[owner])


def track_discs(tracks: Tracks, obstacles: Obstacles) -> Discs:
    """``agent_discs`` of the tracks whose centre is not inside a static obstacle (parked cars are in the obstacles)."""
    boxes = np.asarray(tracks.boxes, dtype=np.float64).reshape(-1, 7)
    keep = np.ones(len(boxes), bool)
    if len(boxes) and len(obstacles):
        keep = obstacle_distance(obstacles, boxes[:, :2]) > 0.0
    vel = planar_velocities(tracks.velocities, len(boxes))
    labels = np.asarray(tracks.labels).reshape(-1)
    discs = agent_discs(boxes[keep], vel[keep], labels[keep])
    return Discs(discs.centres, discs.velocities, discs.radii, np.flatnonzero(keep)[discs.owner], discs.labels)


# --- half-planes ----------------------------------------------------------------------------------------------------


def agent_halfplanes(
    rel_pos: np.ndarray,
    rel_vel: np.ndarray,
    velocity: np.ndarray,
    radius: np.ndarray,
    time_horizon: float,
    time_step: float,
    responsibility: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """ORCA lines of RVO2's ``Agent::computeNewVelocity``, vectorised over (N,) neighbours.

    ``rel_pos`` (N, 2): neighbour minus self; ``rel_vel`` (N, 2): self minus neighbour velocity; ``velocity`` (2,) own
    current velocity; ``radius`` (N,) combined radii. Returns (N, 2) points and (N, 2) unit directions: permitted
    velocities lie left of each directed line, ``det(direction, v - point) >= 0``."""
    rel_pos = np.asarray(rel_pos, dtype=np.float64).reshape(-1, 2)
    rel_vel = np.asarray(rel_vel, dtype=np.float64).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(rel_pos),))
    resp = np.broadcast_to(np.asarray(responsibility, dtype=np.float64), (len(rel_pos),))
    px, py = rel_pos[:, 0], rel_pos[:, 1]
    dist_sq = px * px + py * py
    r_sq = r * r
    collide = dist_sq <= r_sq

    # apart: the velocity obstacle truncated at the time horizon; ``w`` from the cut-off centre to the velocity
    inv_tau = 1.0 / time_horizon
    w = rel_vel - inv_tau * rel_pos
    w_len_sq = (w * w).sum(axis=1)
    dot1 = (w * rel_pos).sum(axis=1)
    on_cutoff = (dot1 < 0.0) & (dot1 * dot1 > r_sq * w_len_sq)
    # colliding now: the cut-off circle of one time step
    w = np.where(collide[:, None], rel_vel - rel_pos / time_step, w)
    w_len = np.maximum(np.hypot(w[:, 0], w[:, 1]), 1e-12)
    unit_w = w / w_len[:, None]
    circle_r = np.where(collide, r / time_step, r * inv_tau)
    circle_dir = np.stack([unit_w[:, 1], -unit_w[:, 0]], axis=1)
    circle_u = (circle_r - w_len)[:, None] * unit_w

    # the legs of the cone
    leg = np.sqrt(np.maximum(dist_sq - r_sq, 0.0))
    left = px * w[:, 1] - py * w[:, 0] > 0.0
    ds = np.maximum(dist_sq, 1e-12)
    left_dir = np.stack([px * leg - py * r, px * r + py * leg], axis=1) / ds[:, None]
    right_dir = -np.stack([px * leg + py * r, -px * r + py * leg], axis=1) / ds[:, None]
    leg_dir = np.where(left[:, None], left_dir, right_dir)
    leg_u = (rel_vel * leg_dir).sum(axis=1)[:, None] * leg_dir - rel_vel

    circle = collide | on_cutoff
    direction = np.where(circle[:, None], circle_dir, leg_dir)
    u = np.where(circle[:, None], circle_u, leg_u)
    point = np.asarray(velocity, dtype=np.float64)[None] + resp[:, None] * u
    return point, direction


def obstacle_halfplanes(
    position: np.ndarray, radius: float, obstacles: Obstacles, time_horizon: float, v_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes of the static obstacles whose surface is within ``radius + v_max * time_horizon`` of ``position``:
    ``n . v >= (radius - d) / time_horizon`` with ``n`` the unit normal from the nearest point to the robot and ``d``
    the distance to it. (K, 2) points and directions, in the convention of ``agent_halfplanes``."""
    if not len(obstacles):
        return np.zeros((0, 2)), np.zeros((0, 2))
    dist, dirs = obstacles.nearest(np.asarray(position, dtype=np.float64).reshape(1, 2))
    d, n = dist[0], dirs[0]  # (O,), (O, 2) obstacle -> robot
    keep = d - radius < v_max * time_horizon
    d, n = d[keep], n[keep]
    c = (radius - d) / time_horizon
    return c[:, None] * n, np.stack([n[:, 1], -n[:, 0]], axis=1)


# --- the linear programs (RVO2's linearProgram1, 2, 3) --------------------------------------------------------------

Line = tuple[float, float, float, float]  # point x, point y, unit direction x, direction y


def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


def linear_program1(
    lines: list[Line], i: int, radius: float, opt: tuple[float, float], direction_opt: bool
) -> tuple[float, float] | None:
    """The best point on line ``i`` inside the disc of ``radius`` and left of lines ``0 .. i-1``: closest to ``opt``,
    or furthest along the direction ``opt`` when ``direction_opt``. None when there is none."""
    px, py, dx, dy = lines[i]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return None  # the speed disc lies wholly right of the line
    s = math.sqrt(disc)
    t_left, t_right = -dot - s, -dot + s
    for j in range(i):
        qx, qy, ex, ey = lines[j]
        denom = _det(dx, dy, ex, ey)
        numer = _det(ex, ey, px - qx, py - qy)
        if abs(denom) <= EPSILON:  # parallel
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)  # line j bounds line i on the right
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = min(max(dx * (opt[0] - px) + dy * (opt[1] - py), t_left), t_right)
    return px + t * dx, py + t * dy


def linear_program2(
    lines: list[Line], radius: float, opt: tuple[float, float], direction_opt: bool
) -> tuple[tuple[float, float], int]:
    """The point closest to ``opt`` (or furthest along the unit direction ``opt``) inside the disc and left of every
    line, incrementally. Returns (point, count): count == len(lines) on success, else the index of the line that
    made it infeasible (the point then satisfies the lines before it)."""
    if direction_opt:
        result = (opt[0] * radius, opt[1] * radius)
    elif opt[0] * opt[0] + opt[1] * opt[1] > radius * radius:
        n = math.hypot(*opt)
        result = (opt[0] / n * radius, opt[1] / n * radius)
    else:
        result = (float(opt[0]), float(opt[1]))
    for i, (px, py, dx, dy) in enumerate(lines):
        if _det(dx, dy, px - result[0], py - result[1]) > 0.0:  # result is right of line i
            new = linear_program1(lines, i, radius, opt, direction_opt)
            if new is None:
                return result, i
            result = new
    return result, len(lines)


def linear_program3(
    lines: list[Line], num_hard: int, begin: int, radius: float, result: tuple[float, float]
) -> tuple[float, float]:
    """When ``linear_program2`` failed at line ``begin``: the point in the disc that keeps the first ``num_hard``
    lines and minimises the largest distance by which it lies right of the others (a 3-D linear program solved by
    projecting the lines onto each violated one in turn)."""
    distance = 0.0
    for i in range(begin, len(lines)):
        px, py, dx, dy = lines[i]
        if _det(dx, dy, px - result[0], py - result[1]) > distance:
            proj = list(lines[:num_hard])
            for j in range(num_hard, i):
                qx, qy, ex, ey = lines[j]
                determinant = _det(dx, dy, ex, ey)
                if abs(determinant) <= EPSILON:
                    if dx * ex + dy * ey > 0.0:
                        continue  # same direction: line j is implied
                    point = (0.5 * (px + qx), 0.5 * (py + qy))  # opposite: halfway
                else:
                    s = _det(ex, ey, px - qx, py - qy) / determinant
                    point = (px + s * dx, py + s * dy)
                nx, ny = ex - dx, ey - dy
                norm = math.hypot(nx, ny)
                proj.append((point[0], point[1], nx / norm, ny / norm))
            new, count = linear_program2(proj, radius, (-dy, dx), True)
            if count == len(proj):  # otherwise only by rounding: keep the previous point
                result = new
            distance = _det(dx, dy, px - result[0], py - result[1])
    return result


def linear_program(
    points: np.ndarray, directions: np.ndarray, radius: float, preferred, num_hard: int = 0
) -> tuple[np.ndarray, bool]:
    """The velocity of the ORCA linear program: (L, 2) line points and unit directions (the first ``num_hard`` are
    the obstacles' lines, kept even when infeasible), speed limit ``radius``, preferred velocity (2,).

    Returns ((2,) velocity, feasible). Feasible: the velocity within the disc and left of every line closest to the
    preferred one. Infeasible: the one minimising the largest violation of the soft lines while keeping the hard ones
    (all lines are soft when the hard ones alone leave nothing)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dirs = np.asarray(directions, dtype=np.float64).reshape(-1, 2)
    lines: list[Line] = [(float(a), float(b), float(c), float(d)) for (a, b), (c, d) in zip(pts, dirs, strict=True)]
    opt = (float(preferred[0]), float(preferred[1]))
    result, count = linear_program2(lines, radius, opt, False)
    if count == len(lines):
        return np.array(result), True
    if num_hard and linear_program2(lines[:num_hard], radius, opt, False)[1] < num_hard:
        num_hard = 0
    return np.array(linear_program3(lines, num_hard, count, radius, result)), False


# --- ORCA -----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OrcaConfig:
    time_horizon: float = 3.0  # s, agents' velocity obstacles are truncated here (RVO2's timeHorizon)
    time_horizon_obstacle: float = 1.0  # s, the obstacles' (RVO2's timeHorizonObst)
    neighbor_dist: float = 10.0  # m, gap to a neighbour's disc within which it counts, plus its speed x time_horizon
    max_neighbors: int = 16  # discs considered at most, the nearest
    robot_radius: float = 0.6  # m, circle around the 1.1 x 0.65 m footprint (as PlannerConfig)
    safety_margin: float = 0.1  # m, added to the robot's radius against agents
    obstacle_margin: float = 0.05  # m, added to the robot's radius against static obstacles
    responsibility_walking: float = 0.5  # share of the avoidance the robot takes from a walking pedestrian
    responsibility_vehicle: float = 1.0  # from cars, cyclists and anything standing
    standing_speed: float = 0.3  # m/s, tracks slower than this count as standing
    approach: GoalApproach = field(default_factory=GoalApproach)  # the preferred velocity towards the goal
    unicycle: UnicycleLimits = field(default_factory=UnicycleLimits)  # limits of the (v, omega) command

    @property
    def v_max(self) -> float:
        """m/s, the radius of ORCA's speed disc (the unicycle's forward limit)."""
        return self.unicycle.v_max

    def __post_init__(self):
        if self.time_horizon <= 0 or self.time_horizon_obstacle <= 0 or self.max_neighbors < 0:
            raise ValueError(
                "OrcaConfig: need time_horizon > 0, time_horizon_obstacle > 0, max_neighbors >= 0; got "
                f"{self.time_horizon}, {self.time_horizon_obstacle}, {self.max_neighbors}"
            )


@dataclass(frozen=True)
class OrcaResult:
    velocity: np.ndarray  # (2,) m/s, the new holonomic velocity
    feasible: bool  # False: the half-planes left nothing, the least violating velocity was taken
    neighbours: int  # agent discs that contributed a line
    obstacle_lines: int  # static obstacles that contributed a line


def responsibilities(discs: Discs, config: OrcaConfig) -> np.ndarray:
    """(D,) the robot's share of the avoidance of each disc (see the module docstring)."""
    speed = np.hypot(discs.velocities[:, 0], discs.velocities[:, 1])
    vehicle = np.isin(discs.labels, (ObjectClass.CAR, ObjectClass.CYCLIST)) | (speed < config.standing_speed)
    return np.where(vehicle, config.responsibility_vehicle, config.responsibility_walking)


def orca_velocity(
    position,
    velocity,
    preferred,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    responsibility: np.ndarray | float = 0.5,
    obstacles: Obstacles | None = None,
    config: OrcaConfig | None = None,
    radius: float | None = None,
) -> OrcaResult:
    """ORCA's new velocity for an agent at ``position`` (2,) moving at ``velocity`` (2,) that prefers ``preferred``
    (2,), among neighbour discs (D, 2) ``centres``, (D, 2) ``velocities``, (D,) ``radii`` with the agent's (D,) share
    ``responsibility`` of each avoidance, and the static ``obstacles``. ``radius``: the agent's own (default the
    config's robot radius plus safety margin; the obstacles' lines use the robot radius plus obstacle margin)."""
    c = config or OrcaConfig()
    p = np.asarray(position, dtype=np.float64)
    v = np.asarray(velocity, dtype=np.float64)
    own = c.robot_radius + c.safety_margin if radius is None else float(radius)
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    vels = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(centres),))
    resp = np.broadcast_to(np.asarray(responsibility, dtype=np.float64), (len(centres),))

    rel_pos = centres - p
    gap = np.hypot(rel_pos[:, 0], rel_pos[:, 1]) - radii - own
    reach = c.neighbor_dist + np.hypot(vels[:, 0], vels[:, 1]) * c.time_horizon
    near = np.flatnonzero(gap <= reach)
    near = near[np.argsort(gap[near], kind="stable")][: c.max_neighbors]
    a_pts, a_dirs = agent_halfplanes(
        rel_pos[near], v - vels[near], v, radii[near] + own, c.time_horizon, c.unicycle.control_period, resp[near]
    )
    if obstacles is not None:
        obstacle_radius = own if radius is not None else c.robot_radius + c.obstacle_margin
        o_pts, o_dirs = obstacle_halfplanes(p, obstacle_radius, obstacles, c.time_horizon_obstacle, c.v_max)
    else:
        o_pts, o_dirs = np.zeros((0, 2)), np.zeros((0, 2))
    # the obstacles' lines first: they are the hard ones of linear_program3
    u, feasible = linear_program(
        np.concatenate([o_pts, a_pts]), np.concatenate([o_dirs, a_dirs]), c.v_max, preferred, num_hard=len(o_pts)
    )
    return OrcaResult(u, feasible, len(near), len(o_pts))


class OrcaPlanner:
    """ORCA for the wheelchair (``simval.planner.api.Planner``): the tracks' current positions and velocities, the
    map's obstacles and the cost-to-go's preferred velocity give ``orca_velocity``, which ``unicycle_command`` turns
    into the command. Keeps no state between periods except ``last`` (the latest ``OrcaResult``, for inspection)."""

    def __init__(self, config: OrcaConfig | None = None):
        self.config = config or OrcaConfig()
        self.last: OrcaResult | None = None

    def reset(self, scenario, seed: int) -> None:
        self.last = None

    def plan(self, observation: Observation) -> Command:
        c, o = self.config, observation
        r = o.robot
        velocity = r.v * np.array([math.cos(r.yaw), math.sin(r.yaw)])
        preferred = preferred_velocity(o, c.v_max, c.approach, c.standing_speed)
        discs = track_discs(o.tracks, o.obstacles)
        self.last = orca_velocity(
            (r.x, r.y),
            velocity,
            preferred,
            discs.centres,
            discs.velocities,
            discs.radii,
            responsibilities(discs, c),
            o.obstacles,
            c,
        )
        v, omega = unicycle_command(self.last.velocity, r.yaw, r.v, r.omega, c.unicycle)
        return Command(v, omega)
