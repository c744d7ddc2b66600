"""The physical world: the MuJoCo model of a scenario, its tables by name, pose writes and readouts.

``Physics`` compiles the map, the wheelchair (``robot/``) and one proxy per agent (``agent_{id}/``) with MjSpec, plus a
small second model of the map and the robot alone (contacts with static geometry when no agent is near). Agents are
mocap bodies and the robot has planar joints (x, y, yaw): nothing is dynamic, so MuJoCo's part is kinematics and
collision detection. Agents are indexed 0..N-1 in track-id order, as in ``AgentState``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from perception.core.classes import ObjectClass
from simval.world.gait import GAIT_AMPLITUDE, LIMB_JOINTS, LIMB_PHASE_SIGN
from simval.world.materials import reflectivity_of
from simval.world.robot import WheelchairConfig
from simval.world.scene import COLLISION_BIT, ROBOT_PREFIX, ProxyLook, agent_prefix, build_scene
from simval.world.social_force import Obstacles

STATIC_ID, ROBOT_ID = -1, -2  # values of geom_agent_ids for static geometry and for the robot


@dataclass(frozen=True)
class BoxGeometry:
    """Ground-truth box shapes measured from the geoms, in each body's root frame."""

    offset: np.ndarray  # (N, 3) m, box centre in the agent's root frame
    size: np.ndarray  # (N, 3) m, l, w, h
    robot_extent: float  # m, farthest point of a robot geom from the base origin in xy
    robot_box: np.ndarray  # (4,) cx, cy, hx, hy (m) of the robot's footprint box in its base frame


class Physics:
    """The compiled scene and its per-geom tables (``geom_agent_ids``, ``geom_reflectivity``, ``robot_body_ids``)."""

    def __init__(self, map_path: Path, looks: list[ProxyLook], wheelchair: WheelchairConfig, physics_dt: float):
        self.spec = build_scene(map_path, looks, wheelchair, physics_dt)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.static_model = build_scene(map_path, [], wheelchair, physics_dt).compile()
        self.static_data = mujoco.MjData(self.static_model)
        self.static_robot_qpos = [self.static_model.joint(ROBOT_PREFIX + j).qposadr[0] for j in ("x", "y", "yaw")]
        robot_body = self.static_model.body(ROBOT_PREFIX + "base").id
        self.static_geom_owner = np.where(self.static_model.geom_bodyid == robot_body, ROBOT_ID, STATIC_ID)
        self.stale = True  # MjData's poses lag behind what was written
        self._index(looks)
        mujoco.mj_kinematics(self.model, self.data)

    def _index(self, looks: list[ProxyLook]) -> None:
        """Tables by name: mocap ids, owners of geoms, reflectivity, joint addresses of the robot and the limbs."""
        m = self.model
        self.agents_by_id: dict[int, int] = {}  # track id -> agent index
        self.mocap = np.zeros(len(looks), dtype=np.int64)  # (N,) mocap id of each agent's root
        body_agent = np.full(m.nbody, STATIC_ID, dtype=np.int64)
        for a, look in enumerate(looks):
            body = m.body(agent_prefix(look.track_id) + "root")
            self.mocap[a] = body.mocapid[0]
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
        self.robot_qpos = np.array([m.joint(ROBOT_PREFIX + j).qposadr[0] for j in ("x", "y", "yaw")])
        self.limb_qpos = np.full((len(looks), 4), -1, dtype=np.int64)  # (N, 4) hip/shoulder qpos, -1: no limbs
        for a, look in enumerate(looks):
            if look.cls is ObjectClass.PEDESTRIAN:
                pre = agent_prefix(look.track_id)
                self.limb_qpos[a] = [m.joint(pre + j).qposadr[0] for j in LIMB_JOINTS]

    # ---------------------------------------------------------------- geometry of the scene
    def floor_bounds(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) m of the map's floor."""
        floor = self.model.geom("floor")
        (cx, cy), (hx, hy) = self.data.geom_xpos[floor.id][:2], self.model.geom_size[floor.id][:2]
        return cx - hx, cx + hx, cy - hy, cy + hy

    def static_obstacles(self) -> Obstacles:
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

    def measure_boxes(self, walking: np.ndarray) -> BoxGeometry:
        """Box of every proxy and of the robot from their geoms, with every agent at the origin (``walking`` (N,)
        bool: these swing their limbs through the whole stride). Leaves the agents' poses and the qpos at zero."""
        m, d = self.model, self.data
        n = len(self.mocap)
        d.mocap_pos[:] = 0.0
        d.mocap_quat[:] = [1.0, 0.0, 0.0, 0.0]
        limbs = self.limb_qpos[walking & (self.limb_qpos[:, 0] >= 0)]  # (W, 4) qpos addresses
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T  # (8, 3)
        local = m.geom_aabb[:, None, :3] + m.geom_aabb[:, None, 3:] * signs[None]  # (G, 8, 3)
        lo, hi = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)
        agent_of_geom = np.array([self.agents_by_id.get(int(t), -1) for t in self.geom_agent_ids])  # (G,) or -1
        for phase in np.linspace(-1.0, 1.0, 17):  # walkers through their whole stride, the others as they stand
            d.qpos[limbs] = phase * GAIT_AMPLITUDE * LIMB_PHASE_SIGN
            mujoco.mj_kinematics(m, d)
            world = np.einsum("gij,gkj->gki", d.geom_xmat.reshape(-1, 3, 3), local) + d.geom_xpos[:, None, :]
            sel = agent_of_geom >= 0
            np.minimum.at(lo, agent_of_geom[sel], world[sel].min(axis=1))
            np.maximum.at(hi, agent_of_geom[sel], world[sel].max(axis=1))
        robot_pts = world[self.geom_agent_ids == ROBOT_ID].reshape(-1, 3)  # the base is at the origin too
        lo_r, hi_r = robot_pts.min(axis=0), robot_pts.max(axis=0)
        d.qpos[:] = 0.0
        return BoxGeometry(
            offset=(lo + hi) / 2,
            size=hi - lo,
            robot_extent=float(np.hypot(robot_pts[:, 0], robot_pts[:, 1]).max()),
            robot_box=np.array([*(lo_r[:2] + hi_r[:2]) / 2, *(hi_r[:2] - lo_r[:2]) / 2]),
        )

    # ---------------------------------------------------------------- writes (kinematics not yet run)
    def place_agents(self, mocap, pos: np.ndarray, yaw: np.ndarray) -> None:
        """Mocap poses: (K, 2) positions and (K,) yaws of the agents with mocap ids ``mocap``."""
        d = self.data
        d.mocap_pos[mocap, :2] = pos
        half = 0.5 * yaw
        d.mocap_quat[mocap, 0] = np.cos(half)
        d.mocap_quat[mocap, 3] = np.sin(half)

    def place_robot(self, x: float, y: float, yaw: float) -> None:
        self.data.qpos[self.robot_qpos] = (x, y, yaw)

    def kinematics(self) -> None:
        mujoco.mj_kinematics(self.model, self.data)
        self.stale = False

    # ---------------------------------------------------------------- readouts
    def body_pose(self, name: str) -> np.ndarray:
        """(4, 4) world-from-body."""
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
