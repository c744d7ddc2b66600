"""A sampling (dynamic-window) planner for the differential-drive wheelchair that avoids predicted positions.

Each control period it samples (v, omega) commands reachable from the current ones under the acceleration limits, rolls
each out as a unicycle for ``horizon`` seconds, and picks the cheapest. The cost weighs progress to the goal, heading,
clearance to static obstacles, speed, and intrusion into the agents' predicted positions: at every rollout step, the
clearance to each predicted box of each mode enters through ``max(0, 1 - clearance / discomfort_distance)``, weighted by
the mode's score (its probability), so an unlikely mode counts for little. Rollouts that touch a static obstacle, or
whose probability of touching an agent within ``hard_horizon`` exceeds ``max_collision_prob``, are infeasible.

``intrusion_cost`` is vectorised over (samples, agents, modes, steps); ``intrusion_cost_reference`` is the same sum
written as loops, for the tests. ``SamplingPlanner.plan_motion`` reads as its steps: the dynamic window, the rollouts,
``goal_terms``, ``static_terms``, ``agent_terms``, then ``choose``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from perception.core.boxes import wrap_angle
from simval.planner.api import Observation
from simval.planner.costmap import CostToGo
from simval.planner.forecast import AgentForecast
from simval.planner.obstacles import obstacle_distance, rect_distance
from simval.world.social_force import Obstacles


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

    def __post_init__(self):
        if self.v_max <= self.v_min or self.omega_max <= 0 or self.horizon <= 0 or self.rollout_dt <= 0:
            raise ValueError(
                "PlannerConfig: need v_max > v_min, omega_max > 0, horizon > 0, rollout_dt > 0; got "
                f"v_max={self.v_max}, "
                f"v_min={self.v_min}, omega_max={self.omega_max}, horizon={self.horizon}, rollout_dt={self.rollout_dt}"
            )
        if self.num_v < 2 or self.num_omega < 2:
            raise ValueError(f"PlannerConfig: num_v and num_omega must be >= 2, got {self.num_v}, {self.num_omega}")


COST_TERMS = ("progress", "heading", "speed", "static", "intrusion")


@dataclass(frozen=True)
class Plan:
    v: float  # m/s, command
    omega: float  # rad/s, command
    feasible: bool  # False: no sample was feasible; the least bad one (usually a stop) was taken
    costs: dict[str, float]  # weighted cost terms of the chosen sample
    rollout: np.ndarray  # (T + 1, 3) chosen rollout, x y yaw
    min_clearance: float  # m, smallest predicted clearance (agents, score-weighted best mode) along the chosen rollout
    candidates: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0, 3)))  # (S, T + 1, 3)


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


def intrusion_cost(clearance: np.ndarray, scores: np.ndarray, weights: np.ndarray, discomfort: float) -> np.ndarray:
    """(S, M, K, T) clearance, (M, K) scores, (T,) step weights -> (S,) sum over agents, modes, steps of
    ``weight_t * score_mk * max(0, 1 - clearance / discomfort)``."""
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


def near_agents(forecast: AgentForecast, xy: np.ndarray, reach: float) -> AgentForecast:
    """The agents whose predicted boxes come within ``reach`` m of ``xy`` at some step of some mode."""
    if not len(forecast):
        return forecast
    d = np.linalg.norm(forecast.trajs - xy, axis=-1).min(axis=(1, 2)) - np.hypot(*forecast.half_sizes.T)  # (M,)
    keep = d <= reach
    if keep.all():
        return forecast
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


class SamplingPlanner:
    """The built-in planner (``simval.planner.api.Planner``). Stateless apart from its config: ``plan(observation)``
    maps the robot state, the goal, the forecast and the map to a command; ``plan_motion`` takes them one by one."""

    def __init__(self, config: PlannerConfig | None = None):
        self.config = config or PlannerConfig()

    def reset(self, scenario, seed: int) -> None:
        """Nothing to reset: the planner keeps no state between control periods."""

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
            return self.plan_motion(o.robot.pose, o.robot.velocity, o.goal, o.forecast, o.obstacles, o.cost_to_go)
        return self.plan_motion(observation, velocity, goal, forecast, obstacles, costmap)

    def plan_motion(
        self,
        pose,
        velocity,
        goal,
        forecast: AgentForecast | None = None,
        obstacles: Obstacles | None = None,
        costmap: CostToGo | None = None,
    ) -> Plan:
        """pose (x, y, yaw) world; velocity (v, omega) current command; goal (x, y) world. ``costmap``: the static
        map's cost-to-go to this goal (progress and heading follow it); without it, straight-line distance."""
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
        agents = self.agent_terms(traj, times, near_agents(forecast, pose[:2], reach + c.discomfort_distance))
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

    def agent_terms(self, traj, times, forecast: AgentForecast) -> AgentTerms:
        """Intrusion, contact risk and clearance of each rollout against the agents' predicted modes."""
        c = self.config
        S = len(traj)
        if not len(forecast):
            return AgentTerms(np.zeros(S), np.zeros(S), np.full(S, np.inf))
        clear = agent_clearance(traj[..., :2], forecast, times, c.robot_radius)  # (S, M, K, T + 1)
        weights = c.time_discount**times * c.rollout_dt
        intrusion = intrusion_cost(clear, forecast.scores, weights, c.discomfort_distance)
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
