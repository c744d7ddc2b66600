"""A sampling (dynamic-window) planner for the differential-drive wheelchair that avoids predicted positions.

Each control period it samples (v, omega) commands reachable from the current ones under the acceleration limits, rolls
each out as a unicycle for ``horizon`` seconds, and picks the cheapest. The cost weighs progress to the goal, heading,
clearance to static obstacles, speed, and intrusion into the agents' predicted positions: at every rollout step, the
clearance to each predicted box of each mode enters through ``max(0, 1 - clearance / discomfort_distance)``, weighted by
the mode's score (its probability), so an unlikely mode counts for little. Rollouts that touch a static obstacle, or
whose probability of touching an agent within ``hard_horizon`` exceeds ``max_collision_prob``, are infeasible.

Recovery (``RecoveryConfig``, the planner's only state): when the robot has stayed within ``stuck_radius`` of one
place for ``stuck_time`` seconds short of its goal, it rotates in place towards its route if it faces away from it,
else backs up ``reverse_distance`` when the way ahead is blocked (the cost chose to stand, or no forward sample is
feasible) and the way back is clear; each manoeuvre once per stall. The stall ends when the cost-to-go has dropped by
``progress`` metres; a robot still standing ``deadlock_time`` s after its stall began is marked ``deadlock`` in the
plan.
Standing agents, parked or yielding cars among them, are routed around by the loop's local cost-to-go
(``ClosedLoop.local_costmap``, keeping the discomfort distance from them); after ``replan_time`` s stuck the planner
rebuilds that route with a tight margin and charges intrusion into standing agents only within that margin (mode
``replan``; moving agents keep the discomfort distance), so the robot can pass between two cars stopped for it.

``intrusion_cost`` is vectorised over (samples, agents, modes, steps); ``intrusion_cost_reference`` is the same sum
written as loops, for the tests. ``SamplingPlanner.plan_motion`` reads as its steps: the dynamic window, the rollouts,
``goal_terms``, ``static_terms``, ``agent_terms``, then ``choose``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from perception.core.boxes import wrap_angle
from simval.planner.api import Observation
from simval.planner.costmap import CostToGo, standing_blockers, standing_mask
from simval.planner.forecast import AgentForecast
from simval.planner.obstacles import obstacle_distance, rect_distance
from simval.world.social_force import Obstacles


@dataclass(frozen=True)
class RecoveryConfig:
    enabled: bool = True  # False: the stateless planner (no recovery manoeuvres, no stall tracking)
    stuck_time: float = 4.0  # s within ``stuck_radius`` of one place (goal not reached) that counts as stuck
    stuck_radius: float = 0.3  # m
    turn_error: float = 1.2  # rad: stuck and the route's heading this far off: rotate in place towards it
    turn_done: float = 0.3  # rad: the rotation ends within this heading error
    reverse_distance: float = 0.6  # m backed up when stuck in front of a blocked way
    reverse_speed: float = 0.3  # m/s (the base reverses at up to 0.5 m/s)
    max_manoeuvre_time: float = 4.0  # s a rotation or reversal lasts at most
    progress: float = 1.0  # m of cost-to-go gained since the stall began that end it
    replan_time: float = 6.0  # s stuck before standing agents are routed around with a tight margin
    tight_margin: float = 0.15  # m of clearance the tight route keeps from a standing agent (normally discomfort)
    standing_speed: float = 0.3  # m/s: slower tracked agents are standing (as ``LoopConfig.standing_speed``)
    window: float = 6.0  # m, half size of the tight route's window around the robot
    deadlock_time: float = 12.0  # s stuck despite recovery: the plan is marked ``deadlock``

    def __post_init__(self):
        if min(self.stuck_time, self.stuck_radius, self.reverse_distance, self.reverse_speed) <= 0:
            raise ValueError(
                "RecoveryConfig: stuck_time, stuck_radius, reverse_distance and reverse_speed must be > 0, got "
                f"{self.stuck_time}, {self.stuck_radius}, {self.reverse_distance}, {self.reverse_speed}"
            )
        if self.deadlock_time < self.stuck_time:
            raise ValueError(
                f"RecoveryConfig: deadlock_time ({self.deadlock_time}) must be >= stuck_time ({self.stuck_time})"
            )


@dataclass(frozen=True)
class PlannerConfig:
    v_max: float = 1.2  # m/s, forward speed limit of the wheelchair
    v_min: float = 0.0  # m/s (no reversing)
    omega_max: float = 1.2  # rad/s
    accel: float = 1.0  # m/s^2, reachable change of v per second
    angular_accel: float = 2.0  # rad/s^2
    control_period: float = 0.1  # s, a new command every sensor frame
    num_v: int = 7  # samples of v in the dynamic window
    num_omega: int = 13  # samples of omega in the dynamic window
    horizon: float = 3.0  # s, rollout length
    rollout_dt: float = 0.2  # s, rollout step
    robot_radius: float = 0.6  # m, circle around the 1.1 x 0.65 m footprint (half diagonal 0.64 m)
    discomfort_distance: float = 0.5  # m, clearance below which intrusion is charged
    hard_horizon: float = 1.0  # s, within it a likely contact with an agent makes a rollout infeasible
    max_collision_prob: float = 0.3  # summed mode score of contact that makes a rollout infeasible
    static_margin: float = 0.4  # m, clearance to static obstacles below which a cost is charged
    time_discount: float = 0.9  # per second, weight of later rollout steps in the intrusion cost
    goal_tolerance: float = 0.5  # m, the goal is reached within this distance
    slow_down_distance: float = 1.5  # m, speed is capped in proportion to the goal distance inside this radius
    w_progress: float = 1.0  # per metre of approach to the goal over the horizon (normalised by v_max * horizon)
    w_heading: float = 0.3  # per pi rad of heading error to the goal at the rollout's end
    w_speed: float = 0.1  # per unit of (v_max - v) / v_max
    w_static: float = 1.0  # per unit of static-clearance violation
    w_intrusion: float = 2.0  # per unit of discounted expected intrusion
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)

    def __post_init__(self):
        if self.v_max <= self.v_min or self.omega_max <= 0 or self.horizon <= 0 or self.rollout_dt <= 0:
            raise ValueError(
                "PlannerConfig: need v_max > v_min, omega_max > 0, horizon > 0, rollout_dt > 0; got "
                f"v_max={self.v_max}, "
                f"v_min={self.v_min}, omega_max={self.omega_max}, horizon={self.horizon}, rollout_dt={self.rollout_dt}"
            )
        if self.num_v < 2 or self.num_omega < 2:
            raise ValueError(f"PlannerConfig: num_v and num_omega must be >= 2, got {self.num_v}, {self.num_omega}")


# what the planner is doing (``Plan.mode``): following its cost, or one of the recovery manoeuvres
MODES = ("track", "rotate", "reverse", "replan", "deadlock")
COST_TERMS = ("progress", "heading", "speed", "static", "intrusion")


@dataclass(frozen=True, slots=True)
class Plan:
    v: float  # m/s, command
    omega: float  # rad/s, command
    feasible: bool  # False: no sample was feasible; the least bad one (usually a stop) was taken
    costs: dict[str, float]  # weighted cost terms of the chosen sample
    rollout: np.ndarray  # (T + 1, 3) chosen rollout, x y yaw
    min_clearance: float  # m, smallest predicted clearance (agents, score-weighted best mode) along the chosen rollout
    candidates: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0, 3)))  # (S, T + 1, 3)
    mode: str = "track"  # one of ``MODES``: the cost's choice, a recovery manoeuvre, or a stall marked deadlock


def rollout(pose: np.ndarray, v: np.ndarray, omega: np.ndarray, steps: int, dt: float) -> np.ndarray:
    """Unicycle rollouts: pose (3,) x y yaw; v, omega (S,) constant commands -> (S, steps + 1, 3), exact arcs."""
    t = np.arange(steps + 1) * dt  # (T + 1,)
    yaw = pose[2] + omega[:, None] * t  # (S, T + 1)
    straight = np.abs(omega) < 1e-6
    w = np.where(straight, 1.0, omega)[:, None]
    x_arc = pose[0] + v[:, None] / w * (np.sin(yaw) - np.sin(pose[2]))
    y_arc = pose[1] - v[:, None] / w * (np.cos(yaw) - np.cos(pose[2]))
    x_line = pose[0] + v[:, None] * t * np.cos(pose[2])
    y_line = pose[1] + v[:, None] * t * np.sin(pose[2])
    x = np.where(straight[:, None], x_line, x_arc)
    y = np.where(straight[:, None], y_line, y_arc)
    return np.stack([x, y, wrap_angle(yaw)], axis=-1)


def agent_clearance(xy: np.ndarray, forecast: AgentForecast, times: np.ndarray, robot_radius: float) -> np.ndarray:
    """(S, T, 2) robot positions at ``times`` (T,) -> (S, M, K, T) clearance (m) between the robot circle and each
    agent's predicted box (negative: overlap is not resolved; 0 or less means contact)."""
    pos = forecast.positions_at(times)  # (M, K, T, 2)
    yaw = forecast.headings_at(times)  # (M, K, T)
    M, K, T = yaw.shape
    half = np.broadcast_to(forecast.half_sizes[:, None, None, :], (M, K, T, 2))
    rects = np.concatenate([pos, half, yaw[..., None]], axis=-1)  # (M, K, T, 5)
    rects = np.moveaxis(rects, 2, 0).reshape(T, M * K, 5)  # (T, M*K, 5)
    p = np.moveaxis(xy, 1, 0)  # (T, S, 2)
    d = rect_distance(p, rects[:, None])  # (T, S, M*K)
    return np.moveaxis(d.reshape(T, -1, M, K), 0, -1) - robot_radius  # (S, M, K, T)


def intrusion_cost(clearance: np.ndarray, scores: np.ndarray, weights: np.ndarray, discomfort) -> np.ndarray:
    """(S, M, K, T) clearance, (M, K) scores, (T,) step weights -> (S,) sum over agents, modes, steps of
    ``weight_t * score_mk * max(0, 1 - clearance / discomfort)``; ``discomfort`` in m, a number or (M, 1, 1) per
    agent."""
    intr = np.clip(1.0 - clearance / discomfort, 0.0, None)  # (S, M, K, T)
    return np.einsum("smkt,mk,t->s", intr, scores, weights)


def intrusion_cost_reference(clearance, scores, weights, discomfort) -> np.ndarray:
    """Loop version of ``intrusion_cost``."""
    S, M, K, T = clearance.shape
    out = np.zeros(S)
    for s in range(S):
        for m in range(M):
            for k in range(K):
                for t in range(T):
                    out[s] += weights[t] * scores[m, k] * max(0.0, 1.0 - clearance[s, m, k, t] / discomfort)
    return out


def near_obstacles(obstacles: Obstacles, xy: np.ndarray, reach: float) -> Obstacles:
    """The obstacles whose surface may lie within ``reach`` m of ``xy`` (the others cannot affect any rollout)."""
    b, cl = obstacles.boxes, obstacles.circles
    keep_b = np.hypot(b[:, 0] - xy[0], b[:, 1] - xy[1]) - np.hypot(b[:, 2], b[:, 3]) <= reach
    keep_c = np.hypot(cl[:, 0] - xy[0], cl[:, 1] - xy[1]) - cl[:, 2] <= reach
    return Obstacles(b[keep_b], cl[keep_c])


def near_mask(forecast: AgentForecast, xy: np.ndarray, reach: float) -> np.ndarray:
    """(M,) bool: the agents whose predicted boxes come within ``reach`` m of ``xy`` at some step of some mode."""
    if not len(forecast):
        return np.zeros(0, bool)
    d = np.linalg.norm(forecast.trajs - xy, axis=-1).min(axis=(1, 2)) - np.hypot(*forecast.half_sizes.T)  # (M,)
    return d <= reach


def near_agents(forecast: AgentForecast, xy: np.ndarray, reach: float) -> AgentForecast:
    """The agents of ``near_mask``."""
    keep = near_mask(forecast, xy, reach)
    return forecast if keep.all() else select_agents(forecast, keep)


def select_agents(forecast: AgentForecast, keep: np.ndarray) -> AgentForecast:
    f = forecast
    return AgentForecast(f.trajs[keep], f.scores[keep], f.half_sizes[keep], f.yaws[keep], f.labels[keep], f.dt)


@dataclass(frozen=True)
class GoalTerms:
    """Unweighted goal-seeking costs of each sample, (S,) each."""

    progress: np.ndarray  # approach on the cost-to-go over the horizon, per v_max * horizon (negative: closer)
    heading: np.ndarray  # heading error to the goal, per pi rad
    speed: np.ndarray  # shortfall from the capped cruise speed, per v_max


@dataclass(frozen=True)
class AgentTerms:
    """Costs and risks of each sample with respect to the agents' forecast, (S,) each."""

    intrusion: np.ndarray  # discounted expected intrusion (unweighted)
    risk: np.ndarray  # largest summed mode probability of contact within the hard horizon
    min_clearance: np.ndarray  # m, smallest clearance to the agents' most likely modes (inf with no agents)


@dataclass
class _Stall:
    """Recovery state of one episode: where the robot has been, and the manoeuvre under way."""

    trail: list[tuple[float, float, float]] = field(default_factory=list)  # (t, x, y) of the last stuck_time s
    stuck_since: float | None = None  # s: start of the current stall (None: moving)
    togo_at_stall: float = 0.0  # m: cost-to-go when the stall began
    mode: str = "track"
    mode_since: float = 0.0  # s
    start_xy: tuple[float, float] = (0.0, 0.0)  # where the manoeuvre began
    tried: set[str] = field(default_factory=set)  # manoeuvres tried in the current stall


class SamplingPlanner:
    """The built-in planner (``simval.planner.api.Planner``). ``plan(observation)`` maps the robot state, the goal,
    the forecast and the map to a command; ``plan_motion`` takes them one by one. Its only state is the recovery's
    (``RecoveryConfig``): where the robot has been over the last seconds and the manoeuvre under way."""

    def __init__(self, config: PlannerConfig | None = None):
        self.config = config or PlannerConfig()
        self._stall = _Stall()

    def reset(self, scenario, seed: int) -> None:
        """A new episode: no stall, no manoeuvre."""
        self._stall = _Stall()

    def window(self, v0: float, omega0: float) -> tuple[np.ndarray, np.ndarray]:
        """(S,) v and omega samples of the dynamic window around the current command (always including a stop)."""
        c = self.config
        dv, dw = c.accel * c.control_period, c.angular_accel * c.control_period
        vs = np.linspace(max(c.v_min, v0 - dv), min(c.v_max, v0 + dv), c.num_v)
        ws = np.linspace(max(-c.omega_max, omega0 - dw), min(c.omega_max, omega0 + dw), c.num_omega)
        v, w = np.meshgrid(vs, ws, indexing="ij")
        v, w = v.ravel(), w.ravel()
        # braking to the slowest reachable speed, and turning on the spot with it
        v = np.concatenate([v, [vs[0], vs[0], vs[0]]])
        w = np.concatenate([w, [0.0, ws[0], ws[-1]]])
        return v, w

    def plan(self, observation, velocity=None, goal=None, forecast=None, obstacles=None, costmap=None) -> Plan:
        """The protocol's ``plan(observation: Observation)``. Called with a pose instead (``plan(pose, velocity,
        goal, forecast, obstacles, costmap)``) it is ``plan_motion``."""
        if isinstance(observation, Observation):
            o = observation
            route, margins = o.cost_to_go, None
            r = self.config.recovery
            if r.enabled and self._stalled_for(o.time) >= r.replan_time:
                route = self.tight_route(o)
                still = standing_mask(o.tracks, r.standing_speed)  # the rows of forecast_from(tracks, ...)
                if route is not o.cost_to_go and len(still) == len(o.forecast):  # tracks and forecast rows agree
                    # the tight route, and the tight margin from standing agents (moving ones keep theirs)
                    margins = np.where(still, r.tight_margin, self.config.discomfort_distance)
            plan = self.plan_motion(
                o.robot.pose, o.robot.velocity, o.goal, o.forecast, o.obstacles, route, margins=margins
            )
            if not r.enabled:
                return plan
            # progress is measured on the observation's own map, whichever route the plan followed
            plan = self.recover(
                plan, o.time, o.robot.pose, o.robot.velocity, o.goal, o.forecast, o.obstacles, o.cost_to_go
            )
            if route is not o.cost_to_go and plan.mode == "track":
                plan = replace(plan, mode="replan")
            return plan
        return self.plan_motion(observation, velocity, goal, forecast, obstacles, costmap)

    def _stalled_for(self, t: float) -> float:
        """s since the current stall began (0 when moving)."""
        return 0.0 if self._stall.stuck_since is None else float(t) - self._stall.stuck_since

    def tight_route(self, o: Observation) -> CostToGo:
        """The observation's cost-to-go rebuilt around the standing agents near the robot with the tight margin
        (``RecoveryConfig.tight_margin`` instead of the discomfort distance): after ``replan_time`` s stuck, the gap
        between two stopped cars that the robot fits through opens. The observation's map when nobody stands."""
        r, c = self.config.recovery, self.config
        base = o.cost_to_go.fallback if o.cost_to_go.fallback is not None else o.cost_to_go
        xy = (o.robot.x, o.robot.y)
        blockers = standing_blockers(o.tracks, xy, r.standing_speed, r.window)
        if not len(blockers):
            return o.cost_to_go
        return base.with_blockers(blockers, xy, r.window, c.robot_radius + r.tight_margin)

    def recover(self, plan: Plan, t, pose, velocity, goal, forecast, obstacles, costmap) -> Plan:
        """The recovery layer over the cost's choice ``plan`` at time ``t`` (see ``RecoveryConfig``)."""
        c, r, st = self.config, self.config.recovery, self._stall
        pose = np.asarray(pose, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        forecast = forecast if forecast is not None else AgentForecast.empty()
        obstacles = obstacles if obstacles is not None else Obstacles.empty()
        st.trail = [p for p in st.trail if p[0] >= t - r.stuck_time - 1e-6] + [
            (float(t), float(pose[0]), float(pose[1]))
        ]
        span = st.trail[-1][0] - st.trail[0][0]
        spread = max(np.hypot(x - pose[0], y - pose[1]) for _, x, y in st.trail)
        at_goal = float(np.hypot(*(goal - pose[:2]))) <= c.goal_tolerance
        togo = float(costmap(pose[None, :2])[0]) if costmap is not None else float(np.hypot(*(goal - pose[:2])))
        still_here = span >= r.stuck_time - 1e-9 and spread <= r.stuck_radius  # within the radius for stuck_time
        if at_goal or (st.stuck_since is not None and togo < st.togo_at_stall - r.progress):
            st.stuck_since, st.tried = None, set()  # the stall is over: the goal, or real progress towards it
        if st.stuck_since is None and not at_goal and still_here:
            st.stuck_since, st.togo_at_stall = st.trail[0][0], togo
        route = (
            float(costmap.heading(pose[None, :2])[0])
            if costmap is not None
            else float(np.arctan2(goal[1] - pose[1], goal[0] - pose[0]))
        )
        error = float(wrap_angle(route - pose[2]))
        if st.mode != "track":
            plan = self._continue(plan, st, t, pose, velocity, error, forecast, obstacles)
            if plan.mode != "track":
                return plan
        if st.stuck_since is None:
            return plan
        if abs(error) > r.turn_error and "rotate" not in st.tried:
            st.mode, st.mode_since, st.start_xy = "rotate", float(t), (float(pose[0]), float(pose[1]))
            st.tried.add("rotate")
            return self._continue(plan, st, t, pose, velocity, error, forecast, obstacles)
        blocked = abs(plan.v) < 0.05 or not self._forward_feasible(pose, velocity, forecast, obstacles)
        if blocked and "reverse" not in st.tried:
            st.tried.add("reverse")
            if self._reverse_clear(pose, forecast, obstacles):
                st.mode, st.mode_since, st.start_xy = "reverse", float(t), (float(pose[0]), float(pose[1]))
                return self._continue(plan, st, t, pose, velocity, error, forecast, obstacles)
        if t - st.stuck_since >= r.deadlock_time - 1e-9 and still_here:
            return replace(plan, mode="deadlock")
        return plan

    def _continue(self, plan, st: _Stall, t, pose, velocity, error, forecast, obstacles) -> Plan:
        """The manoeuvre under way, or ``plan`` (mode ``track``) once it is done, timed out or unsafe."""
        c, r = self.config, self.config.recovery
        if t - st.mode_since > r.max_manoeuvre_time:
            st.mode = "track"
        elif st.mode == "rotate":
            if abs(error) <= r.turn_done:
                st.mode = "track"
            else:
                w0 = float(velocity[1])
                dw = c.angular_accel * c.control_period
                target = float(np.sign(error)) * min(c.omega_max, 2.0 * abs(error))
                omega = float(np.clip(target, w0 - dw, w0 + dw))
                if self._safe(pose, 0.0, omega, forecast, obstacles)[0]:
                    return self._manoeuvre(plan, pose, 0.0, omega, "rotate")
                st.mode = "track"
        elif st.mode == "reverse":
            backed = float(np.hypot(pose[0] - st.start_xy[0], pose[1] - st.start_xy[1]))
            if backed >= r.reverse_distance or not self._reverse_clear(pose, forecast, obstacles):
                st.mode = "track"
            else:
                v0 = float(velocity[0])
                v = max(-r.reverse_speed, v0 - c.accel * c.control_period)
                return self._manoeuvre(plan, pose, v, 0.0, "reverse")
        if st.mode == "track":
            st.trail = st.trail[-1:]  # progress is measured afresh after a manoeuvre
        return plan

    def _manoeuvre(self, plan: Plan, pose, v: float, omega: float, mode: str) -> Plan:
        c = self.config
        steps = max(1, int(round(c.horizon / c.rollout_dt)))
        path = rollout(pose, np.array([v]), np.array([omega]), steps, c.rollout_dt)[0]
        return replace(plan, v=v, omega=omega, costs={}, rollout=path, mode=mode)

    def _safe(self, pose, v, omega, forecast, obstacles, duration: float | None = None) -> np.ndarray:
        """(S,) bool: each constant command (v, omega), arrays (S,) or scalars, keeps clear of the static obstacles
        and of a likely contact with an agent over ``duration`` s (default: the hard horizon)."""
        c = self.config
        v, omega = np.atleast_1d(np.asarray(v, dtype=np.float64)), np.atleast_1d(np.asarray(omega, dtype=np.float64))
        duration = c.hard_horizon if duration is None else duration
        steps = max(1, int(round(duration / c.rollout_dt)))
        traj = rollout(pose, v, omega, steps, c.rollout_dt)
        times = np.arange(steps + 1) * c.rollout_dt
        reach = float(np.abs(v).max()) * duration + c.robot_radius + c.static_margin
        hit, _ = self.static_terms(pose, traj, obstacles, reach)
        agents = self.agent_terms(traj, times, near_agents(forecast, pose[:2], reach + c.discomfort_distance))
        return ~hit & (agents.risk <= c.max_collision_prob) & (agents.min_clearance > 0.0)

    def _reverse_clear(self, pose, forecast, obstacles) -> bool:
        r = self.config.recovery
        return bool(
            self._safe(pose, -r.reverse_speed, 0.0, forecast, obstacles, r.reverse_distance / r.reverse_speed)[0]
        )

    def _forward_feasible(self, pose, velocity, forecast, obstacles) -> bool:
        """Some forward sample of the dynamic window is feasible over the hard horizon."""
        v, w = self.window(float(velocity[0]), float(velocity[1]))
        fwd = v > 0.05
        return bool(fwd.any() and self._safe(pose, v[fwd], w[fwd], forecast, obstacles).any())

    def plan_motion(
        self,
        pose,
        velocity,
        goal,
        forecast: AgentForecast | None = None,
        obstacles: Obstacles | None = None,
        costmap: CostToGo | None = None,
        margins: np.ndarray | None = None,
    ) -> Plan:
        """pose (x, y, yaw) world; velocity (v, omega) current command; goal (x, y) world. ``costmap``: the static
        map's cost-to-go to this goal (progress and heading follow it); without it, straight-line distance.
        ``margins`` (M,): each agent's discomfort distance in m (default ``config.discomfort_distance`` for all)."""
        c = self.config
        pose = np.asarray(pose, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"planner: pose must be 3 finite numbers (x, y, yaw), got {pose.tolist()}")
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"planner: goal must be 2 finite numbers (x, y), got {goal.tolist()}")
        forecast = forecast if forecast is not None else AgentForecast.empty()
        obstacles = obstacles if obstacles is not None else Obstacles.empty()

        v, w = self.window(float(velocity[0]), float(velocity[1]))
        steps = max(1, int(round(c.horizon / c.rollout_dt)))
        traj = rollout(pose, v, w, steps, c.rollout_dt)  # (S, T + 1, 3)
        times = np.arange(steps + 1) * c.rollout_dt
        goal_terms = self.goal_terms(pose, goal, v, traj, costmap)
        reach = c.v_max * c.horizon + c.robot_radius + c.static_margin  # m, farthest a rollout point can matter
        static_hit, static = self.static_terms(pose, traj, obstacles, reach)
        near = near_mask(forecast, pose[:2], reach + c.discomfort_distance)
        margin = None if margins is None else np.asarray(margins, dtype=np.float64)[near]
        agents = self.agent_terms(traj, times, select_agents(forecast, near), margin)
        feasible = ~static_hit & (agents.risk <= c.max_collision_prob)

        terms = {
            "progress": c.w_progress * goal_terms.progress,
            "heading": c.w_heading * goal_terms.heading,
            "speed": c.w_speed * goal_terms.speed,
            "static": c.w_static * static,
            "intrusion": c.w_intrusion * agents.intrusion,
        }
        i = self.choose(terms, feasible, static_hit, agents.risk, v)
        return Plan(
            v=float(v[i]),
            omega=float(w[i]),
            feasible=bool(feasible.any()),
            costs={k: float(val[i]) for k, val in terms.items()},
            rollout=traj[i],
            min_clearance=float(agents.min_clearance[i]),
            candidates=traj,
        )

    def goal_terms(self, pose, goal, v, traj, costmap: CostToGo | None) -> GoalTerms:
        """Progress: approach to the goal, measured at the closest point of the rollout so that a rollout through the
        goal is not charged for overshooting it. Heading: at the rollout's end, or at its closest point to the goal
        when it passes within 2 m of it (a rollout through the goal is not charged for pointing away from it
        afterwards). Speed: below the cruise speed, capped in proportion to the goal distance near the goal."""
        c = self.config
        steps = traj.shape[1] - 1
        goal_dist0 = float(np.linalg.norm(goal - pose[:2]))
        v_cap = c.v_max * min(1.0, goal_dist0 / c.slow_down_distance)
        gdist = np.linalg.norm(traj[..., :2] - goal, axis=-1)  # (S, T + 1)
        if costmap is None:
            togo, togo0 = gdist, goal_dist0
        else:
            togo, togo0 = costmap(traj[..., :2]), float(costmap(pose[:2]))
        near = gdist.min(axis=1) < 2.0
        at = np.where(near, gdist.argmin(axis=1), steps)
        ref = traj[np.arange(len(v)), at]  # (S, 3)
        to_goal = np.arctan2(goal[1] - ref[:, 1], goal[0] - ref[:, 0])
        if costmap is not None:
            to_goal = np.where(near, to_goal, costmap.heading(ref[:, :2]))
        progress = (togo.min(axis=1) - togo0) / (c.v_max * c.horizon)
        heading = np.abs(wrap_angle(to_goal - ref[:, 2])) / np.pi
        heading = np.where(gdist.min(axis=1) < c.goal_tolerance, 0.0, heading)
        speed = np.abs(v_cap - v) / c.v_max
        return GoalTerms(progress, heading, speed)

    def static_terms(self, pose, traj, obstacles: Obstacles, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """(S,) bool: the rollout touches a static obstacle; (S,) mean clearance violation below ``static_margin``."""
        c = self.config
        sclear = obstacle_distance(near_obstacles(obstacles, pose[:2], reach), traj[..., :2]) - c.robot_radius
        static_hit = (sclear <= 0.0).any(axis=1)
        static = np.clip(1.0 - sclear / c.static_margin, 0.0, None).mean(axis=1)
        return static_hit, static

    def agent_terms(self, traj, times, forecast: AgentForecast, margins: np.ndarray | None = None) -> AgentTerms:
        """Intrusion, contact risk and clearance of each rollout against the agents' predicted modes; ``margins``
        (M,): each agent's discomfort distance (default ``config.discomfort_distance``)."""
        c = self.config
        S = len(traj)
        if not len(forecast):
            return AgentTerms(np.zeros(S), np.zeros(S), np.full(S, np.inf))
        clear = agent_clearance(traj[..., :2], forecast, times, c.robot_radius)  # (S, M, K, T + 1)
        weights = c.time_discount**times * c.rollout_dt
        discomfort = c.discomfort_distance if margins is None else margins[:, None, None]  # (M, 1, 1) broadcasts
        intrusion = intrusion_cost(clear, forecast.scores, weights, discomfort)
        contact = np.einsum("smkt,mk->smt", (clear <= 0.0).astype(np.float64), forecast.scores)  # (S, M, T + 1)
        hard = times <= c.hard_horizon
        risk = contact[..., hard].max(axis=(1, 2), initial=0.0)
        best_mode = forecast.scores.argmax(axis=1)
        clear_best = np.take_along_axis(clear, best_mode[None, :, None, None], axis=2)[:, :, 0]  # (S, M, T + 1)
        return AgentTerms(intrusion, risk, clear_best.min(axis=(1, 2)))

    @staticmethod
    def choose(terms: dict[str, np.ndarray], feasible, static_hit, risk, v) -> int:
        """The cheapest feasible sample; when nothing is safe, the smallest risk of contact soon, then the least
        intrusion, preferring slow ones."""
        if feasible.any():
            total = sum(terms.values())
            return int(np.argmin(np.where(feasible, total, np.inf)))
        return int(np.argmin(10.0 * static_hit + 5.0 * risk + terms["intrusion"] + 0.1 * v))

    def reached(self, pose, goal) -> bool:
        return float(np.hypot(goal[0] - pose[0], goal[1] - pose[1])) <= self.config.goal_tolerance
