"""Navigation metrics of one episode (and their summary over episodes), from arrays.

The quantities CrowdNav / CrowdNav++ report: success (goal reached within the time limit without a collision),
collisions, time to goal, path length, minimum separation (clearance between the robot's and the agents' discs)
and the time spent with a clearance below the discomfort distance (CrowdNav's "time in danger", 0.2 m).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NavigationConfig:
    goal_radius: float = 0.3  # m: the goal is reached when the robot centre is this close
    robot_radius: float = 0.35  # m
    agent_radius: float = 0.35  # m: disc of a pedestrian proxy (PySocialForce default); per-agent radii may be passed
    discomfort_distance: float = 0.2  # m clearance (CrowdNav's danger zone)
    time_limit: float = float("inf")  # s after the first sample


@dataclass(frozen=True)
class NavigationResult:
    success: bool  # goal reached within the time limit and no collision
    reached_goal: bool
    collision_count: int  # collision onsets (a contact lasting several steps counts once per agent)
    time_to_goal: float  # s; nan when the goal was not reached
    path_length: float  # m travelled until the goal (or the end of the episode)
    min_separation: float  # m: smallest clearance between robot and any agent disc (negative: overlap)
    discomfort_time: float  # s with clearance below the discomfort distance
    duration: float  # s

    @property
    def collision_rate(self) -> float:
        """Collisions per minute of the episode."""
        return self.collision_count / (self.duration / 60.0) if self.duration > 0 else 0.0

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["collision_rate_per_min"] = self.collision_rate
        return d


def _onsets(flags: np.ndarray) -> int:
    """Number of False -> True transitions along axis 0 of a (T, ...) bool array (a flag at t=0 counts)."""
    f = np.asarray(flags, bool)
    prev = np.concatenate([np.zeros_like(f[:1]), f[:-1]], axis=0)
    return int(np.sum(f & ~prev))


def navigation_metrics(
    times: np.ndarray,
    robot_xy: np.ndarray,
    agents_xy: np.ndarray,
    goal_xy: np.ndarray,
    config: NavigationConfig = NavigationConfig(),
    agent_radii: np.ndarray | None = None,
    collisions: np.ndarray | None = None,
) -> NavigationResult:
    """Metrics of one episode.

    times (T,) s, increasing; robot_xy (T, 2) m; agents_xy (T, A, 2) m with nan where an agent is absent;
    goal_xy (2,); agent_radii (A,) m (default ``config.agent_radius``); collisions: optional (T,) or (T, A) bool
    contact flags from the simulator. Without them a collision is a negative clearance.
    """
    t = np.asarray(times, np.float64)
    robot = np.asarray(robot_xy, np.float64)
    agents = np.asarray(agents_xy, np.float64)
    if agents.ndim == 2 and agents.size == 0:
        agents = agents.reshape(len(t), 0, 2)
    if t.ndim != 1 or len(t) == 0:
        raise ValueError(f"times: expected a non-empty (T,) array, got shape {t.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"times: must increase strictly (first bad index {int(np.argmax(np.diff(t) <= 0)) + 1})")
    if robot.shape != (len(t), 2) or not np.all(np.isfinite(robot)):
        raise ValueError(f"robot_xy: expected finite shape ({len(t)}, 2), got {robot.shape}")
    if agents.ndim != 3 or agents.shape[0] != len(t) or agents.shape[2] != 2:
        raise ValueError(f"agents_xy: expected shape ({len(t)}, A, 2), got {agents.shape}")
    radii = np.full(agents.shape[1], config.agent_radius) if agent_radii is None else np.asarray(agent_radii, float)
    if radii.shape != (agents.shape[1],):
        raise ValueError(f"agent_radii: expected shape ({agents.shape[1]},), got {radii.shape}")
    goal = np.asarray(goal_xy, np.float64).reshape(2)

    dist_goal = np.linalg.norm(robot - goal, axis=1)
    within = (dist_goal <= config.goal_radius) & (t - t[0] <= config.time_limit)
    reached = bool(within.any())
    k_goal = int(np.argmax(within)) if reached else len(t) - 1
    time_to_goal = float(t[k_goal] - t[0]) if reached else float("nan")
    steps = np.linalg.norm(np.diff(robot[: k_goal + 1], axis=0), axis=1)
    path_length = float(steps.sum())

    centre = np.linalg.norm(agents - robot[:, None, :], axis=2)  # (T, A), nan where absent
    clearance = centre - config.robot_radius - radii[None, :]
    present = np.isfinite(clearance)
    min_sep = float(np.min(clearance[present])) if present.any() else float("inf")
    worst = np.where(present, clearance, np.inf).min(axis=1) if agents.shape[1] else np.full(len(t), np.inf)
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0))  # duration of each sample
    discomfort = float(np.sum(dt[worst < config.discomfort_distance]))
    if collisions is None:
        contact = present & (clearance < 0)
    else:
        contact = np.asarray(collisions, bool)
        if contact.shape[0] != len(t):
            raise ValueError(f"collisions: expected {len(t)} rows, got shape {contact.shape}")
    n_coll = _onsets(contact)
    return NavigationResult(
        success=reached and n_coll == 0,
        reached_goal=reached,
        collision_count=n_coll,
        time_to_goal=time_to_goal,
        path_length=path_length,
        min_separation=min_sep,
        discomfort_time=discomfort,
        duration=float(t[-1] - t[0]),
    )


@dataclass(frozen=True)
class Stall:
    """An interval during which the robot stayed within a radius of where it was at its start."""

    start: float  # s
    end: float  # s
    xy: tuple[float, float]  # m, where the robot was at the start

    @property
    def duration(self) -> float:
        return self.end - self.start


def stalls(times: np.ndarray, robot_xy: np.ndarray, radius: float = 0.3, min_duration: float = 5.0) -> list[Stall]:
    """The stalls of an episode: maximal stretches of at least ``min_duration`` s during which the robot stayed within
    ``radius`` m of its position at the stretch's start (greedy from the first sample; stalls do not overlap). A
    robot waiting for someone to pass, boxed in, or deadlocked stalls; one turning in place does too."""
    t = np.asarray(times, np.float64)
    p = np.asarray(robot_xy, np.float64)
    if p.shape != (len(t), 2):
        raise ValueError(f"stalls: robot_xy must have shape ({len(t)}, 2), got {p.shape}")
    out: list[Stall] = []
    i = 0
    while i < len(t):
        far = np.flatnonzero(np.hypot(*(p[i:] - p[i]).T) > radius)
        j = i + int(far[0]) - 1 if len(far) else len(t) - 1  # last sample still inside the radius
        if t[j] - t[i] >= min_duration:
            out.append(Stall(float(t[i]), float(t[j]), (float(p[i, 0]), float(p[i, 1]))))
            i = j + 1
        else:
            i += 1
    return out


def is_deadlock(stall: Stall | None, end_time: float, reached_goal: bool, min_duration: float = 10.0) -> bool:
    """An episode ends in deadlock when it missed its goal and its last stall, at least ``min_duration`` s long,
    lasted to the end."""
    return (
        stall is not None and not reached_goal and stall.end >= end_time - 1e-9 and stall.duration >= min_duration
    )


def summarize_navigation(results: Sequence[NavigationResult]) -> dict:
    """Over episodes: success rate, collision rate (episodes with a collision), mean time to goal of the successes,
    mean path length, mean minimum separation and mean discomfort time."""
    if not results:
        raise ValueError("summarize_navigation: no episodes")
    ok = [r for r in results if r.success]
    return {
        "episodes": len(results),
        "success_rate": len(ok) / len(results),
        "collision_rate": sum(r.collision_count > 0 for r in results) / len(results),
        "collisions": int(sum(r.collision_count for r in results)),
        "time_to_goal": float(np.mean([r.time_to_goal for r in ok])) if ok else float("nan"),
        "path_length": float(np.mean([r.path_length for r in results])),
        "min_separation": float(np.mean([r.min_separation for r in results])),
        "discomfort_time": float(np.mean([r.discomfort_time for r in results])),
    }
