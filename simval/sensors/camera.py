"""An off-screen pinhole camera rendered with ``mujoco.Renderer``, with exact OpenCV intrinsics.

The camera needs no camera element in the model: after ``update_scene`` the OpenGL camera of the scene is placed at the
mount pose and its frustum is set from ``fx, fy, cx, cy`` so that a point projects to the pixel OpenCV's
``u = fx * X / Z + cx`` names (pixel centres at integer coordinates; OpenGL's pixel edges are at integers, hence the
half-pixel terms in ``_set_frustum``).

What it draws: every geom group (``CAMERA_GEOMGROUP``), so the camera sees every geom the LiDAR's rays can hit (the
LiDAR may mask the robot's own groups; MuJoCo's default ``MjvOption`` would hide groups 3-5, e.g. the corridor's
ceiling, leaving a black void). Overview renders (``simval.world.preview``) hide the ceilings on purpose.

Frames: the mount pose is world-from-mount with the robot convention (x forward, y left, z up); the optical frame is
OpenCV's (x right, y down, z forward). ``CameraCalib.lidar2cam`` maps LiDAR-frame points into the optical frame.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field

import cv2
import mujoco
import numpy as np

from perception.core.types import CameraCalib
from simval.sensors.image_effects import (
    AutoExposureState,
    CameraMotion,
    ImageEffects,
    add_noise,
    distort,
    distortion_map,
    inverse_depth,
    jpeg_roundtrip,
    motion_effects,
    pixel_velocity,
)

CAMERA_GEOMGROUP = (1, 1, 1, 1, 1, 1)  # geom groups the camera draws (mjvOption.geomgroup): all of them
# optical-from-mount rotation: optical x = -mount y, optical y = -mount z, optical z = mount x
OPTICAL_FROM_MOUNT = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics, pixels, OpenCV convention."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"Intrinsics: focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f"Intrinsics: image size must be > 0, got {self.width}x{self.height}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


# RealSense D435i colour stream at 640x480 as used on the paper's wheelchair (its ROS node).
D435I_640 = Intrinsics(fx=586.78, fy=586.32, cx=330.95, cy=247.79, width=640, height=480)


@dataclass(frozen=True)
class Lighting:
    """Scales applied to the scene's lights (headlight included) for one render; the model is not modified."""

    name: str
    diffuse: float  # scale of every light's diffuse and specular term
    ambient: float  # scale of every light's ambient term
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)  # colour of the light, RGB multipliers


DAY = Lighting("day", diffuse=1.0, ambient=1.0)  # the scene as its map file lights it
OVERCAST = Lighting("overcast", diffuse=0.4, ambient=1.6, tint=(0.92, 0.95, 1.0))  # flat, bluish, no strong key light
NIGHT = Lighting("night", diffuse=0.18, ambient=0.15, tint=(1.0, 0.78, 0.5))  # dim and orange, like sodium lamps
LIGHTING_PRESETS = {p.name: p for p in (DAY, OVERCAST, NIGHT)}  # for scenario files (names map to presets)


@dataclass(frozen=True)
class ImageNoise:
    """Photometric model applied to the rendered image."""

    exposure: float = 1.0  # linear gain on pixel values
    read_sigma: float = 0.0  # Gaussian noise, standard deviation in 8-bit levels

    def __post_init__(self) -> None:
        if not (np.isfinite(self.exposure) and self.exposure > 0):
            raise ValueError(f"ImageNoise.exposure must be > 0, got {self.exposure}")
        if not (np.isfinite(self.read_sigma) and self.read_sigma >= 0):
            raise ValueError(f"ImageNoise.read_sigma must be >= 0, got {self.read_sigma}")


@dataclass(frozen=True)
class CalibrationError:
    """Error of the reported extrinsics: reported lidar2cam = delta @ true lidar2cam (delta in the optical frame)."""

    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rotation vector about optical x, y, z, degrees
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # metres, optical frame

    def matrix(self) -> np.ndarray:
        """(4, 4) the perturbation delta."""
        delta = np.eye(4)
        rv = np.deg2rad(np.asarray(self.rotation_deg, dtype=np.float64))
        quat = np.zeros(4)
        angle = float(np.linalg.norm(rv))
        axis = rv / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
        mujoco.mju_axisAngle2Quat(quat, axis, angle)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat)
        delta[:3, :3] = R.reshape(3, 3)
        delta[:3, 3] = self.translation_m
        return delta


def geom_pixel_extents(geom_ids: np.ndarray, ngeom: int) -> np.ndarray:
    """(H, W) geom id per pixel (-1: none) -> (ngeom, 4) float64 [u0, v0, u1, v1]: the first and last column and row
    holding each geom's pixels (pixel indices, u along a row), NaN for geoms without a pixel."""
    flat = np.asarray(geom_ids).ravel()
    pix = np.flatnonzero(flat >= 0)
    return pixel_extents(pix, flat[pix], np.shape(geom_ids)[1], ngeom)


def pixel_extents(pix: np.ndarray, geoms: np.ndarray, width: int, ngeom: int) -> np.ndarray:
    """``geom_pixel_extents`` of the pixels ``pix`` (flat indices of an image ``width`` wide) of geoms ``geoms``."""
    g = np.asarray(geoms, dtype=np.int64)
    v, u = np.divmod(np.asarray(pix, dtype=np.int64), width)
    lo = np.full((2, ngeom), np.iinfo(np.int64).max)
    hi = np.full((2, ngeom), -1)
    for k, coord in enumerate((u, v)):  # one-dimensional ufunc.at: ~30x faster than on (ngeom, 2) rows
        np.minimum.at(lo[k], g, coord)
        np.maximum.at(hi[k], g, coord)
    out = np.r_[lo, hi].T.astype(np.float64)
    out[hi[0] < 0] = np.nan
    return out


def decode_segids(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 ID colours of a segmentation render -> (...) int32 raw segmentation ids (segid + 1, 0 none)."""
    ids = rgb[..., 0].astype(np.int32)
    ids |= rgb[..., 1].astype(np.int32) << 8
    ids |= rgb[..., 2].astype(np.int32) << 16
    return ids


def _pixel_bounds(rect, width: int, height: int) -> tuple[int, int, int, int] | None:
    """[u0, v0, u1, v1] pixel rectangle (inclusive, fractional) -> (u0, v0, w, h) integer region covering it inside
    the image; None when nothing of it is inside."""
    u0, v0, u1, v1 = (float(x) for x in rect)
    a, b = max(int(np.floor(u0)), 0), min(int(np.ceil(u1)), width - 1)
    c, d = max(int(np.floor(v0)), 0), min(int(np.ceil(v1)), height - 1)
    return (a, c, b - a + 1, d - c + 1) if b >= a and d >= c else None


@dataclass(frozen=True)
class CameraConfig:
    intrinsics: Intrinsics = D435I_640
    lighting: Lighting = DAY
    noise: ImageNoise = field(default_factory=ImageNoise)
    calibration_error: CalibrationError = field(default_factory=CalibrationError)
    shadows: bool = False  # shadows cost ~2.5x render time on software GL (95-125 ms vs 37-47 ms at 640x480)
    msaa_samples: int = 0  # multisample anti-aliasing; 4 (MuJoCo's default) doubles the render time on llvmpipe
    # Tessellation of the round primitives (spheres, capsules, cylinders: the agents' limbs and heads, poles): slices
    # around and stacks along. MuJoCo's 28 x 16 costs a third of a campus render on llvmpipe (38 vs 26 ms CPU at 16 x
    # 8) for 0.25 % of the pixels changed by more than 8 levels, on the silhouettes of round parts.
    num_slices: int = 16
    num_stacks: int = 8
    max_geom: int | None = None  # capacity of the render scene; None: the model's geoms + 500. Keep it small: the
    # segmentation readout walks every slot (mujoco.Renderer's default of 10000 makes it ~0.5 s per render)
    effects: ImageEffects = field(default_factory=ImageEffects)  # distortion, blur, shutter, noise, AE, JPEG: all off


class GLBackendError(RuntimeError):
    """No usable OpenGL backend for off-screen rendering."""


def _gl_help() -> str:
    gl = os.environ.get("MUJOCO_GL", "<unset>")
    from mujoco.rendering.classic import gl_context

    loaded = gl_context.GLContext.__module__.rsplit(".", 1)[-1]  # the backend mujoco chose when it was imported
    return (
        f"off-screen rendering needs an OpenGL backend (MUJOCO_GL={gl}, mujoco loaded {loaded!r}). Set MUJOCO_GL=egl "
        "(needs libEGL, e.g. `apt install libegl1`; software llvmpipe works without a GPU) or MUJOCO_GL=osmesa "
        "(`apt install libosmesa6`) before mujoco is first imported; `import simval` before `import mujoco` sets egl."
    )


def camera_pose_optical(mount_pose: np.ndarray) -> np.ndarray:
    """(4, 4) world-from-mount -> world-from-optical."""
    T = np.array(mount_pose, dtype=np.float64)
    T[:3, :3] = T[:3, :3] @ OPTICAL_FROM_MOUNT.T
    return T


def make_calib(config: CameraConfig, lidar_pose: np.ndarray, camera_mount_pose: np.ndarray) -> CameraCalib:
    """Calibration from the two mounting poses (both world-from-sensor, or both robot-from-sensor), with the
    configured calibration error applied to the reported extrinsics."""
    w_from_opt = camera_pose_optical(camera_mount_pose)
    lidar2cam = np.linalg.inv(w_from_opt) @ np.asarray(lidar_pose, dtype=np.float64)
    lidar2cam = config.calibration_error.matrix() @ lidar2cam
    intr = config.intrinsics
    distortion = config.effects.distortion.array()
    return CameraCalib(
        intrinsics=intr.K, lidar2cam=lidar2cam, width=intr.width, height=intr.height, distortion=distortion
    )


class Camera:
    """One off-screen renderer. Use as a context manager or call ``close()``."""

    def __init__(self, model: mujoco.MjModel, config: CameraConfig | None = None):
        self.config = cfg = config or CameraConfig()
        self.model = model
        if cfg.msaa_samples < 0:
            raise ValueError(f"CameraConfig.msaa_samples must be >= 0, got {cfg.msaa_samples}")
        if cfg.num_slices < 3 or cfg.num_stacks < 2:
            raise ValueError(
                f"CameraConfig.num_slices / num_stacks must be >= 3 / >= 2, got {cfg.num_slices} / {cfg.num_stacks}"
            )
        intr = cfg.intrinsics
        # The context reads the off-screen buffer size, sample count and tessellation from the model when it is
        # created (its primitives are built then).
        glob, quality = model.vis.global_, model.vis.quality
        settings = [
            (glob, "offwidth", max(glob.offwidth, intr.width)),
            (glob, "offheight", max(glob.offheight, intr.height)),
            (quality, "offsamples", cfg.msaa_samples),
            (quality, "numslices", cfg.num_slices),
            (quality, "numstacks", cfg.num_stacks),
        ]
        saved = [(obj, name, getattr(obj, name)) for obj, name, _ in settings]
        for obj, name, value in settings:
            setattr(obj, name, value)
        try:
            max_geom = cfg.max_geom if cfg.max_geom is not None else model.ngeom + 500  # + decor (sites, frames)
            self._renderer = mujoco.Renderer(model, intr.height, intr.width, max_geom=max_geom)
        except mujoco.FatalError as exc:
            if "OpenGL" in str(exc) or "GL" in str(exc):
                raise GLBackendError(_gl_help()) from exc
            raise
        except (AttributeError, ImportError, RuntimeError) as exc:  # backend libraries missing or failing to load
            raise GLBackendError(f"{_gl_help()} ({type(exc).__name__}: {exc})") from exc
        finally:
            for obj, name, value in saved:
                setattr(obj, name, value)
        self.scene_option = mujoco.MjvOption()  # what update_scene draws: every geom group (CAMERA_GEOMGROUP)
        self.scene_option.geomgroup[:] = CAMERA_GEOMGROUP
        self._seg_enabled = False
        self._rgb = np.empty((intr.height, intr.width, 3), dtype=np.uint8)  # read buffers, reused by every render
        self._depth = np.empty((intr.height, intr.width), dtype=np.float32)
        self.scene_depth = np.empty((intr.height, intr.width), dtype=np.float32)  # of the last render_rgb (see there)
        self._depth_iso = np.empty((intr.height, intr.width), dtype=np.float32)
        self._noise = np.empty((intr.height, intr.width, 3), dtype=np.float32)
        fx = cfg.effects
        self._distortion_maps = None
        if fx.distortion.enabled:  # built (and checked for invertibility) once per camera
            self._distortion_maps = distortion_map(intr.K, fx.distortion.coeffs, intr.width, intr.height)
        self.auto_exposure = AutoExposureState(fx.auto_exposure)  # its gain is the camera's state between frames
        self._last_mount: tuple[float, np.ndarray] | None = None  # (time, world-from-mount) of the last render_rgb

    # -- lifecycle --------------------------------------------------------------------------------------------------
    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # -- rendering --------------------------------------------------------------------------------------------------
    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            raise RuntimeError("Camera is closed")
        return self._renderer

    def _set_frustum(self, mount_pose: np.ndarray) -> None:
        intr = self.config.intrinsics
        T = np.asarray(mount_pose, dtype=np.float64)
        fwd, up = T[:3, 0], T[:3, 2]  # mount x forward, z up
        for cam in self.renderer.scene.camera:
            cam.pos[:] = T[:3, 3]
            cam.forward[:] = fwd
            cam.up[:] = up
            cam.orthographic = 0
            n = cam.frustum_near
            left = n * (-0.5 - intr.cx) / intr.fx
            right = n * (intr.width - 0.5 - intr.cx) / intr.fx
            cam.frustum_center = 0.5 * (left + right)
            cam.frustum_width = 0.5 * (right - left)
            cam.frustum_top = n * (intr.cy + 0.5) / intr.fy
            cam.frustum_bottom = -n * (intr.height - 0.5 - intr.cy) / intr.fy

    def _set_lighting(self) -> None:
        light = self.config.lighting
        scene = self.renderer.scene
        if light == DAY:
            return
        tint = np.asarray(light.tint, dtype=np.float32)
        for lt in scene.lights[: scene.nlight]:
            lt.diffuse[:] = lt.diffuse * light.diffuse * tint
            lt.specular[:] = lt.specular * light.diffuse * tint
            lt.ambient[:] = lt.ambient * light.ambient * tint

    def update(self, data: mujoco.MjData, mount_pose: np.ndarray) -> None:
        """Build the render scene of ``data`` seen from ``mount_pose`` (world-from-mount)."""
        r = self.renderer
        r.update_scene(data, camera=-1, scene_option=self.scene_option)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.config.shadows)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._set_frustum(mount_pose)
        self._set_lighting()

    def render_rgb(
        self,
        data: mujoco.MjData,
        mount_pose: np.ndarray,
        rng: np.random.Generator | None = None,
        *,
        time: float | None = None,
        motion: CameraMotion | None = None,
    ):
        """(H, W, 3) uint8 RGB. ``rng`` draws the read and shot noise (required when either is on).

        ``CameraConfig.effects`` are applied after the render (see ``simval.sensors.image_effects``). Motion blur and
        rolling shutter use ``motion`` (the camera's velocity) or else the mean velocity since the previous call, from
        the two mount poses and times (``time``, s, default ``data.time``; none when the time has not advanced);
        auto-exposure steps by the time since the previous frame.

        The same render's depth buffer is kept in ``scene_depth`` (raw window depth, (H, W) float32, image rows top
        down, of the pinhole render): the visibility truth compares agents' depths against it instead of rendering the
        scene again."""
        self.update(data, mount_pose)
        self._segmentation(False)
        img = self._render_pixels(self.scene_depth)
        fx = self.config.effects
        dt = None
        time = float(data.time if time is None else time)
        if self._last_mount is not None and time > self._last_mount[0]:
            dt = time - self._last_mount[0]
            if motion is None and fx.needs_motion:
                motion = CameraMotion.from_poses(self._last_mount[1], mount_pose, dt)
        self._last_mount = (time, np.array(mount_pose, dtype=np.float64))
        if fx.needs_motion and motion is not None and not motion.is_zero():
            img = self._motion(img, mount_pose, motion)
        if self._distortion_maps is not None:
            img = distort(img, self._distortion_maps)
        img = self._photometric(img, rng)
        if fx.auto_exposure.enabled:
            self.auto_exposure.update(float(np.mean(cv2.mean(img)[:3])), dt or fx.auto_exposure.frame_period_s)
        if fx.jpeg.enabled:
            img = jpeg_roundtrip(img, fx.jpeg.quality)
        return img

    def _motion(self, img: np.ndarray, mount_pose: np.ndarray, motion: CameraMotion) -> np.ndarray:
        """Motion blur and rolling shutter of the pinhole render ``img`` for a camera moving with ``motion``."""
        fx, intr = self.config.effects, self.config.intrinsics
        R_opt = camera_pose_optical(mount_pose)[:3, :3]  # world-from-optical
        v_opt = R_opt.T @ np.asarray(motion.linear, dtype=np.float64)
        w_opt = R_opt.T @ np.asarray(motion.angular, dtype=np.float64)
        inv_z = None
        if np.any(v_opt):
            extent = self.model.stat.extent  # the near and far planes mujoco.Renderer's depth readout uses
            near, far = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
            inv_z = inverse_depth(self.scene_depth, near, far)
        du, dv = pixel_velocity(intr.K, intr.width, intr.height, v_opt, w_opt, inv_z)
        exposure = fx.motion_blur.exposure_s if fx.motion_blur.enabled else None
        row_time = fx.rolling_shutter.row_time_s if fx.rolling_shutter.enabled else None
        return motion_effects(img, du, dv, exposure, row_time, fx.motion_blur.max_samples)

    def render_scene_depth(self, data: mujoco.MjData, mount_pose: np.ndarray) -> np.ndarray:
        """Render the scene as ``render_rgb`` does, for its depth buffer only: returns ``scene_depth``."""
        self.update(data, mount_pose)
        self._segmentation(False)
        self._render_pixels(self.scene_depth)
        return self.scene_depth

    def render_rgb_reference(self, data: mujoco.MjData, mount_pose: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB through ``mujoco.Renderer.render`` (no photometric model); ``render_rgb``'s reference."""
        self.update(data, mount_pose)
        self._segmentation(False)
        return self.renderer.render()

    def _render_pixels(self, depth_out: np.ndarray | None) -> np.ndarray:
        """Render the current scene with its flags; returns a new (H, W, 3) uint8 image and writes the depth buffer
        into ``depth_out`` if given. ``mujoco.Renderer.render`` reads colour or depth, each from a render of its own;
        here one ``mjr_render`` gives both (through the renderer's context and viewport, which it does not expose)."""
        r = self.renderer
        if r._gl_context:
            r._gl_context.make_current()
        mujoco.mjr_render(r._rect, r.scene, r._mjr_context)
        mujoco.mjr_readPixels(self._rgb, None if depth_out is None else self._depth, r._rect, r._mjr_context)
        if depth_out is not None:
            np.copyto(depth_out, self._depth[::-1])
        return self._rgb[::-1].copy()  # OpenGL rows run bottom up

    def _photometric(self, img: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        noise, fx = self.config.noise, self.config.effects
        shot, auto = fx.shot_noise.enabled, fx.auto_exposure.enabled
        if noise.exposure == 1.0 and noise.read_sigma == 0.0 and not shot and not auto:
            return img
        if (noise.read_sigma > 0 or shot) and rng is None:
            what = "ImageEffects.shot_noise" if shot else "ImageNoise.read_sigma > 0"
            raise ValueError(f"Camera.render_rgb: {what} needs an rng")
        out = img.astype(np.float32)  # in place from here (the same values as out-of-place, fewer 3.7 MB buffers)
        gain = noise.exposure * self.auto_exposure.gain if auto else noise.exposure
        out *= np.float32(gain)
        if noise.read_sigma > 0 or shot:
            add_noise(out, rng, fx.shot_noise.gain if shot else None, noise.read_sigma, self._noise)
        np.rint(out, out=out)
        np.clip(out, 0, 255, out=out)
        return out.astype(np.uint8)

    def _segmentation(self, on: bool) -> None:
        if on and not self._seg_enabled:
            self.renderer.enable_segmentation_rendering()
        elif not on and self._seg_enabled:
            self.renderer.disable_segmentation_rendering()
        self._seg_enabled = on

    def render_segids(self, depth_out: np.ndarray | None = None) -> np.ndarray:
        """(H, W) int32 raw segmentation ids of the current scene: the scene geom's segid + 1, 0 for background; the
        same render's raw depth into ``depth_out`` ((H, W) float32) if given.

        Renders the ID colours in RGB mode and decodes them, which skips ``mujoco.Renderer``'s per-pixel remapping
        (``render_geom_ids_reference`` is that path). Needs ``msaa_samples = 0``: multisampling blends ID colours."""
        return decode_segids(self.render_segids_rgb(depth_out))

    def render_segids_rgb(self, depth_out: np.ndarray | None = None) -> np.ndarray:
        """``render_segids``' render: the (H, W, 3) uint8 ID colours (and the raw depth into ``depth_out``)."""
        with self._id_colours():
            return self._render_pixels(depth_out)

    @contextlib.contextmanager
    def _id_colours(self):
        """Render ID colours (segmentation ids in RGB) inside the block, the scene's flags restored after."""
        self._segmentation(False)
        flags = self.renderer.scene.flags
        seg, idc = mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR
        saved = (flags[seg], flags[idc])
        flags[seg], flags[idc] = 1, 1
        try:
            yield
        finally:
            flags[seg], flags[idc] = saved

    def segid_geoms(self) -> np.ndarray:
        """(ngeom + 2,) geom id of each raw segmentation id of the current scene (-1: background, not a geom)."""
        scene = self.renderer.scene
        lut = np.full(scene.ngeom + 2, -1, dtype=np.int32)
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        for g in scene.geoms[: scene.ngeom]:  # (scene.geoms builds a tuple of every slot: read it once)
            if g.segid >= 0 and g.objtype == geom_type:
                lut[g.segid + 1] = g.objid
        return lut

    def render_geom_ids(self, data: mujoco.MjData | None = None, mount_pose: np.ndarray | None = None) -> np.ndarray:
        """(H, W) int32 geom id per pixel, -1 where no geom. Without arguments renders the current scene again."""
        if data is not None:
            self.update(data, mount_pose)
        if self.config.msaa_samples:
            return self.render_geom_ids_reference()
        lut = self.segid_geoms()
        ids = self.render_segids()
        return lut[np.where(ids < len(lut), ids, 0)]

    def render_geom_ids_reference(self) -> np.ndarray:
        """``render_geom_ids`` of the current scene through ``mujoco.Renderer``'s segmentation mode (reference)."""
        self._segmentation(True)
        seg = self.renderer.render()
        self._segmentation(False)
        ids = seg[..., 0].copy()
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1  # (an enum operand would compare per element)
        return ids

    def _hide_others(self, keep_geoms: np.ndarray) -> list:
        hidden = []
        for g in self.renderer.scene.geoms[: self.renderer.scene.ngeom]:
            if g.objtype != mujoco.mjtObj.mjOBJ_GEOM or not keep_geoms[g.objid]:
                hidden.append((g, g.type))
                g.type = mujoco.mjtGeom.mjGEOM_NONE
        return hidden

    def render_isolated(self, keep_geoms: np.ndarray) -> np.ndarray:
        """(H, W) int32 geom ids of the current scene with every geom not in ``keep_geoms`` (bool (ngeom,)) hidden,
        so nothing else can occlude the kept ones. The scene is restored afterwards."""
        hidden = self._hide_others(keep_geoms)
        try:
            return self.render_geom_ids()
        finally:
            for g, t in hidden:
                g.type = t

    def geom_pixel_counts_in_front(
        self,
        keep_geoms: np.ndarray,
        scene_depth: np.ndarray,
        rects: np.ndarray | None = None,
        rect_geoms: list[np.ndarray] | None = None,
    ) -> tuple:
        """Isolation render of ``keep_geoms`` (bool (ngeom,)) -> ((ngeom,) int64 pixels of each kept geom, (ngeom,)
        int64 of those pixels where the geom is also the front surface of the full scene whose depth buffer is
        ``scene_depth`` (``render_rgb``'s): where its depth equals the scene's there, (ngeom, 4) float64 extent
        [u0, v0, u1, v1] of those front pixels (``geom_pixel_extents``)).

        ``rects`` ((K, 4) [u0, v0, u1, v1] pixels, e.g. ``screen_rects`` of the kept agents) with ``rect_geoms`` (K
        arrays of geom ids: whose pixels each rectangle counts): only these regions are read back and scanned, each
        counting its own geoms' pixels (so neighbours' pixels are never counted twice). Exact when each geom's pixels
        lie inside its rectangle (conservative screen rectangles); it saves reading and scanning the whole image for
        a few small agents. None: the whole image (the reference).

        Equal depth means the same surface: the scene and the isolation render rasterise the geom with the same
        transforms, so its fragments get bit-identical depths, and any other surface in front has another depth."""
        if self.config.msaa_samples:
            raise ValueError("Camera.geom_pixel_counts_in_front needs CameraConfig.msaa_samples = 0")
        if np.shape(scene_depth) != self._depth_iso.shape:
            raise ValueError(
                f"Camera.geom_pixel_counts_in_front: scene_depth has shape {np.shape(scene_depth)}, the camera renders "
                f"{self._depth_iso.shape}"
            )
        hidden = self._hide_others(keep_geoms)
        try:
            lut = self.segid_geoms()
            if rects is None:
                rgb = self.render_segids_rgb(self._depth_iso)
                regions = [(0, 0, *self._depth_iso.shape[::-1], rgb, self._depth_iso, None)]
            else:
                if rect_geoms is None or len(rect_geoms) != len(rects):
                    raise ValueError("Camera.geom_pixel_counts_in_front: rects need one rect_geoms entry each")
                self._render_segids_only()
                regions = []
                for rect, geoms in zip(rects, rect_geoms, strict=True):
                    bounds = _pixel_bounds(rect, *self._depth_iso.shape[::-1])
                    if bounds is not None:
                        regions.append((*self._read_segids(*bounds), np.isin(lut, geoms)))
        finally:
            for g, t in hidden:
                g.type = t
        counts = np.zeros((2, self.model.ngeom), dtype=np.int64)
        extents = np.full((self.model.ngeom, 4), np.nan)
        is_geom = lut >= 0
        for u0, v0, w, h, rgb, depth, own in regions:
            ids = decode_segids(rgb).ravel()
            ids = np.where(ids < len(lut), ids, 0)
            if own is not None:  # this region counts its own geoms only
                ids = np.where(own[ids], ids, 0)
            front = (depth == scene_depth[v0 : v0 + h, u0 : u0 + w]).ravel()
            for row, per_segid in enumerate(
                (np.bincount(ids, minlength=len(lut)), np.bincount(ids[front], minlength=len(lut)))
            ):
                np.add.at(counts[row], lut[is_geom], per_segid[: len(lut)][is_geom])
            pix = np.flatnonzero(front & (ids > 0))
            geoms = lut[ids[pix]]
            on_geom = geoms >= 0
            ext = pixel_extents(pix[on_geom], geoms[on_geom], w, self.model.ngeom) + np.array([u0, v0, u0, v0])
            extents = np.c_[np.fmin(extents[:, :2], ext[:, :2]), np.fmax(extents[:, 2:], ext[:, 2:])]
        return counts[0], counts[1], extents

    def _render_segids_only(self) -> None:
        """Render the current scene's ID colours (``render_segids``' render) without reading anything back."""
        r = self.renderer
        with self._id_colours():
            if r._gl_context:
                r._gl_context.make_current()
            mujoco.mjr_render(r._rect, r.scene, r._mjr_context)

    def _read_segids(self, u0: int, v0: int, w: int, h: int) -> tuple:
        """Read the pixels [u0, u0 + w) x [v0, v0 + h) (image rows top down) of the last render: (u0, v0, w, h,
        (h, w, 3) uint8 ID colours, (h, w) float32 raw depth), rows top down."""
        rgb = np.empty((h, w, 3), dtype=np.uint8)
        depth = np.empty((h, w), dtype=np.float32)
        bottom = self._depth_iso.shape[0] - (v0 + h)  # OpenGL rows run bottom up
        mujoco.mjr_readPixels(rgb, depth, mujoco.MjrRect(u0, bottom, w, h), self.renderer._mjr_context)
        return u0, v0, w, h, rgb[::-1], depth[::-1]

    def geom_pixel_counts(self, keep_geoms: np.ndarray | None = None) -> np.ndarray:
        """(ngeom,) int64 pixels of each model geom in the current scene (only ``keep_geoms`` drawn, if given)."""
        hidden = self._hide_others(keep_geoms) if keep_geoms is not None else []
        try:
            if self.config.msaa_samples:
                ids = self.render_geom_ids_reference()
                return np.bincount(ids[ids >= 0], minlength=self.model.ngeom)
            lut = self.segid_geoms()
            segids = self.render_segids()
        finally:
            for g, t in hidden:
                g.type = t
        per_segid = np.bincount(segids.ravel(), minlength=len(lut))[: len(lut)]
        counts = np.zeros(self.model.ngeom, dtype=np.int64)
        is_geom = lut >= 0
        np.add.at(counts, lut[is_geom], per_segid[is_geom])
        return counts
