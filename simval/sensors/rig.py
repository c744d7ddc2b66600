"""The robot's sensor rig: one LiDAR sweep and one camera image per frame, plus the visibility ground truth.

``SensorRig.capture(world)`` runs one sweep, advancing the world through the sweep period in azimuth slices; the
ground truth is taken at the end of the sweep, the frame's reference time, and so is the camera image unless
``SensorRigConfig.camera_timing`` moves it earlier into the sweep (a camera-LiDAR offset and jitter; the world's
advance is split at the capture instant). What the rig needs of a world (``SensorWorld``): its mujoco model/data,
``step(dt)``, ``time``, ``site_pose(name)``, the per-geom tables ``geom_agent_ids`` and ``geom_reflectivity``,
``robot_body_ids`` and ``truth(ego_pose)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Protocol

import mujoco
import numpy as np

from perception.core.types import Frame, Truth
from simval.io.kitti_export import box_truncation
from simval.sensors.camera import Camera, CameraConfig, ImageNoise, camera_pose_optical, make_calib
from simval.sensors.image_effects import ImageEffects, ShotNoise
from simval.sensors.lidar import NO_NOISE, Lidar, LidarConfig, LidarSweep
from simval.sensors.raycast import ALL_GROUPS, RaycastScene, SplitCaster
from simval.sensors.visibility import (
    SweepSlices,
    VisibilityConfig,
    camera_visibility,
    lidar_point_counts,
    lidar_visibility,
    occlusion_levels,
    point_rays,
)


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


_EPS = 1e-12  # s, steps shorter than this are not taken (a capture at a slice boundary splits nothing)
TIMING_STREAM = 1  # the camera jitter of frame i draws from Generator([seed, i, TIMING_STREAM]): no other draw moves


@dataclass(frozen=True)
class CameraTiming:
    """When camera 0 takes its image relative to the frame's reference time (the end of the sweep).

    The image of frame k is taken at ``t_ref + offset_s + jitter_k``, ``jitter_k`` uniform in [-jitter_s, jitter_s]
    (seeded per frame). The capture time must lie within the sweep, [t_ref - period, t_ref] (the world advances through
    the sweep in slices): ``SensorRigConfig`` refuses an offset and jitter that could leave it. Off (the default):
    the image is taken at the reference time, exactly as without this config."""

    offset_s: float = 0.0  # s, nominal capture time minus the reference time, <= 0 (-0.05: half a sweep early)
    jitter_s: float = 0.0  # s, half-width of the uniform per-frame jitter about offset_s, >= 0
    stamped: bool = True  # CameraCalib.time_offset: True the true offset of each image, False the nominal offset_s

    def __post_init__(self) -> None:
        for name in ("offset_s", "jitter_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"CameraTiming.{name}: expected a finite number of seconds, got {v!r}")
        if self.jitter_s < 0:
            raise ValueError(f"CameraTiming.jitter_s: must be >= 0 s, got {self.jitter_s}")
        if self.offset_s + self.jitter_s > 0:
            raise ValueError(
                f"CameraTiming: offset_s + jitter_s = {self.offset_s + self.jitter_s} s is after the reference time "
                "(the end of the sweep): the capture time must lie in [-period, 0]"
            )

    @property
    def enabled(self) -> bool:
        return self.offset_s != 0.0 or self.jitter_s != 0.0


@dataclass(frozen=True)
class SensorRigConfig:
    lidar: LidarConfig = field(default_factory=LidarConfig)
    camera: CameraConfig | None = field(default_factory=CameraConfig)  # None: LiDAR only
    noise: bool = True  # False: ideal sensors (no range/angle noise, no dropout, no image noise)
    visibility: bool = True  # fill Truth.num_points / visible / occlusion (camera visibility costs extra renders)
    # with visibility: also Truth.lidar_rays / lidar_visible (the sweep's rays cast against each agent alone, ~16 ms
    # a frame with 25 agents); off: they are unknown (-1, NaN), as the closed loop, which scores neither, has them
    lidar_visibility: bool = True
    visibility_levels: VisibilityConfig = field(default_factory=VisibilityConfig)
    seed: int = 0  # frame i draws from numpy Generator(seed, i)
    lidar_site: str = "robot/lidar"
    camera_site: str = "robot/camera"
    camera_timing: CameraTiming = field(default_factory=CameraTiming)  # camera-LiDAR time offset and jitter

    def __post_init__(self) -> None:
        t, period = self.camera_timing, self.lidar.period
        if not isinstance(t, CameraTiming):
            raise ValueError(f"SensorRigConfig.camera_timing: expected a CameraTiming, got {type(t).__name__}")
        if t.offset_s - t.jitter_s < -period * (1 + 1e-9):
            raise ValueError(
                f"SensorRigConfig.camera_timing: offset_s - jitter_s = {t.offset_s - t.jitter_s} s reaches before the "
                f"sweep's start ({-period} s at rate_hz={self.lidar.rate_hz}): the capture time must lie in "
                f"[-{period}, 0]"
            )

    def effective_lidar(self) -> LidarConfig:
        return self.lidar if self.noise else replace(self.lidar, noise=NO_NOISE)

    def effects_on(self) -> list[str]:
        """Names of the sensor effects this rig has switched on (camera effects, LiDAR effects, camera timing)."""
        on = []
        if self.camera is not None:
            on += [
                f"camera {f.name}" for f in fields(self.camera.effects) if getattr(self.camera.effects, f.name).enabled
            ]
        on += [f"LiDAR {n}" for n in self.lidar.effects_on()]
        if self.camera_timing.offset_s != 0 or self.camera_timing.jitter_s != 0:
            on.append("camera timing")
        return on

    def without_effects(self) -> SensorRigConfig:
        """The same rig with every sensor effect off (``simval preview``'s clean comparison)."""
        camera = None if self.camera is None else replace(self.camera, effects=ImageEffects())
        return replace(self, camera=camera, lidar=self.lidar.without_effects(), camera_timing=CameraTiming())

    def effective_camera(self) -> CameraConfig | None:
        if self.camera is None or self.noise:
            return self.camera
        # ideal sensors: no read noise and no photon noise (the other image effects are optics and timing, kept)
        return replace(
            self.camera,
            noise=ImageNoise(exposure=self.camera.noise.exposure, read_sigma=0.0),
            effects=replace(self.camera.effects, shot_noise=ShotNoise()),
        )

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
        from simval.world.materials import geom_transmittance  # glass (used when LidarConfig.glass is on)

        self.scene = RaycastScene(
            world.model, world.data, world.geom_reflectivity, world.geom_agent_ids, geomgroup, bodyexclude,
            geom_transmittance(world.model),
        )  # fmt: skip
        self.caster = SplitCaster(self.scene)  # exact; static geoms cast in a model of their own
        self.frame_index = 0
        self._last_slices: tuple[LidarSweep, SweepSlices] | None = None  # the last sweep and its casting instants
        self._shot_data: mujoco.MjData | None = None  # the world at an image taken inside the sweep

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()

    def __enter__(self) -> SensorRig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def sweep(
        self, world: SensorWorld, rng: np.random.Generator, advance: Callable[[float], object] | None = None
    ) -> LidarSweep:
        """One LiDAR sweep; the world ends one sweep period later. ``advance(dt)`` moves the world (default
        ``world.step``). The casting instants (poses, geom frames) are kept for ``fill_visibility``."""
        site = self.config.lidar_site
        slices = SweepSlices([], [])

        def pose() -> np.ndarray:  # called once per cast slice, at its instant
            slices.frames.append(SplitCaster.frames(self.scene))
            T = world.site_pose(site)
            slices.poses.append(T)
            return T

        sweep = self.lidar.sweep(self.scene, pose, rng, advance=advance or world.step, cast=self.caster)
        self._last_slices = (sweep, slices)
        return sweep

    def capture(self, world: SensorWorld) -> tuple[Frame, Truth]:
        """Run one sweep (advancing ``world`` by the sweep period) and return the frame and its ground truth.

        The camera image is taken at the reference time, or at the time ``config.camera_timing`` asks for (inside
        the sweep: the world's advance between two slices is split there)."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, self.frame_index])
        timing = cfg.camera_timing
        if self.camera is None or not timing.enabled:
            sweep = self.sweep(world, rng)
            shot = self._shoot(world, rng, sweep.ref_pose, 0.0) if self.camera is not None else None
        else:
            jitter = 0.0
            if timing.jitter_s > 0:
                jitter = float(np.random.default_rng([cfg.seed, self.frame_index, TIMING_STREAM]).uniform(-1, 1))
                jitter *= timing.jitter_s
            period = cfg.lidar.period
            offset = min(max(timing.offset_s + jitter, -period), 0.0)  # the config keeps it inside; rounding only
            shutter = _Shutter(world, period + offset, lambda: self._shoot(world, rng, None, offset))
            sweep = self.sweep(world, rng, advance=shutter)
            shot = shutter.shot if shutter.shot is not None else self._shoot(world, rng, sweep.ref_pose, offset)
        ego_pose = sweep.ref_pose
        images, cameras = [], []
        if shot is not None:
            images.append(shot.image)
            calib = make_calib(self.camera.config, shot.lidar_pose, shot.mount_pose)  # the mount's extrinsics
            stamp = shot.time_offset if timing.stamped or not timing.enabled else timing.offset_s
            cameras.append(replace(calib, time_offset=float(stamp)) if stamp != 0.0 else calib)
        frame = Frame(
            points=sweep.points,
            images=images,
            cameras=cameras,
            ego_pose=ego_pose,
            timestamp=float(world.time),
            frame_index=self.frame_index,
        )
        truth = world.truth(ego_pose)
        truth.camera_time_offset = shot.time_offset if shot is not None else 0.0
        if cfg.visibility:
            self.fill_visibility(truth, sweep, world, shot=shot)
        self.frame_index += 1
        return frame, truth

    def _shoot(self, world: SensorWorld, rng: np.random.Generator, lidar_pose, time_offset: float) -> CameraShot:
        """Render camera 0 now. ``lidar_pose``: the LiDAR pose now if known (None: read from the world). Away from
        the reference time the world state is copied for the visibility truth, which is computed after the sweep."""
        cfg = self.config
        mount = world.site_pose(cfg.camera_site)
        image = self.camera.render_rgb(world.data, mount, rng)
        lidar_pose = world.site_pose(cfg.lidar_site) if lidar_pose is None else lidar_pose
        data, boxes = world.data, None
        if time_offset != 0.0 and cfg.visibility:
            if self._shot_data is None:
                self._shot_data = mujoco.MjData(world.model)
            mujoco.mj_copyData(self._shot_data, world.model, world.data)
            data, boxes = self._shot_data, world.truth(lidar_pose).boxes_world
        return CameraShot(image, mount, lidar_pose, float(time_offset), data, boxes)

    def fill_visibility(
        self,
        truth: Truth,
        sweep: LidarSweep,
        world: SensorWorld,
        cam_pose=None,
        scene_depth: np.ndarray | None = None,
        shot: CameraShot | None = None,
    ) -> None:
        """Set ``truth.num_points``, ``lidar_rays``, ``lidar_visible``, ``visible``, ``occlusion``, ``bbox2d`` and
        ``truncation`` in place.

        Camera: from ``shot`` (``capture``'s: the world as the image shows it), or else from ``cam_pose`` (None: the
        camera site now) with the world as it is now and ``scene_depth`` = ``camera.scene_depth`` when
        ``camera.render_rgb`` has just rendered this world from ``cam_pose`` (None: rendered again). LiDAR visibility
        needs ``sweep`` to be the rig's last sweep (its casting instants); for another it is left unknown (NaN, -1)."""
        n = len(truth)
        truth.num_points = lidar_point_counts(sweep.agent_ids, truth.track_ids)
        last = getattr(self, "_last_slices", None)
        if self.config.lidar_visibility and last is not None and last[0] is sweep:
            ray_agent = np.full(self.lidar.num_rays, -1, dtype=np.int64)
            ray_agent[point_rays(self.lidar, sweep.rings, sweep.points[:, 4])] = sweep.agent_ids
            _, truth.lidar_rays, truth.lidar_visible = lidar_visibility(
                self.caster, self.lidar, last[1], ray_agent, world.geom_agent_ids, truth.track_ids
            )
        else:
            truth.lidar_rays, truth.lidar_visible = np.full(n, -1, dtype=np.int64), np.full(n, np.nan)
        if self.camera is not None:
            if shot is not None:
                data, cam_pose = shot.data, shot.mount_pose
                scene_depth = self.camera.scene_depth  # of the shot's render: capture renders nothing in between
            else:
                data = world.data
                cam_pose = world.site_pose(self.config.camera_site) if cam_pose is None else cam_pose
            vis = camera_visibility(self.camera, data, cam_pose, world.geom_agent_ids, truth.track_ids, scene_depth)
            unoccluded, frac, truth.bbox2d = vis.unoccluded, vis.fraction, vis.boxes
            boxes = shot.boxes_world if shot is not None and shot.boxes_world is not None else truth.boxes_world
            opt = np.linalg.inv(camera_pose_optical(cam_pose))  # optical-from-world, the true camera
            intr = self.camera.config.intrinsics
            truth.truncation = box_truncation(boxes, opt, intr.K, intr.width, intr.height)
        else:
            unoccluded, frac = np.zeros(n, dtype=np.int64), np.zeros(n)
            truth.truncation = np.full(n, np.nan)  # no camera: no image to be truncated by
            truth.bbox2d = np.full((n, 4), np.nan)
        truth.visible = frac
        truth.occlusion = occlusion_levels(frac, unoccluded > 0, truth.num_points, self.config.visibility_levels)


@dataclass
class CameraShot:
    """Camera 0's capture in one frame: the image and the world as the image shows it."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    mount_pose: np.ndarray  # (4, 4) world-from-camera-mount at the capture
    lidar_pose: np.ndarray  # (4, 4) world-from-LiDAR at the capture
    time_offset: float  # s, capture time minus the frame's reference time (<= 0)
    data: mujoco.MjData  # the world state at the capture (the world's own at the reference time)
    boxes_world: np.ndarray | None  # (N, 7) the agents' boxes at the capture; None: the truth's (reference time)


class _Shutter:
    """A sweep's ``advance``: steps the world, splitting the step that crosses ``at`` (s after the sweep start)
    to take the camera image there (``take()``, kept in ``shot``)."""

    def __init__(self, world: SensorWorld, at: float, take: Callable[[], CameraShot]):
        self.world, self.at, self.take = world, at, take
        self.elapsed = 0.0
        self.shot: CameraShot | None = None

    def __call__(self, dt: float) -> None:
        start, end = self.elapsed, self.elapsed + dt
        self.elapsed = end
        if self.shot is None and self.at < end - _EPS:  # the capture falls in [start, end): split this step there
            if self.at - start > _EPS:
                self.world.step(self.at - start)
            self.shot = self.take()
            dt = end - max(self.at, start)
        if dt > _EPS:
            self.world.step(dt)
