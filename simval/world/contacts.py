"""Contacts of the robot: what it touches, and when a contact begins (``CollisionEvent``).

The robot's geoms have ``contype 2``; agents and solid static geoms ``conaffinity 2``, so MuJoCo reports exactly the
robot's contacts. Lazy detection (default): at each behaviour update the agents that could reach the robot before the
next one are listed (a conservative bound on both speeds), with the earliest time a contact is possible; at the
substeps only they are placed and tested, first by box overlap (their ground-truth boxes against the robot's
footprint box), then by MuJoCo with collision detection switched on for those whose boxes touch. Contacts with static
geometry alone run on the small model of the map and the robot. ``lazy=False`` is the reference: kinematics and
collision detection of every agent at every substep. The readable references of the fast substep test are
``_poses_ahead`` and ``_boxes_touch_robot`` (tests compare them with ``_candidate_poses`` and ``_candidates_touch``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from simval.world.agents import AgentState
from simval.world.followers import PathFollowers
from simval.world.gait import limb_angles, stride_length
from simval.world.physics import ROBOT_ID, BoxGeometry, Physics
from simval.world.robot import DiffDrive, WheelchairConfig
from simval.world.scene import COLLISION_BIT
from simval.world.social_force import Obstacles

REACH_MARGIN = 0.3  # m, added to the conservative radii when deciding what could touch the robot
BOX_MARGIN = 0.01  # m, added to the half extents of the agents' boxes in the overlap test
EPS = 1e-9  # s, tolerance of time comparisons


@dataclass(frozen=True)
class CollisionEvent:
    time: float  # s, when the contact began
    other: int | str  # track id of the agent hit, or the name of the static geom
    robot_geom: str  # the robot's geom in contact
    depth: float  # m, penetration at the first contact substep


class Contacts:
    """Contact detection for ``robot`` in ``physics``; new contacts are appended to ``collisions``.

    ``pose_world()`` writes every moving agent and the robot into MjData and runs the kinematics (the world's job:
    it knows the limbs); the candidate test places the few agents it needs itself and marks the kinematics stale.
    """

    def __init__(
        self,
        physics: Physics,
        state: AgentState,
        boxes: BoxGeometry,
        robot: DiffDrive,
        wheelchair: WheelchairConfig,
        static_obstacles: Obstacles,
        followers: PathFollowers,
        walking: np.ndarray,
        pose_world: Callable[[], None],
        lazy: bool = True,
    ):
        self.physics, self.state, self.boxes, self.robot = physics, state, boxes, robot
        self.wheelchair, self.static_obstacles, self.followers = wheelchair, static_obstacles, followers
        self.walking, self.pose_world, self.lazy = walking, pose_world, lazy
        self.collisions: list[CollisionEvent] = []
        self.touching: set = set()  # what the robot touches now (track ids, static geom names)
        self._setup_reach()

    def _setup_reach(self) -> None:
        """Radii for the reach test, and collision detection switched off for every agent until one comes near."""
        m, off, size = self.physics.model, self.boxes.offset, self.boxes.size
        self._agent_reach = np.hypot(off[:, 0], off[:, 1]) + 0.5 * np.hypot(size[:, 0], size[:, 1])  # (N,) m
        self._robot_reach = self.boxes.robot_extent + REACH_MARGIN  # m
        self._agent_geoms = [np.flatnonzero(self.physics.geom_agent_ids == tid) for tid in self.state.track_id]
        self._agent_bodies = [np.unique(m.geom_bodyid[g]) for g in self._agent_geoms]
        self._enabled = np.zeros(len(self._agent_geoms), dtype=bool)
        for a in range(len(self._agent_geoms)):
            self._enable_agent(a, not self.lazy)
        self._static_check_xy = np.array([np.inf, np.inf])
        self._static_clearance = 0.0
        self.quiet = False  # nothing can touch the robot before the next behaviour update
        self._candidates = np.zeros(0, dtype=np.int64)  # agents that may reach the robot before the next update
        self._contact_from = 0.0  # s, no contact is possible before this time (until the next update)
        self._prepare_candidates()

    # ---------------------------------------------------------------- per behaviour update
    def plan(self, now: float, horizon: float) -> None:
        """After a behaviour update at ``now``: the candidates and ``quiet`` for the next ``horizon`` seconds."""
        self.quiet = self.lazy and self._nothing_within_reach(now, horizon)

    def _nothing_within_reach(self, now: float, horizon: float) -> bool:
        """True when no agent and no solid static geom can come within reach of the robot in ``horizon`` seconds
        (agents keep their velocity until the next behaviour update; the robot is bounded by its top speed)."""
        st = self.state
        robot_xy = np.array([self.robot.x, self.robot.y])
        c = self.wheelchair  # fastest the robot can go before the next update
        v_robot = min(max(c.max_speed, c.max_reverse), abs(self.robot.v) + c.max_accel * horizon)
        speed = np.sqrt(st.vel[:, 0] ** 2 + st.vel[:, 1] ** 2)
        dist = np.sqrt((st.pos[:, 0] - robot_xy[0]) ** 2 + (st.pos[:, 1] - robot_xy[1]) ** 2)
        travel = (speed + v_robot) * horizon
        self._candidates = np.flatnonzero(dist - travel < self._agent_reach + self._robot_reach)
        self._static_near(robot_xy)  # refresh the clearance
        clearance = self._static_clearance - float(np.hypot(*(robot_xy - self._static_check_xy)))
        # earliest time a contact test can succeed: separations shrink at most at the summed speeds
        cand = self._candidates
        extent = self.boxes.robot_extent
        wait = (dist[cand] - self._agent_reach[cand] - extent) / np.maximum(speed[cand] + v_robot, 1e-9)
        wait_static = (clearance - self._robot_reach) / max(v_robot, 1e-9)
        self._contact_from = now + max(0.0, min(wait.min(initial=np.inf), wait_static))
        self._prepare_candidates()
        if len(cand):
            return False
        return clearance - v_robot * horizon >= self._robot_reach

    def _prepare_candidates(self) -> None:
        """Per-candidate constants of the substep contact test, gathered once per behaviour update (the fancy-index
        copies would otherwise be made at every substep)."""
        st, cand, size = self.state, self._candidates, self.boxes.size
        limb_qpos = self.physics.limb_qpos
        self._cand_off = self.boxes.offset[cand]  # (K, 3) m, box centre in the agent frame
        self._cand_half = 0.5 * size[cand, :2] + BOX_MARGIN  # (K, 2) m, half extents with the margin
        self._cand_yaw_rate = st.yaw_rate[cand]  # (K,) rad/s, constant until the next update
        on_path = self.followers.mask[cand]
        self._cand_on_path = on_path if on_path.any() else None
        self._cand_followers = cand[on_path]
        self._cand_mocap = self.physics.mocap[cand]
        limbs = limb_qpos[cand, 0] >= 0
        c = cand[limbs]
        self._cand_limbs = limbs if self.walking[c].any() else None  # limb angles are written only when walking
        self._cand_limb_agents = c
        self._cand_limb_qpos = limb_qpos[c].ravel()
        self._cand_limb_walk = self.walking[c]
        self._cand_limb_stride = stride_length(size[c, 2])  # (L,) m per gait cycle
        self._cand_box_list = list(zip(*self._cand_off[:, :2].T.tolist(), *self._cand_half.T.tolist(), strict=True))
        self._enabled_outside = True  # agents enabled before this update may have left the candidates

    # ---------------------------------------------------------------- per substep
    def substep(self, now: float, dt: float) -> None:
        """Contacts at ``now``, ``dt`` after the stored agent state (the robot already moved)."""
        if not self.quiet and now >= self._contact_from - EPS:
            self._collide_candidates(now, dt)
        else:
            self.touching = set()  # nothing can touch the robot yet

    def collide(self, now: float) -> None:
        """Contact detection for the robot against whatever is within reach now; records new collisions."""
        st = self.state
        robot_xy = np.array([self.robot.x, self.robot.y])
        near = np.hypot(st.pos[:, 0] - robot_xy[0], st.pos[:, 1] - robot_xy[1])
        near = near < self._agent_reach + self.boxes.robot_extent
        if not self.lazy:
            near[:] = True
        for a in np.flatnonzero(near != self._enabled):
            self._enable_agent(int(a), bool(near[a]))
        if not self.lazy or near.any() or self._static_near(robot_xy):
            self.pose_world()
            self._update_contacts(now)
        else:
            self.touching = set()

    def _collide_candidates(self, now: float, dt: float) -> None:
        """Only the candidate agents are placed (``dt`` after the stored state) and tested; the others cannot touch
        the robot before the next behaviour update."""
        cand = self._candidates
        if len(cand):
            pos, yaw = self._candidate_poses(dt)
            near = self._candidates_touch(pos, yaw)  # (K,)
        else:
            near = np.zeros(0, dtype=bool)
        if self._enabled_outside:  # first test since the update: switch off whoever is no longer a candidate
            full = np.zeros(len(self._enabled), dtype=bool)
            full[cand] = near
            changed = np.flatnonzero(full != self._enabled)
            self._enabled_outside = False
        else:
            changed = cand[near != self._enabled[cand]]
        for a in changed:
            self._enable_agent(int(a), not self._enabled[a])
        if not near.any():
            if self._static_near(np.array([self.robot.x, self.robot.y])):
                self._update_contacts(now, static_only=True)
            else:
                self.touching = set()
            return
        physics = self.physics
        physics.place_agents(self._cand_mocap, pos, yaw)
        if self._cand_limbs is not None:
            c = self._cand_limb_agents
            speed = np.hypot(self.state.vel[c, 0], self.state.vel[c, 1]) * self._cand_limb_walk
            physics.data.qpos[self._cand_limb_qpos] = limb_angles(speed, self._candidate_phases(dt))
        physics.place_robot(self.robot.x, self.robot.y, self.robot.yaw)
        physics.kinematics()
        physics.stale = True  # the other agents' bodies are not at this instant: refresh at the end
        self._update_contacts(now)

    # ---------------------------------------------------------------- poses and box tests
    def _poses_ahead(self, idx: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, 2) positions, (K,) yaws and gait phases of agents ``idx`` dt seconds after their stored state (the
        motion the world integrates), without changing the state (readable reference of ``_candidate_poses`` +
        ``_candidate_phases``)."""
        st = self.state
        pos = st.pos[idx] + st.vel[idx] * dt  # walkers; standing and parked agents have zero velocity
        yaw = st.yaw[idx] + st.yaw_rate[idx] * dt
        on_path = self.followers.mask[idx]
        if on_path.any():
            pos[on_path], yaw[on_path] = self.followers.poses_ahead(idx[on_path], dt)
        speed = np.hypot(st.vel[idx, 0], st.vel[idx, 1])
        phase = st.gait_phase[idx] + 2 * np.pi * speed / stride_length(self.boxes.size[idx, 2]) * dt
        return pos, yaw, phase

    def _candidate_poses(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``_poses_ahead(self._candidates, dt)[:2]`` from the per-update constants."""
        st, cand = self.state, self._candidates
        pos = st.pos[cand] + st.vel[cand] * dt
        yaw = st.yaw[cand] + self._cand_yaw_rate * dt
        on_path = self._cand_on_path
        if on_path is not None:
            pos[on_path], yaw[on_path] = self.followers.poses_ahead(self._cand_followers, dt)
        return pos, yaw

    def _candidate_phases(self, dt: float) -> np.ndarray:
        """(L,) gait phases of the candidates with limbs, dt after the stored state (as in ``_poses_ahead``)."""
        st, c = self.state, self._cand_limb_agents
        speed = np.hypot(st.vel[c, 0], st.vel[c, 1])
        return st.gait_phase[c] + 2 * np.pi * speed / self._cand_limb_stride * dt

    def _boxes_touch_robot(self, idx: np.ndarray, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(K,) bool: the agents' ground-truth boxes (which enclose their geoms) at the given poses overlap the
        robot's footprint box (which encloses its geoms), by the separating-axis test in the xy plane with the
        margin. No overlap, no contact possible."""
        half = 0.5 * self.boxes.size[idx, :2] + BOX_MARGIN
        off = self.boxes.offset[idx]
        cos, sin = np.cos(yaw), np.sin(yaw)
        ox, oy = off[:, 0], off[:, 1]
        ahx, ahy = half[:, 0], half[:, 1]
        rc, rs = math.cos(self.robot.yaw), math.sin(self.robot.yaw)
        cx, cy, rhx, rhy = self.boxes.robot_box
        ax = pos[:, 0] + cos * ox - sin * oy  # (K,) box centres
        ay = pos[:, 1] + sin * ox + cos * oy
        dx = ax - (self.robot.x + rc * cx - rs * cy)
        dy = ay - (self.robot.y + rs * cx + rc * cy)
        # axes of the robot box
        c1 = np.abs(cos * rc + sin * rs)  # |cos| of the angle between the agent's x and the robot's x
        s1 = np.abs(sin * rc - cos * rs)
        sep = np.abs(dx * rc + dy * rs) > rhx + ahx * c1 + ahy * s1
        sep |= np.abs(-dx * rs + dy * rc) > rhy + ahx * s1 + ahy * c1
        # axes of the agent box
        sep |= np.abs(dx * cos + dy * sin) > ahx + rhx * c1 + rhy * s1
        sep |= np.abs(-dx * sin + dy * cos) > ahy + rhx * s1 + rhy * c1
        return ~sep

    def _candidates_touch(self, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """``_boxes_touch_robot`` for the candidates, in scalar arithmetic: there are only a few of them (at most
        about ten in a 200-agent crowd), where numpy's per-call overhead dominates."""
        rc, rs = math.cos(self.robot.yaw), math.sin(self.robot.yaw)
        cx, cy, rhx, rhy = self.boxes.robot_box.tolist()
        rx = self.robot.x + rc * cx - rs * cy  # robot box centre
        ry = self.robot.y + rs * cx + rc * cy
        touch = []
        for (px, py), a, (ox, oy, ahx, ahy) in zip(pos.tolist(), yaw.tolist(), self._cand_box_list, strict=True):
            cos, sin = math.cos(a), math.sin(a)
            dx = px + cos * ox - sin * oy - rx
            dy = py + sin * ox + cos * oy - ry
            c1 = abs(cos * rc + sin * rs)
            s1 = abs(sin * rc - cos * rs)
            separated = (
                abs(dx * rc + dy * rs) > rhx + ahx * c1 + ahy * s1
                or abs(-dx * rs + dy * rc) > rhy + ahx * s1 + ahy * c1
                or abs(dx * cos + dy * sin) > ahx + rhx * c1 + rhy * s1
                or abs(-dx * sin + dy * cos) > ahy + rhx * s1 + rhy * c1
            )
            touch.append(not separated)
        return np.array(touch, dtype=bool)

    # ---------------------------------------------------------------- MuJoCo
    def _enable_agent(self, a: int, on: bool) -> None:
        value = COLLISION_BIT if on else 0
        self.physics.model.geom_conaffinity[self._agent_geoms[a]] = value
        self.physics.model.body_conaffinity[self._agent_bodies[a]] = value
        self._enabled[a] = on

    def _static_near(self, robot_xy: np.ndarray) -> bool:
        """Whether a solid static geom may be within reach. The clearance is recomputed only after the robot has
        moved half of it (it can only shrink by the distance moved)."""
        moved = float(np.hypot(*(robot_xy - self._static_check_xy)))
        if moved > 0.5 * self._static_clearance:
            self._static_clearance = float(self.static_obstacles.clearance(robot_xy[None])[0])
            self._static_check_xy = robot_xy.copy()
            moved = 0.0
        return self._static_clearance - moved < self._robot_reach

    def _update_contacts(self, now: float, static_only: bool = False) -> None:
        """Run collision detection and record the contacts that began. ``static_only``: on the small model of the
        map and the robot (no agent is within reach, so its kinematics are all that is needed)."""
        p = self.physics
        if static_only:
            m, d, owner = p.static_model, p.static_data, p.static_geom_owner
            d.qpos[p.static_robot_qpos] = (self.robot.x, self.robot.y, self.robot.yaw)
            mujoco.mj_kinematics(m, d)
        else:
            m, d, owner = p.model, p.data, p.geom_agent_ids
        mujoco.mj_collision(m, d)  # only the robot and the agents within reach can touch
        now_touching: dict = {}
        for g1, g2, dist in zip(
            d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon], d.contact.dist[: d.ncon], strict=True
        ):
            a1, a2 = owner[g1], owner[g2]
            if (a1 == ROBOT_ID) == (a2 == ROBOT_ID):
                continue
            robot_geom, other_geom, other_id = (g1, g2, a2) if a1 == ROBOT_ID else (g2, g1, a1)
            other = int(other_id) if other_id >= 0 else m.geom(int(other_geom)).name
            if other not in now_touching or -dist > now_touching[other][1]:
                now_touching[other] = (int(robot_geom), float(-dist))
        for other, (robot_geom, depth) in now_touching.items():
            if other not in self.touching:
                self.collisions.append(CollisionEvent(now, other, m.geom(robot_geom).name, depth))
        self.touching = set(now_touching)
