"""Scene assembly with MjSpec: the map, the wheelchair (prefix ``robot/``) and one proxy per agent (prefix
``agent_{track_id}/``), each scaled to its sampled size and coloured. Everything is later found by name.

Collision bits: the robot's geoms have contype 2, solid static geoms and agents conaffinity 2, so MuJoCo reports
exactly the contacts of the robot with agents and with solid static geometry. Agents never collide with anything
(they are kinematic); ground geoms (conaffinity 0) are seen by the sensors only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from perception.core.classes import ObjectClass
from simval.paths import SCENES_DIR
from simval.world.robot import WheelchairConfig, mount_matrix

ROBOT_PREFIX = "robot/"
COLLISION_BIT = 2
AGENT_TEMPLATES: dict[ObjectClass, Path] = {
    ObjectClass.PEDESTRIAN: SCENES_DIR / "agents" / "pedestrian.xml",
    ObjectClass.CYCLIST: SCENES_DIR / "agents" / "cyclist.xml",
    ObjectClass.CAR: SCENES_DIR / "agents" / "car.xml",
}
# nominal sizes of the templates (l, w, h) in metres; proxies are scaled from these
TEMPLATE_LENGTH: dict[ObjectClass, float] = {ObjectClass.PEDESTRIAN: 1.75, ObjectClass.CYCLIST: 1.75}
CAR_TEMPLATE_SIZE = (4.4, 1.8, 1.5)
WHEELCHAIR_XML = SCENES_DIR / "robots" / "wheelchair.xml"


@dataclass(frozen=True)
class ProxyLook:
    """How one agent's proxy is built: scale per axis and material colours."""

    track_id: int
    cls: ObjectClass
    scale: tuple[float, float, float]  # along the proxy's x (forward), y (left), z (up)
    colours: tuple[tuple[str, tuple[float, float, float, float]], ...]  # (material, rgba)


def agent_prefix(track_id: int) -> str:
    return f"agent_{track_id}/"


def _quat_matrix(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def scale_spec(spec: mujoco.MjSpec, scale: tuple[float, float, float]) -> None:
    """Scale every body and geom of a spec about its origin. Geom sizes are scaled along the geom's own axes
    (exact for geoms aligned with the body axes; rotated geoms use the scale mapped through their rotation)."""
    s = np.asarray(scale, dtype=np.float64)
    for body in spec.bodies:
        body.pos = np.asarray(body.pos) * s
    for geom in spec.geoms:
        R = _quat_matrix(geom.quat)
        sg = np.abs(R).T @ s  # scale along the geom's axes
        size = np.array(geom.size, dtype=np.float64)
        if geom.type in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
            size = size * sg
        elif geom.type in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
            size[0] *= 0.5 * (sg[0] + sg[1])
            size[1] *= sg[2]
        elif geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
            size[0] *= float(np.cbrt(np.prod(sg)))
        else:
            raise ValueError(f"proxy geom {geom.name!r}: cannot scale geom type {geom.type}")
        geom.size = size
        geom.pos = np.asarray(geom.pos) * s


def _set_collision(spec: mujoco.MjSpec, contype: int, conaffinity: int) -> None:
    for geom in spec.geoms:
        geom.contype = contype
        geom.conaffinity = conaffinity


def build_wheelchair(cfg: WheelchairConfig) -> mujoco.MjSpec:
    """The wheelchair spec: chassis from the MJCF file, planar joints (x, y, yaw) for kinematic driving, and the
    mast, LiDAR, camera housing, sites and camera placed from ``cfg`` (the one definition of the mounts)."""
    spec = mujoco.MjSpec.from_file(str(WHEELCHAIR_XML))
    spec.add_material(name="sensor_housing", rgba=[0.08, 0.08, 0.09, 1])
    spec.add_material(name="mast_metal", rgba=[0.6, 0.62, 0.65, 1])
    base = spec.body("base")
    base.add_joint(name="x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    base.add_joint(name="y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0])
    base.add_joint(name="yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])

    lidar = mount_matrix(cfg.lidar_mount)
    lx, ly, lz = lidar[:3, 3]
    puck_half = 0.041  # m, half height of the RS-LiDAR-16 housing (109 x 82.7 mm)
    mast_bottom = 0.41  # m, top of the chassis frame
    mast_half = (lz - puck_half - mast_bottom) / 2
    if mast_half <= 0:
        raise ValueError(f"WheelchairConfig.lidar_mount: LiDAR height {lz} m is below the chassis top")
    base.add_geom(
        name="mast",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.02, mast_half, 0],
        pos=[lx, ly, mast_bottom + mast_half],
        material="mast_metal",
    )
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, lidar[:3, :3].flatten())
    base.add_geom(
        name="lidar_housing",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.0545, puck_half, 0],
        pos=[lx, ly, lz],
        quat=quat,
        material="sensor_housing",
    )
    base.add_site(name="lidar", pos=[lx, ly, lz], quat=quat, size=[0.02, 0, 0])

    cam = mount_matrix(cfg.camera_mount)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, cam[:3, :3].flatten())
    base.add_geom(
        name="camera_housing",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.0125, 0.045, 0.0125],
        pos=cam[:3, 3] - cam[:3, 0] * 0.0126,
        quat=quat,
        material="sensor_housing",
    )
    base.add_site(name="camera", pos=cam[:3, 3], quat=quat, size=[0.01, 0, 0])
    # MuJoCo camera axes in the site frame: x right (-y), y up (+z), looking along -z (= site +x)
    site_from_mjcam = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    mujoco.mju_mat2Quat(quat, (cam[:3, :3] @ site_from_mjcam).flatten())
    base.add_camera(name="camera", pos=cam[:3, 3], quat=quat, fovy=cfg.camera_fovy)
    _set_collision(spec, COLLISION_BIT, 0)
    return spec


def build_proxy(template: mujoco.MjSpec, look: ProxyLook) -> mujoco.MjSpec:
    proxy = template.copy()
    scale_spec(proxy, look.scale)
    for material, rgba in look.colours:
        proxy.material(material).rgba = list(rgba)
    _set_collision(proxy, 0, COLLISION_BIT)
    return proxy


def build_scene(
    map_path: Path, looks: list[ProxyLook], wheelchair: WheelchairConfig, physics_dt: float
) -> mujoco.MjSpec:
    """The whole scene: map, wheelchair and agents. Returns the spec (compile with ``spec.compile()``)."""
    if not map_path.is_file():
        raise FileNotFoundError(f"map file {map_path} not found")
    spec = mujoco.MjSpec.from_file(str(map_path))
    spec.option.timestep = physics_dt
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.attach(build_wheelchair(wheelchair), frame=spec.worldbody.add_frame(), prefix=ROBOT_PREFIX)
    templates = {cls: mujoco.MjSpec.from_file(str(path)) for cls, path in AGENT_TEMPLATES.items()}
    for look in looks:
        proxy = build_proxy(templates[look.cls], look)
        spec.attach(proxy, frame=spec.worldbody.add_frame(), prefix=agent_prefix(look.track_id))
    return spec
