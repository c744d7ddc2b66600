"""Small MuJoCo scenes built with MjSpec for the sensor tests (imported by the test modules of this folder)."""

from __future__ import annotations

import mujoco
import numpy as np

import simval  # noqa: F401  (environment defaults; the root conftest imports it before mujoco)
from simval.sensors.raycast import RaycastScene


def pose(xyz=(0.0, 0.0, 0.0), yaw=0.0, pitch=0.0) -> np.ndarray:
    """(4, 4) world-from-sensor: yaw about z, then pitch about the new y (positive pitch looks down)."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry
    T[:3, 3] = xyz
    return T


class SceneWorld:
    """A static scene plus mocap agents: the model/data and the per-geom tables a world provides."""

    def __init__(self, spec: mujoco.MjSpec, agent_of_body: dict[str, int], velocities: dict[str, tuple] | None = None):
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        m = self.model
        self.geom_agent_ids = np.full(m.ngeom, -1, dtype=np.int64)
        for name, tid in agent_of_body.items():
            self.geom_agent_ids[m.geom_bodyid == m.body(name).id] = tid
        self.geom_reflectivity = np.full(m.ngeom, 0.5)
        self.velocities = {m.body(n).mocapid[0]: np.asarray(v, dtype=np.float64) for n, v in (velocities or {}).items()}
        self.time = 0.0

    def advance(self, dt: float) -> None:
        for mid, v in self.velocities.items():
            self.data.mocap_pos[mid] += v * dt
        self.time += dt
        mujoco.mj_kinematics(self.model, self.data)

    def scene(self, **kw) -> RaycastScene:
        return RaycastScene(self.model, self.data, self.geom_reflectivity, self.geom_agent_ids, **kw)


def ground_spec(size: float = 100.0) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[size, size, 0.1])
    spec.worldbody.add_light(pos=[0, 0, 20], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return spec


def add_agent(spec, name, pos, size=(0.3, 0.3, 0.9), rgba=(0.8, 0.2, 0.2, 1.0), mocap=True):
    body = spec.worldbody.add_body(name=name, pos=list(pos), mocap=mocap)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(size), rgba=list(rgba))
    return body


def crowd_world_scene() -> SceneWorld:
    """Ground, a wall, and four box agents around the origin (one partly behind another, one behind the wall)."""
    spec = ground_spec()
    spec.worldbody.add_geom(name="wall", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[6.0, -4.0, 1.0], size=[0.1, 2.0, 1.0])
    add_agent(spec, "a1", (5.0, 0.0, 0.9))
    add_agent(spec, "a2", (8.0, 0.55, 0.9), rgba=(0.2, 0.8, 0.2, 1))
    add_agent(spec, "a3", (9.0, -4.0, 0.9), rgba=(0.2, 0.2, 0.8, 1))
    add_agent(spec, "a4", (4.0, 3.0, 0.9), rgba=(0.8, 0.8, 0.2, 1))
    return SceneWorld(spec, {"a1": 1, "a2": 2, "a3": 3, "a4": 4})
