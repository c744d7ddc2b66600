"""The World: a MuJoCo model assembled from a scenario, agents driven kinematically by their behaviour models, the
wheelchair driven by differential-drive kinematics, contacts of the robot reported, and ground truth per frame.

Stepping: ``step(dt)`` accepts any ``dt > 0`` and advances in substeps of at most ``physics_dt``. Behaviour models
(social force, path following) update every ``behaviour_dt``; between updates agents move at constant velocity (path
followers at constant speed along their path), so the trajectory does not depend on how a caller slices time.

Nothing in the scene is dynamic, so MuJoCo's part is kinematics and contact detection (``mj_kinematics`` +
``mj_collision``; no constraint solve). Contacts are only possible when something is within reach of the robot: at a
substep where no agent and no solid static geom is within reach, both calls are skipped, and only the agents within
reach take part in collision detection (their geoms' conaffinity is switched on; the rest stay off). This is exact,
because reach is measured conservatively, and it keeps 200 agents far faster than real time. Kinematics are always
current when ``step`` returns (sensors read poses and cast rays then).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from perception.core.boxes import transform_boxes, wrap_angle
from perception.core.classes import ObjectClass
from perception.core.types import Truth
from simval.world.agents import AgentState, sample_agents, sample_look
from simval.world.materials import reflectivity_of
from simval.world.paths import CAR_DRIVING, CYCLIST_DRIVING, PathSet, stack_configs, yield_speed
from simval.world.robot import DiffDrive, WheelchairConfig
from simval.world.scenario import Behaviour, Scenario
from simval.world.scene import COLLISION_BIT, ROBOT_PREFIX, agent_prefix, build_scene
from simval.world.social_force import GroupIndex, Obstacles, SocialForceConfig, social_force_step

STATIC_ID, ROBOT_ID = -1, -2  # values of geom_agent_ids for static geometry and for the robot
PED_TURN_RATE = 4.0  # rad/s, fastest heading change of a walking pedestrian
GAIT_AMPLITUDE = 0.35  # rad, largest hip swing (arms swing 0.7 of it)
GAIT_STRIDE = 1.5  # m per gait cycle at the nominal height of 1.75 m
LIMB_JOINTS = ("hip_left", "hip_right", "shoulder_left", "shoulder_right")
LIMB_PHASE_SIGN = np.array([1.0, -1.0, -0.7, 0.7])  # (4,) opposite legs, arms against legs
REACH_MARGIN = 0.3  # m, added to the conservative radii when deciding what could touch the robot


def _compact(idx: np.ndarray) -> np.ndarray | slice:
    """A contiguous index array as a slice (views, in-place updates), anything else unchanged."""
    if len(idx) and idx[-1] - idx[0] == len(idx) - 1:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


@dataclass(frozen=True)
class AgentInfo:
    track_id: int
    cls: ObjectClass
    size: tuple[float, float, float]  # m (l, w, h) of the ground-truth box
    body: str  # name of the mocap root body, "agent_{track_id}/root"
    behaviour: Behaviour


@dataclass(frozen=True)
class CollisionEvent:
    time: float  # s, when the contact began
    other: int | str  # track id of the agent hit, or the name of the static geom
    robot_geom: str  # the robot's geom in contact
    depth: float  # m, penetration at the first contact substep


class World:
    def __init__(
        self,
        scenario: Scenario,
        seed: int | None = None,
        wheelchair: WheelchairConfig | None = None,
        social: SocialForceConfig | None = None,
        lazy_contacts: bool = True,
    ):
        """``lazy_contacts=False`` is the reference stepping: kinematics and collision detection of every agent at
        every physics substep (what the lazy path must reproduce; tests compare the two)."""
        self.scenario = scenario
        self.lazy_contacts = lazy_contacts
        self.seed = scenario.seed if seed is None else int(seed)
        self.wheelchair = wheelchair or WheelchairConfig()
        self.social = social or SocialForceConfig()
        self.rng = np.random.default_rng(self.seed)

        classes = [g.cls for g in scenario.agents for _ in range(g.count)]
        looks = [sample_look(self.rng, tid, cls) for tid, cls in enumerate(classes, start=1)]
        self.spec = build_scene(scenario.map_path, looks, self.wheelchair, scenario.physics_dt)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        # the map and the robot alone: contacts with static geometry when no agent is within reach
        self._static_model = build_scene(scenario.map_path, [], self.wheelchair, scenario.physics_dt).compile()
        self._static_data = mujoco.MjData(self._static_model)
        self._static_robot_qpos = [self._static_model.joint(ROBOT_PREFIX + j).qposadr[0] for j in ("x", "y", "yaw")]
        robot_body = self._static_model.body(ROBOT_PREFIX + "base").id
        self._static_geom_owner = np.where(self._static_model.geom_bodyid == robot_body, ROBOT_ID, STATIC_ID)
        self._index_model(looks)
        mujoco.mj_kinematics(self.model, self.data)
        self.static_obstacles = self._static_obstacles()
        self._check_inside_map()

        self.state: AgentState = sample_agents(scenario, self.rng, looks, self.static_obstacles)
        self._measure_boxes()
        beh = self.state.behaviour
        self._walk = np.array([b is Behaviour.WALK for b in beh], dtype=bool)
        self._path = np.array([b is Behaviour.PATH for b in beh], dtype=bool)
        self._parked = np.array([b is Behaviour.PARKED for b in beh], dtype=bool)
        # index sets as slices where contiguous (the usual case: groups are contiguous), which numpy updates in place
        moving = np.flatnonzero(self._walk | self._path)
        self._n_path = int(self._path.sum())
        self._walk_idx, self._path_idx = _compact(np.flatnonzero(self._walk)), _compact(np.flatnonzero(self._path))
        self._moving_idx, self._moving_mocap = _compact(moving), _compact(self._mocap[moving])
        self._limb_idx = _compact(np.flatnonzero(self._walk & (self._limb_qpos[:, 0] >= 0)))
        self._n_limbs = int((self._walk & (self._limb_qpos[:, 0] >= 0)).sum())
        self._limb_qpos_flat = _compact(self._limb_qpos[self._limb_idx].ravel())  # (4 W,) qpos addresses
        self._groups = GroupIndex.build(self.state.group[self._walk])  # walkers' groups never change
        self._paths = PathSet(self.state.paths)
        path_agents = np.flatnonzero(self._path)
        self._driving = stack_configs(
            [CYCLIST_DRIVING if self.state.cls[a] == ObjectClass.CYCLIST else CAR_DRIVING for a in path_agents]
        )
        movers = np.flatnonzero(~self._parked)  # what path followers yield to (and the robot, last)
        where_in_others = np.full(len(self._parked), -1)
        where_in_others[movers] = np.arange(len(movers))
        radius = np.where(self._path, 0.5 * self._box_size[:, 0], 0.35)[movers]  # m
        self._yield_to = (movers, np.concatenate([radius, [0.6]]), where_in_others)
        pidx = self.state.path_index[path_agents]
        self._path_members = [(int(p), np.flatnonzero(pidx == p)) for p in np.unique(pidx)]  # (path, followers)
        self._yaw_rate = np.zeros(len(beh))
        self._path_speed = np.where(self._path, self.state.speed_pref, 0.0)
        self._gait_phase = self.rng.uniform(0, 2 * np.pi, len(beh))
        self.obstacles = self._with_parked_cars(self.static_obstacles)
        self._setup_reach()

        sx, sy, syaw = scenario.robot.start
        self.robot = DiffDrive(self.wheelchair, x=sx, y=sy, yaw=syaw)
        self.robot.set_command(*scenario.robot.command)

        self.time = 0.0
        self._tick = 0  # physics substeps taken
        self._next_behaviour = 0.0
        self._next_sample = 0.0
        self._contacts: set = set()
        self.collisions: list[CollisionEvent] = []
        self._hist_t: list[float] = []
        self._hist: list[np.ndarray] = []
        self._hist_cache: dict[int, np.ndarray] | None = None
        self._robot_hist: list[tuple[float, float, float, float]] = []
        self._write_state(self._mocap, np.arange(len(self.state.pos)))
        self._collide()
        self._sample_history()
        self._refresh_kinematics()

    # ---------------------------------------------------------------- model indexing (all by name)
    def _index_model(self, looks) -> None:
        m = self.model
        self.agents_by_id: dict[int, int] = {}  # track id -> agent index
        self._mocap = np.zeros(len(looks), dtype=np.int64)
        body_agent = np.full(m.nbody, STATIC_ID, dtype=np.int64)
        for a, look in enumerate(looks):
            body = m.body(agent_prefix(look.track_id) + "root")
            self._mocap[a] = body.mocapid[0]
            self.agents_by_id[look.track_id] = a
        root_of = m.body_rootid
        root_to_tid = {m.body(agent_prefix(lk.track_id) + "root").id: lk.track_id for lk in looks}
        robot_root = m.body(ROBOT_PREFIX + "base").id
        for b in range(1, m.nbody):
            r = int(root_of[b])
            if r in root_to_tid:
                body_agent[b] = root_to_tid[r]
            elif r == robot_root:
                body_agent[b] = ROBOT_ID
        self.geom_agent_ids = body_agent[m.geom_bodyid]  # (ngeom,)
        self.robot_body_ids = np.flatnonzero(body_agent == ROBOT_ID)
        self.geom_reflectivity = np.zeros(m.ngeom)
        for g in range(m.ngeom):
            mat = int(m.geom_matid[g])
            if mat < 0:
                raise ValueError(f"geom {m.geom(g).name!r} has no material, so no LiDAR reflectivity")
            self.geom_reflectivity[g] = reflectivity_of(m.material(mat).name)
        self._robot_qpos = np.array([m.joint(ROBOT_PREFIX + j).qposadr[0] for j in ("x", "y", "yaw")])
        self._limb_qpos = np.full((len(looks), 4), -1, dtype=np.int64)
        for a, look in enumerate(looks):
            if look.cls is ObjectClass.PEDESTRIAN:
                pre = agent_prefix(look.track_id)
                self._limb_qpos[a] = [m.joint(pre + j).qposadr[0] for j in LIMB_JOINTS]

    def _check_inside_map(self) -> None:
        """Every position the scenario names (robot start and goal, regions, positions, goals, paths) must lie on
        the map's floor. Raises ValueError naming the file, the field and the value."""
        sc = self.scenario
        floor = self.model.geom("floor")
        (cx, cy), (hx, hy) = self.data.geom_xpos[floor.id][:2], self.model.geom_size[floor.id][:2]
        x0, x1, y0, y1 = cx - hx, cx + hx, cy - hy, cy + hy

        def check(field: str, points) -> None:
            for p in points:
                if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
                    raise ValueError(
                        f"{sc.source}: {field}: {[float(v) for v in p]} lies outside the map {sc.map!r} "
                        f"(x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}] m)"
                    )

        check("robot.start", [sc.robot.start[:2]])
        check("robot.goal", [sc.robot.goal])
        for i, g in enumerate(sc.agents):
            for name, region in (("spawn", g.spawn), ("goal", g.goal)):
                if region is not None:
                    (rx, ry), (sx, sy) = region.center, region.size
                    corners = [(rx + a * sx / 2, ry + b * sy / 2) for a in (-1, 1) for b in (-1, 1)]
                    check(f"agents[{i}].{name}", corners)
            check(f"agents[{i}].positions", [p[:2] for p in g.positions])
            check(f"agents[{i}].goals", g.goals)
            check(f"agents[{i}].path", g.path)

    def _static_obstacles(self) -> Obstacles:
        """Footprints of the solid static geoms (boxes, or circles for vertical round geoms)."""
        m, d = self.model, self.data
        boxes, circles = [], []
        for g in np.flatnonzero((self.geom_agent_ids == STATIC_ID) & (m.geom_conaffinity & COLLISION_BIT > 0)):
            pos, R, size, gtype = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g], int(m.geom_type[g])
            vertical = abs(R[2, 2]) > 0.999
            if gtype in (int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE)) and vertical:
                circles.append([pos[0], pos[1], size[0]])
            elif gtype == int(mujoco.mjtGeom.mjGEOM_SPHERE):
                circles.append([pos[0], pos[1], size[0]])
            elif gtype == int(mujoco.mjtGeom.mjGEOM_BOX) and vertical:
                boxes.append([pos[0], pos[1], size[0], size[1], math.atan2(R[1, 0], R[0, 0])])
            else:  # anything else: its axis-aligned bounding box
                c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
                corners = pos + (c + h * np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T) @ R.T
                lo, hi = corners.min(axis=0), corners.max(axis=0)
                boxes.append([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, 0.0])
        return Obstacles(np.array(boxes).reshape(-1, 5), np.array(circles).reshape(-1, 3))

    def _measure_boxes(self) -> None:
        """Ground-truth box of every proxy, measured from its geoms in its root frame (walkers at full stride)."""
        m, d = self.model, self.data
        st = self.state
        n = len(st.track_id)
        d.mocap_pos[:] = 0.0
        d.mocap_quat[:] = [1.0, 0.0, 0.0, 0.0]
        walk = np.array([b is Behaviour.WALK for b in st.behaviour], dtype=bool)
        limbs = self._limb_qpos[walk & (self._limb_qpos[:, 0] >= 0)]  # (W, 4) qpos addresses
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T  # (8, 3)
        local = m.geom_aabb[:, None, :3] + m.geom_aabb[:, None, 3:] * signs[None]  # (G, 8, 3)
        lo, hi = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)
        owner = self.geom_agent_ids
        agent_of_geom = np.array([self.agents_by_id.get(int(t), -1) for t in owner])  # (G,) agent index or -1
        for phase in np.linspace(-1.0, 1.0, 17):  # walkers through their whole stride, the others as they stand
            d.qpos[limbs] = phase * GAIT_AMPLITUDE * LIMB_PHASE_SIGN
            mujoco.mj_kinematics(m, d)
            world = np.einsum("gij,gkj->gki", d.geom_xmat.reshape(-1, 3, 3), local) + d.geom_xpos[:, None, :]
            sel = agent_of_geom >= 0
            np.minimum.at(lo, agent_of_geom[sel], world[sel].min(axis=1))
            np.maximum.at(hi, agent_of_geom[sel], world[sel].max(axis=1))
        robot_pts = world[self.geom_agent_ids == ROBOT_ID].reshape(-1, 3)  # the base is at the origin too
        self._robot_extent = float(np.hypot(robot_pts[:, 0], robot_pts[:, 1]).max())  # m, farthest geom point
        lo_r, hi_r = robot_pts.min(axis=0), robot_pts.max(axis=0)
        self._robot_box = np.array([*(lo_r[:2] + hi_r[:2]) / 2, *(hi_r[:2] - lo_r[:2]) / 2])  # cx, cy, hx, hy
        self._box_offset = (lo + hi) / 2  # (N, 3) box centre in the root frame
        self._box_size = hi - lo  # (N, 3) l, w, h
        d.qpos[:] = 0.0
        self.agents = [
            AgentInfo(
                int(tid),
                ObjectClass(int(c)),
                tuple(float(v) for v in self._box_size[a]),
                agent_prefix(int(tid)) + "root",
                st.behaviour[a],
            )
            for a, (tid, c) in enumerate(zip(st.track_id, st.cls, strict=True))
        ]

    def _with_parked_cars(self, obstacles: Obstacles) -> Obstacles:
        if not self._parked.any():
            return obstacles
        boxes = self._boxes_world()[self._parked]
        extra = np.stack([boxes[:, 0], boxes[:, 1], boxes[:, 3] / 2, boxes[:, 4] / 2, boxes[:, 6]], axis=1)
        return Obstacles(np.concatenate([obstacles.boxes, extra]), obstacles.circles)

    # ---------------------------------------------------------------- public API
    def set_robot_command(self, v: float, omega: float) -> None:
        """Command the wheelchair (m/s, rad/s); clipped to the WheelchairConfig limits."""
        self.robot.set_command(v, omega)

    def step(self, dt: float, command: tuple[float, float] | None = None) -> None:
        """Advance the world by ``dt`` seconds (any dt > 0)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"World.step: dt must be a positive number of seconds, got {dt!r}")
        if command is not None:
            self.set_robot_command(*command)
        end = self.time + dt
        eps = 1e-9
        while self.time < end - eps:
            if self.time >= self._next_behaviour - eps:
                self._update_behaviours()
                self._next_behaviour += self.scenario.behaviour_dt
                self._quiet = self.lazy_contacts and self._nothing_within_reach(self.scenario.behaviour_dt)
            seg_end = min(end, self._next_behaviour, self._next_sample)
            h_seg = seg_end - self.time
            if self.lazy_contacts:
                # agents move linearly until the next behaviour update: substeps only move the robot and test the
                # few agents that can reach it (none when quiet); everyone else moves once, at the segment's end
                pieces = max(1, math.ceil(h_seg / self.scenario.physics_dt - 1e-6))
                t0 = self.time
                for k in range(1, pieces + 1):
                    self.robot.step(h_seg / pieces)
                    t = t0 + h_seg * k / pieces
                    if not self._quiet and t >= self._contact_from - eps:
                        self.time = t  # contact events carry the substep's time
                        self._collide_candidates(h_seg * k / pieces)
                    else:
                        self._contacts = set()  # nothing can touch the robot yet
                self._tick += pieces
                self._integrate_agents(h_seg)
                self.time = t0 + h_seg if abs(t0 + h_seg - seg_end) > eps else seg_end
                self._kinematics_stale = True
                if self._quiet:
                    self._contacts = set()
            else:  # reference: every agent integrated, kinematics and contacts of everything at every substep
                h = min(self.scenario.physics_dt, h_seg)
                self._integrate_agents(h)
                self.robot.step(h)
                self._tick += 1
                self.time = seg_end if h_seg - h < eps else self.time + h
                self._kinematics_stale = True
                self._collide()
            self.data.time = self.time
            if self.time >= self._next_sample - eps:
                self._sample_history()
        self._refresh_kinematics()

    def robot_pose(self) -> np.ndarray:
        """(4, 4) world-from-base of the wheelchair."""
        return self._body_pose(ROBOT_PREFIX + "base")

    def _body_pose(self, name: str) -> np.ndarray:
        body = self.model.body(name)
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[body.id].reshape(3, 3)
        T[:3, 3] = self.data.xpos[body.id]
        return T

    def site_pose(self, name: str) -> np.ndarray:
        """(4, 4) world-from-site, e.g. ``site_pose("robot/lidar")``."""
        try:
            site = self.model.site(name)
        except KeyError:
            raise ValueError(f"no site named {name!r}") from None
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[site.id].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[site.id]
        return T

    def truth(self, ego_pose: np.ndarray | None = None) -> Truth:
        """Ground truth now. Boxes in the ego (LiDAR) frame of ``ego_pose`` (default: the LiDAR site now)."""
        ego = self.site_pose(ROBOT_PREFIX + "lidar") if ego_pose is None else np.asarray(ego_pose, dtype=np.float64)
        boxes_world = self._boxes_world()
        n = len(boxes_world)
        vel = np.zeros((n, 3))
        vel[:, :2] = self.state.vel
        return Truth(
            boxes=transform_boxes(boxes_world, np.linalg.inv(ego)),
            labels=self.state.cls.astype(np.int64),
            track_ids=self.state.track_id.copy(),
            boxes_world=boxes_world,
            velocities=vel,
            num_points=np.zeros(n, dtype=np.int64),
            visible=np.zeros(n),
            occlusion=np.zeros(n, dtype=np.int64),
            ego_pose=ego,
            timestamp=self.time,
        )

    @property
    def history(self) -> dict[int, np.ndarray]:
        """Per track id, (T, 4) arrays of (time, x, y, yaw) of the box centre, sampled at every sensor frame so far."""
        if self._hist_cache is None:
            t = np.asarray(self._hist_t)[:, None]  # (T, 1)
            h = np.stack(self._hist)  # (T, N, 3)
            self._hist_cache = {
                int(tid): np.concatenate([t, h[:, a]], axis=1) for a, tid in enumerate(self.state.track_id)
            }
        return self._hist_cache

    @property
    def robot_history(self) -> np.ndarray:
        """(T, 4) (time, x, y, yaw) of the wheelchair base at every sensor frame so far."""
        return np.array(self._robot_hist)

    def state_hash(self) -> str:
        """SHA-256 of the agents' and the robot's state (for determinism checks)."""
        h = hashlib.sha256()
        for arr in (
            self.data.mocap_pos,
            self.data.mocap_quat,
            self.data.qpos,
            self.state.vel,
            np.array([self.time, self.robot.x, self.robot.y, self.robot.yaw, self.robot.v]),
        ):
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        return h.hexdigest()

    # ---------------------------------------------------------------- internals
    def _boxes_world(self) -> np.ndarray:
        st = self.state
        c, s = np.cos(st.yaw), np.sin(st.yaw)
        off = self._box_offset
        boxes = np.empty((len(st.yaw), 7))
        boxes[:, 0] = st.pos[:, 0] + c * off[:, 0] - s * off[:, 1]
        boxes[:, 1] = st.pos[:, 1] + s * off[:, 0] + c * off[:, 1]
        boxes[:, 2] = off[:, 2]
        boxes[:, 3:6] = self._box_size
        boxes[:, 6] = wrap_angle(st.yaw)
        return boxes

    def _update_behaviours(self) -> None:
        st, dt = self.state, self.scenario.behaviour_dt
        walk, path = self._walk, self._path
        robot_xy = np.array([self.robot.x, self.robot.y])
        if walk.any():
            self._new_goals()
            src_pos, src_vel = self._force_sources(~walk, robot_xy)
            st.vel[walk] = social_force_step(
                self.social,
                st.pos[walk],
                st.vel[walk],
                st.goal[walk],
                st.speed_pref[walk],
                self._groups,
                src_pos,
                src_vel,
                self.obstacles,
                dt,
            )
            speed = np.hypot(st.vel[walk, 0], st.vel[walk, 1])
            target = np.where(speed > 0.2, np.arctan2(st.vel[walk, 1], st.vel[walk, 0]), st.yaw[walk])
            turn = np.clip(wrap_angle(target - st.yaw[walk]), -PED_TURN_RATE * dt, PED_TURN_RATE * dt)
            self._yaw_rate[walk] = turn / dt
        if path.any():
            self._update_path_speeds(robot_xy, dt)

    def _new_goals(self) -> None:
        """Walkers at their goal get a new one from their goal region (a group moves on together)."""
        st = self.state
        reached = self._walk & (np.hypot(*(st.goal - st.pos).T) < max(1.0, 2 * self.social.goal_threshold))
        done: set[int] = set()
        for a in np.flatnonzero(reached):
            region = st.goal_region[a]
            if region is None:
                continue
            members = np.flatnonzero(st.group == st.group[a]) if st.group[a] >= 0 else np.array([a])
            key = int(members[0])
            if key in done:
                continue
            done.add(key)
            st.goal[members] = self._draw_goal(region, st.pos[a])

    def _draw_goal(self, region, start) -> np.ndarray:
        for _ in range(200):
            g = np.array(region.center) + (self.rng.uniform(-0.5, 0.5, 2) * np.array(region.size))
            far = np.hypot(*(g - start)) >= min(5.0, 0.4 * max(region.size))
            if far and self.obstacles.clearance(g[None])[0] >= 0.5:
                return g
        return np.array(start, dtype=np.float64)

    def _force_sources(self, mask: np.ndarray, robot_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Agents that push walkers without being moved by the social force: standing pedestrians, cyclists and
        cars (three points along their length: centre and +-1/3 of it; parked cars are obstacles instead) and the
        robot (two points)."""
        st = self.state
        pos, vel = [st.pos[mask & ~self._parked]], [st.vel[mask & ~self._parked]]
        p = self._path_idx
        if self._n_path:
            axis = np.stack([np.cos(st.yaw[p]), np.sin(st.yaw[p])], axis=1) * (0.66 * 0.5 * self._box_size[p, :1])
            pos += [st.pos[p] - axis, st.pos[p] + axis]
            vel += [st.vel[p], st.vel[p]]
        axis = 0.3 * np.array([math.cos(self.robot.yaw), math.sin(self.robot.yaw)])
        pos.append(np.stack([robot_xy - axis, robot_xy + axis]))
        vel.append(np.stack([self.robot.velocity] * 2))
        return np.concatenate(pos), np.concatenate(vel)

    def _update_path_speeds(self, robot_xy: np.ndarray, dt: float) -> None:
        """Target speeds of the path followers (cruise, curves, end of an open path, what is ahead), reached
        within their acceleration and braking limits."""
        st = self.state
        idx, cfg = self._path_idx, self._driving
        movers, others_radius, where_in_others = self._yield_to
        others_pos = np.concatenate([st.pos[movers], robot_xy[None]])
        v = self._path_speed[idx]
        target = st.speed_pref[idx].copy()
        stop_dist = v * v / (2 * cfg.decel) + 2.0
        s_now = st.s[idx]
        for pi, on in self._path_members:
            path = st.paths[pi]
            limit = path.curve_speed(s_now[on], stop_dist[on], cfg.lateral_accel[on])
            limit = np.minimum(limit, np.sqrt(2 * cfg.decel[on] * np.maximum(path.remaining(s_now[on]), 0)))
            target[on] = np.minimum(target[on], limit)
        half_l, half_w = 0.5 * self._box_size[idx, 0], 0.5 * self._box_size[idx, 1]
        others_vel = np.concatenate([st.vel[movers], self.robot.velocity[None]])
        ahead = yield_speed(
            cfg,
            st.pos[idx],
            st.yaw[idx],
            half_l,
            half_w,
            others_pos,
            others_radius,
            where_in_others[idx],
            vel=st.vel[idx],
            others_vel=others_vel,
        )

        target = np.minimum(target, ahead)
        self._path_speed[idx] = v + np.clip(target - v, -cfg.decel * dt, cfg.accel * dt)

    def _integrate_agents(self, h: float) -> None:
        """Advance every agent by h seconds at its current velocity (path followers at their current speed)."""
        st = self.state
        walk = self._walk_idx
        st.pos[walk] += st.vel[walk] * h
        st.yaw[walk] = wrap_angle(st.yaw[walk] + self._yaw_rate[walk] * h)
        if self._n_path:
            idx = self._path_idx
            pidx = st.path_index[idx]
            st.s[idx] = self._paths.wrap(pidx, st.s[idx] + self._path_speed[idx] * h)
            st.pos[idx], st.yaw[idx] = self._paths.pose(pidx, st.s[idx])
            st.vel[idx, 0] = self._path_speed[idx] * np.cos(st.yaw[idx])
            st.vel[idx, 1] = self._path_speed[idx] * np.sin(st.yaw[idx])
        limbs = self._limb_idx
        speed = np.hypot(st.vel[limbs, 0], st.vel[limbs, 1])
        self._gait_phase[limbs] += 2 * np.pi * speed / (GAIT_STRIDE * self._box_size[limbs, 2] / 1.75) * h

    def _write_state(self, mocap: np.ndarray, agents: np.ndarray) -> None:
        """Write agent poses (mocap), limb angles and the robot's joints into MjData (kinematics not yet run)."""
        st, d = self.state, self.data
        d.mocap_pos[mocap, :2] = st.pos[agents]
        half = 0.5 * st.yaw[agents]
        d.mocap_quat[mocap, 0] = np.cos(half)
        d.mocap_quat[mocap, 3] = np.sin(half)
        limbs = self._limb_idx
        if self._n_limbs:
            speed = np.hypot(st.vel[limbs, 0], st.vel[limbs, 1])
            amp = np.minimum(GAIT_AMPLITUDE, 0.3 * speed)  # (W,) rad
            d.qpos[self._limb_qpos_flat] = ((amp * np.sin(self._gait_phase[limbs]))[:, None] * LIMB_PHASE_SIGN).ravel()
        d.qpos[self._robot_qpos] = (self.robot.x, self.robot.y, self.robot.yaw)
        self._kinematics_stale = True

    def _refresh_kinematics(self) -> None:
        """Poses of bodies, geoms, sites and cameras for the current state (what sensors read)."""
        if self._kinematics_stale:
            self._write_state(self._moving_mocap, self._moving_idx)
            mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._kinematics_stale = False

    def _setup_reach(self) -> None:
        """Radii for the reach test, and collision detection switched off for every agent until one comes near."""
        m = self.model
        off = np.hypot(self._box_offset[:, 0], self._box_offset[:, 1])
        self._agent_reach = off + 0.5 * np.hypot(self._box_size[:, 0], self._box_size[:, 1])  # (N,) m
        self._robot_reach = self._robot_extent + REACH_MARGIN  # m
        self._agent_geoms = [np.flatnonzero(self.geom_agent_ids == tid) for tid in self.state.track_id]
        self._agent_bodies = [np.unique(m.geom_bodyid[g]) for g in self._agent_geoms]
        self._enabled = np.zeros(len(self._agent_geoms), dtype=bool)
        for a in range(len(self._agent_geoms)):
            self._enable_agent(a, not self.lazy_contacts)
        self._static_check_xy = np.array([np.inf, np.inf])
        self._static_clearance = 0.0
        self._quiet = False
        self._candidates = np.zeros(0, dtype=np.int64)  # agents that may reach the robot before the next update
        self._contact_from = 0.0  # s, no contact is possible before this time (until the next update)
        self._prepare_candidates()

    def _nothing_within_reach(self, horizon: float) -> bool:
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
        wait = (dist[cand] - self._agent_reach[cand] - self._robot_extent) / np.maximum(speed[cand] + v_robot, 1e-9)
        wait_static = (clearance - self._robot_reach) / max(v_robot, 1e-9)
        self._contact_from = self.time + max(0.0, min(wait.min(initial=np.inf), wait_static))
        self._prepare_candidates()
        if len(cand):
            return False
        return clearance - v_robot * horizon >= self._robot_reach

    def _enable_agent(self, a: int, on: bool) -> None:
        value = COLLISION_BIT if on else 0
        self.model.geom_conaffinity[self._agent_geoms[a]] = value
        self.model.body_conaffinity[self._agent_bodies[a]] = value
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

    def _collide(self) -> None:
        """Contact detection for the robot against whatever is within reach; records new collisions."""
        st = self.state
        robot_xy = np.array([self.robot.x, self.robot.y])
        near = np.hypot(st.pos[:, 0] - robot_xy[0], st.pos[:, 1] - robot_xy[1]) < self._agent_reach + self._robot_extent
        if not self.lazy_contacts:
            near[:] = True
        for a in np.flatnonzero(near != self._enabled):
            self._enable_agent(int(a), bool(near[a]))
        if not self.lazy_contacts or near.any() or self._static_near(robot_xy):
            self._write_state(self._moving_mocap, self._moving_idx)
            mujoco.mj_kinematics(self.model, self.data)
            self._kinematics_stale = False
            self._update_contacts()
        else:
            self._contacts = set()

    def _prepare_candidates(self) -> None:
        """Per-candidate constants of the substep contact test, gathered once per behaviour update (the fancy-index
        copies would otherwise be made at every substep)."""
        cand = self._candidates
        self._cand_off = self._box_offset[cand]  # (K, 3) m, box centre in the agent frame
        self._cand_half = 0.5 * self._box_size[cand, :2] + 0.01  # (K, 2) m, half extents with the 1 cm margin
        self._cand_yaw_rate = self._yaw_rate[cand]  # (K,) rad/s, constant until the next update
        on_path = self._path[cand]
        self._cand_on_path = on_path if on_path.any() else None
        self._cand_followers = cand[on_path]
        self._cand_mocap = self._mocap[cand]
        limbs = self._limb_qpos[cand, 0] >= 0
        c = cand[limbs]
        self._cand_limbs = limbs if self._walk[c].any() else None  # limb angles are written only when a walker has them
        self._cand_limb_agents = c
        self._cand_limb_qpos = self._limb_qpos[c].ravel()
        self._cand_limb_walk = self._walk[c]
        self._cand_limb_height = GAIT_STRIDE * self._box_size[c, 2] / 1.75  # (L,) m per gait cycle
        self._cand_box_list = list(zip(*self._cand_off[:, :2].T.tolist(), *self._cand_half.T.tolist(), strict=True))
        self._enabled_outside = True  # agents enabled before this update may have left the candidates

    def _poses_ahead(self, idx: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, 2) positions, (K,) yaws and gait phases of agents ``idx`` dt seconds after their stored state (the
        same motion ``_integrate_agents`` applies), without changing the state (readable reference of
        ``_candidate_poses`` + ``_candidate_phases``)."""
        st = self.state
        pos = st.pos[idx] + st.vel[idx] * dt  # walkers; standing and parked agents have zero velocity
        yaw = st.yaw[idx] + self._yaw_rate[idx] * dt
        on_path = self._path[idx]
        if on_path.any():
            f = idx[on_path]
            s = self._paths.wrap(st.path_index[f], st.s[f] + self._path_speed[f] * dt)
            pos[on_path], yaw[on_path] = self._paths.pose(st.path_index[f], s)
        speed = np.hypot(st.vel[idx, 0], st.vel[idx, 1])
        phase = self._gait_phase[idx] + 2 * np.pi * speed / (GAIT_STRIDE * self._box_size[idx, 2] / 1.75) * dt
        return pos, yaw, phase

    def _candidate_poses(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``_poses_ahead(self._candidates, dt)[:2]`` from the per-update constants."""
        st, cand = self.state, self._candidates
        pos = st.pos[cand] + st.vel[cand] * dt
        yaw = st.yaw[cand] + self._cand_yaw_rate * dt
        on_path = self._cand_on_path
        if on_path is not None:
            f = self._cand_followers
            s = self._paths.wrap(st.path_index[f], st.s[f] + self._path_speed[f] * dt)
            pos[on_path], yaw[on_path] = self._paths.pose(st.path_index[f], s)
        return pos, yaw

    def _candidate_phases(self, dt: float) -> np.ndarray:
        """(L,) gait phases of the candidates with limbs, dt after the stored state (as in ``_poses_ahead``)."""
        st, c = self.state, self._cand_limb_agents
        speed = np.hypot(st.vel[c, 0], st.vel[c, 1])
        return self._gait_phase[c] + 2 * np.pi * speed / self._cand_limb_height * dt

    def _boxes_touch_robot(self, idx: np.ndarray, pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(K,) bool: the agents' ground-truth boxes (which enclose their geoms) at the given poses overlap the
        robot's footprint box (which encloses its geoms), by the separating-axis test in the xy plane with a 1 cm
        margin. No overlap, no contact possible."""
        half = 0.5 * self._box_size[idx, :2] + 0.01
        return self._boxes_touch(pos, yaw, self._box_offset[idx], half)

    def _boxes_touch(self, pos: np.ndarray, yaw: np.ndarray, off: np.ndarray, half: np.ndarray) -> np.ndarray:
        """The separating-axis test of ``_boxes_touch_robot`` for boxes with centre offsets ``off`` (K, >=2) and
        half extents ``half`` (K, 2), margin included."""
        cos, sin = np.cos(yaw), np.sin(yaw)
        ox, oy = off[:, 0], off[:, 1]
        ahx, ahy = half[:, 0], half[:, 1]
        rc, rs = math.cos(self.robot.yaw), math.sin(self.robot.yaw)
        cx, cy, rhx, rhy = self._robot_box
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
        """``_boxes_touch`` for the candidates, in scalar arithmetic: there are only a few of them (at most about ten
        in a 200-agent crowd), where numpy's per-call overhead dominates."""
        rc, rs = math.cos(self.robot.yaw), math.sin(self.robot.yaw)
        cx, cy, rhx, rhy = self._robot_box.tolist()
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

    def _collide_candidates(self, dt: float) -> None:
        """Contacts ``dt`` after the stored agent state (the robot already moved): only the candidate agents are
        placed and tested; the others cannot touch the robot before the next behaviour update."""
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
                self._update_contacts(static_only=True)
            else:
                self._contacts = set()
            return
        d = self.data
        mocap = self._cand_mocap
        d.mocap_pos[mocap, :2] = pos
        half_yaw = 0.5 * yaw
        d.mocap_quat[mocap, 0] = np.cos(half_yaw)
        d.mocap_quat[mocap, 3] = np.sin(half_yaw)
        if self._cand_limbs is not None:
            c = self._cand_limb_agents
            speed = np.hypot(self.state.vel[c, 0], self.state.vel[c, 1]) * self._cand_limb_walk
            amp = np.minimum(GAIT_AMPLITUDE, 0.3 * speed)
            phase = self._candidate_phases(dt)
            d.qpos[self._cand_limb_qpos] = ((amp * np.sin(phase))[:, None] * LIMB_PHASE_SIGN).ravel()
        d.qpos[self._robot_qpos] = (self.robot.x, self.robot.y, self.robot.yaw)
        mujoco.mj_kinematics(self.model, d)
        self._kinematics_stale = True  # the other agents' bodies are not at this instant: refresh at the end
        self._update_contacts()

    def _update_contacts(self, static_only: bool = False) -> None:
        """Run collision detection and record the contacts that began. ``static_only``: on the small model of the
        map and the robot (no agent is within reach, so its kinematics are all that is needed)."""
        if static_only:
            m, d, owner = self._static_model, self._static_data, self._static_geom_owner
            d.qpos[self._static_robot_qpos] = (self.robot.x, self.robot.y, self.robot.yaw)
            mujoco.mj_kinematics(m, d)
        else:
            m, d, owner = self.model, self.data, self.geom_agent_ids
        mujoco.mj_collision(m, d)  # only the robot and the agents within reach can touch
        now: dict = {}
        for g1, g2, dist in zip(
            d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon], d.contact.dist[: d.ncon], strict=True
        ):
            a1, a2 = owner[g1], owner[g2]
            if (a1 == ROBOT_ID) == (a2 == ROBOT_ID):
                continue
            robot_geom, other_geom, other_id = (g1, g2, a2) if a1 == ROBOT_ID else (g2, g1, a1)
            other = int(other_id) if other_id >= 0 else m.geom(int(other_geom)).name
            if other not in now or -dist > now[other][1]:
                now[other] = (int(robot_geom), float(-dist))
        for other, (robot_geom, depth) in now.items():
            if other not in self._contacts:
                self.collisions.append(CollisionEvent(self.time, other, m.geom(robot_geom).name, depth))
        self._contacts = set(now)

    def _sample_history(self) -> None:
        boxes = self._boxes_world()
        self._hist_t.append(self.time)
        self._hist.append(np.stack([boxes[:, 0], boxes[:, 1], boxes[:, 6]], axis=1))
        self._robot_hist.append((self.time, self.robot.x, self.robot.y, self.robot.yaw))
        self._hist_cache = None
        self._next_sample += self.scenario.frame_period
