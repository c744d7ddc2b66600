"""The robot's sensor rig: one LiDAR sweep and one camera image per frame, plus the visibility ground truth.

``SensorRig.capture(world)`` runs one sweep, advancing the world through the sweep period in azimuth slices; the
camera image and the ground truth are taken at the end of the sweep, the frame's reference time. What the rig needs of a
world (``SensorWorld``): its mujoco model/data, ``step(dt)``, ``time``, ``site_pose(name)``, the per-geom tables
``geom_agent_ids`` and ``geom_reflectivity``, ``robot_body_ids`` and ``truth(ego_pose)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import mujoco
import numpy as np

from perception.core.types import Frame, Truth
from simval.sensors.camera import Camera, CameraConfig, ImageNoise, make_calib
from simval.sensors.lidar import NO_NOISE, Lidar, LidarConfig, LidarSweep
from simval.sensors.raycast import ALL_GROUPS, RaycastScene, SplitCaster
from simval.sensors.visibility import VisibilityConfig, camera_visibility, lidar_point_counts, occlusion_levels


class SensorWorld(Protocol):
    model: mujoco.MjModel
    data: mujoco.MjData
    time: float
    geom_agent_ids: np.ndarray
    geom_reflectivity: np.ndarray
    robot_body_ids: np.ndarray

    def step(self, dt: float, command=None) -> object: ...
    def site_pose(self, name: str) -> np.ndarray: ...
    def truth(self, ego_pose: np.ndarray) -> Truth: ...


@dataclass(frozen=True)
class SensorRigConfig:
    lidar: LidarConfig = field(default_factory=LidarConfig)
    camera: CameraConfig | None = field(default_factory=CameraConfig)  # None: LiDAR only
    noise: bool = True  # False: ideal sensors (no range/angle noise, no dropout, no image noise)
    visibility: bool = True  # fill Truth.num_points / visible / occlusion (camera visibility costs extra renders)
    visibility_levels: VisibilityConfig = field(default_factory=VisibilityConfig)
    seed: int = 0  # frame i draws from numpy Generator(seed, i)
    lidar_site: str = "robot/lidar"
    camera_site: str = "robot/camera"

    def effective_lidar(self) -> LidarConfig:
        return self.lidar if self.noise else replace(self.lidar, noise=NO_NOISE)

    def effective_camera(self) -> CameraConfig | None:
        if self.camera is None or self.noise:
            return self.camera
        return replace(self.camera, noise=ImageNoise(exposure=self.camera.noise.exposure, read_sigma=0.0))

    def build(self, world: SensorWorld) -> SensorRig:
        """The rig of this config on ``world`` (how ``simval.world.Simulation`` attaches it)."""
        return SensorRig(world, self)


def robot_exclusion(model: mujoco.MjModel, robot_body_ids) -> tuple[tuple[int, ...], int]:
    """(geomgroup, bodyexclude) that keep the rays off the robot's own geoms.

    One robot body with geoms: ``bodyexclude``. Several: their geom groups must be used by no other geom, and are
    masked out. Raises ValueError otherwise (the robot would block its own LiDAR).
    """
    robot = np.isin(model.geom_bodyid, np.asarray(robot_body_ids, dtype=np.int64))
    bodies = np.unique(model.geom_bodyid[robot])
    if len(bodies) == 0:
        return ALL_GROUPS, -1
    if len(bodies) == 1:
        return ALL_GROUPS, int(bodies[0])
    robot_groups = set(model.geom_group[robot].tolist())
    other_groups = set(model.geom_group[~robot].tolist())
    if robot_groups & other_groups:
        raise ValueError(
            f"the robot's geoms span {len(bodies)} bodies and share geom groups {sorted(robot_groups & other_groups)} "
            "with the scene; put the robot's geoms in a group of their own so the LiDAR can ignore them"
        )
    return tuple(0 if g in robot_groups else 1 for g in range(6)), -1


class SensorRig:
    """LiDAR + camera on a world. Holds one renderer; close it with ``close()`` or a ``with`` block."""

    def __init__(self, world: SensorWorld, config: SensorRigConfig | None = None):
        self.config = cfg = config or SensorRigConfig()
        self.lidar = Lidar(cfg.effective_lidar())
        cam_cfg = cfg.effective_camera()
        self.camera = Camera(world.model, cam_cfg) if cam_cfg is not None else None
        for site in (cfg.lidar_site,) + ((cfg.camera_site,) if self.camera else ()):
            if mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_SITE, site) < 0:
                raise ValueError(f"SensorRigConfig: the world has no site {site!r}")
        geomgroup, bodyexclude = robot_exclusion(world.model, world.robot_body_ids)
        self.scene = RaycastScene(
            world.model, world.data, world.geom_reflectivity, world.geom_agent_ids, geomgroup, bodyexclude
        )
        self.caster = SplitCaster(self.scene)  # exact; static geoms cast in a model of their own
        self.frame_index = 0

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()

    def __enter__(self) -> SensorRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def sweep(self, world: SensorWorld, rng: np.random.Generator) -> LidarSweep:
        """One LiDAR sweep; the world ends one sweep period later."""
        site = self.config.lidar_site
        return self.lidar.sweep(self.scene, lambda: world.site_pose(site), rng, advance=world.step, cast=self.caster)

    def capture(self, world: SensorWorld) -> tuple[Frame, Truth]:
        """Run one sweep (advancing ``world`` by the sweep period) and return the frame and its ground truth."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, self.frame_index])
        sweep = self.sweep(world, rng)
        ego_pose = sweep.ref_pose
        images, cameras, cam_pose = [], [], None
        if self.camera is not None:
            cam_pose = world.site_pose(cfg.camera_site)
            images.append(self.camera.render_rgb(world.data, cam_pose, rng))
            cameras.append(make_calib(self.camera.config, ego_pose, cam_pose))
        frame = Frame(
            points=sweep.points,
            images=images,
            cameras=cameras,
            ego_pose=ego_pose,
            timestamp=float(world.time),
            frame_index=self.frame_index,
        )
        truth = world.truth(ego_pose)
        if cfg.visibility:  # right after render_rgb: its depth buffer is this scene's
            depth = self.camera.scene_depth if self.camera is not None else None
            self.fill_visibility(truth, sweep, world, cam_pose, depth)
        self.frame_index += 1
        return frame, truth

    def fill_visibility(
        self, truth: Truth, sweep: LidarSweep, world: SensorWorld, cam_pose, scene_depth: np.ndarray | None = None
    ) -> None:
        """Set ``truth.num_points``, ``visible`` and ``occlusion`` in place. ``scene_depth``: ``camera.scene_depth``
        when ``camera.render_rgb`` has just rendered this world from ``cam_pose`` (else None: rendered again)."""
        truth.num_points = lidar_point_counts(sweep.agent_ids, truth.track_ids)
        if self.camera is not None:
            _, unoccluded, frac = camera_visibility(
                self.camera, world.data, cam_pose, world.geom_agent_ids, truth.track_ids, scene_depth
            )
        else:
            unoccluded, frac = np.zeros(len(truth), dtype=np.int64), np.zeros(len(truth))
        truth.visible = frac
        truth.occlusion = occlusion_levels(frac, unoccluded > 0, truth.num_points, self.config.visibility_levels)
