"""A spinning multi-beam LiDAR raycast in a MuJoCo scene, with per-point timing and motion distortion.

The beam pattern (elevations and firing table) is data: ``RS16`` (the paper's RoboSense RS-LiDAR-16, the default),
``VLP16`` and ``OS1_128`` (an Ouster OS1-128 like CODa's). Every ray fires at a known time ``t = i * T_az + t_channel``
(azimuth index ``i``, one firing sequence per azimuth) and its azimuth follows the rotation at that instant.

A sweep advances the world in azimuth slices (``advance(dt)`` between slices), so that moving agents and the robot's own
motion appear as a real spinning sensor sees them. Rays of one slice are cast together (``simval.sensors.raycast``:
``mj_multiRay``, or the faster exact ``SplitCaster``; ``cast_rays_loop`` is the per-ray reference).

Reference time of a sweep: its end (``t_offset <= 0``), when the camera image and the ground truth are taken. Points
are expressed in the LiDAR frame: without deskew each point is in the sensor frame at its own firing instant (what a
driver outputs), with deskew it is moved into the LiDAR frame at the reference time using the exact ego poses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from simval.sensors.raycast import RaycastScene, SplitCaster, cast_rays


@dataclass(frozen=True)
class BeamPattern:
    """Channels of a spinning LiDAR, in firing order."""

    name: str
    elevations_deg: tuple[float, ...]  # (C,) vertical angle of each channel, degrees, + up
    channel_times_us: tuple[float, ...]  # (C,) firing time of each channel after the start of its sequence, us
    sequence_us: float  # duration of one firing sequence (every channel fires once per azimuth), us
    azimuth_offsets_deg: tuple[float, ...] = ()  # (C,) horizontal offset of each channel, degrees; empty = zeros

    def __post_init__(self) -> None:
        c = len(self.elevations_deg)
        if c == 0:
            raise ValueError(f"BeamPattern {self.name!r}: elevations_deg is empty")
        if len(self.channel_times_us) != c:
            raise ValueError(
                f"BeamPattern {self.name!r}: channel_times_us has {len(self.channel_times_us)} entries, "
                f"elevations_deg has {c}"
            )
        if self.azimuth_offsets_deg and len(self.azimuth_offsets_deg) != c:
            raise ValueError(
                f"BeamPattern {self.name!r}: azimuth_offsets_deg has {len(self.azimuth_offsets_deg)} entries, "
                f"expected {c}"
            )
        el = np.asarray(self.elevations_deg, dtype=np.float64)
        if not np.all(np.isfinite(el)) or np.any(np.abs(el) >= 90.0):
            raise ValueError(f"BeamPattern {self.name!r}: elevations_deg must lie in (-90, 90), got {el.tolist()}")
        if not self.sequence_us > 0:
            raise ValueError(f"BeamPattern {self.name!r}: sequence_us must be > 0, got {self.sequence_us}")
        t = np.asarray(self.channel_times_us, dtype=np.float64)
        if np.any(t < 0) or np.any(t >= self.sequence_us):
            raise ValueError(
                f"BeamPattern {self.name!r}: channel_times_us must lie in [0, sequence_us={self.sequence_us}), "
                f"got {t.tolist()}"
            )

    @property
    def num_channels(self) -> int:
        return len(self.elevations_deg)


# RoboSense RS-LiDAR-16: -15..+15 deg in 2 deg steps (channels 1-8 downward, 9-16 upward), one sequence every
# 55.5 us, channels 2.8 us apart (rs_driver decoder_RS16).
RS16 = BeamPattern(
    name="RS-LiDAR-16",
    elevations_deg=tuple(float(e) for e in range(-15, 16, 2)),
    channel_times_us=tuple(2.8 * i for i in range(16)),
    sequence_us=55.5,
)

# Velodyne VLP-16: the same 16 elevations fired interleaved, 55.296 us per sequence, 2.304 us apart.
VLP16 = BeamPattern(
    name="VLP-16",
    elevations_deg=(-15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0),
    channel_times_us=tuple(2.304 * i for i in range(16)),
    sequence_us=55.296,
)

# Ouster OS1-128 as on CODa: 128 channels uniform over +-22.5 deg, all fired together per column, 1024 columns at
# 10 Hz (97.65625 us per column, 0.3515625 deg azimuth step).
OS1_128 = BeamPattern(
    name="OS1-128",
    elevations_deg=tuple(float(e) for e in np.linspace(-22.5, 22.5, 128)),
    channel_times_us=(0.0,) * 128,
    sequence_us=97.65625,
)


@dataclass(frozen=True)
class LidarNoise:
    """Measurement model. Defaults follow the RS-16 datasheet (+-2 cm) and AWSIM's angular noise order."""

    range_sigma: float = 0.02  # m, Gaussian range noise
    angle_sigma_deg: float = 0.01  # deg, Gaussian jitter of each beam's true direction (azimuth and elevation)
    drop_rate: float = 0.0  # probability that any return is lost
    weak_signal: float = 0.01  # signal level at which a return is lost with probability 1/e (0 disables)
    reference_range: float = 10.0  # m, range at which the signal equals reflectivity * cos(incidence)
    attenuation: float = 0.004  # 1/m, atmospheric attenuation of the reported intensity
    intensity_sigma: float = 0.0  # Gaussian noise on the reported intensity (intensity in [0, 1])

    def __post_init__(self) -> None:
        non_negative = {
            "range_sigma": self.range_sigma,
            "angle_sigma_deg": self.angle_sigma_deg,
            "weak_signal": self.weak_signal,
            "attenuation": self.attenuation,
            "intensity_sigma": self.intensity_sigma,
        }
        for name, v in non_negative.items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"LidarNoise.{name} must be finite and >= 0, got {v}")
        if not 0.0 <= self.drop_rate < 1.0:
            raise ValueError(f"LidarNoise.drop_rate must lie in [0, 1), got {self.drop_rate}")
        if not self.reference_range > 0:
            raise ValueError(f"LidarNoise.reference_range must be > 0, got {self.reference_range}")


NO_NOISE = LidarNoise(range_sigma=0.0, angle_sigma_deg=0.0, drop_rate=0.0, weak_signal=0.0)


@dataclass(frozen=True)
class LidarConfig:
    """One spinning LiDAR. Scenario files fill these fields."""

    pattern: BeamPattern = RS16
    rate_hz: float = 10.0  # rotations per second (one sweep per rotation)
    azimuth_step_deg: float = 0.2  # deg between firing sequences
    min_range: float = 0.4  # m, closer returns are discarded (blind zone)
    max_range: float = 150.0  # m
    start_azimuth_deg: float = 180.0  # deg from +x (counter-clockwise) where a sweep begins: behind the sensor
    clockwise: bool = True  # rotation seen from above (Velodyne and RoboSense spin clockwise)
    slices: int = 10  # azimuth slices per sweep for motion distortion; the world advances between slices
    deskew: bool = False  # move every point into the LiDAR frame at the reference time using ego motion
    noise: LidarNoise = field(default_factory=LidarNoise)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"LidarConfig.rate_hz must be > 0, got {self.rate_hz}")
        if not 0 < self.azimuth_step_deg <= 90:
            raise ValueError(f"LidarConfig.azimuth_step_deg must lie in (0, 90], got {self.azimuth_step_deg}")
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(
                f"LidarConfig: need 0 <= min_range < max_range, got min_range={self.min_range}, "
                f"max_range={self.max_range}"
            )
        if self.slices < 1:
            raise ValueError(f"LidarConfig.slices must be >= 1, got {self.slices}")
        n_az = self.num_azimuths
        needed = n_az * self.pattern.sequence_us * 1e-6
        if needed > self.period * (1 + 1e-3):
            raise ValueError(
                f"LidarConfig: azimuth_step_deg={self.azimuth_step_deg} at rate_hz={self.rate_hz} needs {n_az} firing "
                f"sequences of {self.pattern.sequence_us} us = {needed * 1e3:.1f} ms, more than the "
                f"{self.period * 1e3:.1f} ms of one rotation ({self.pattern.name})"
            )

    @property
    def period(self) -> float:
        """Seconds per sweep."""
        return 1.0 / self.rate_hz

    @property
    def num_azimuths(self) -> int:
        return int(round(360.0 / self.azimuth_step_deg))

    @property
    def num_rays(self) -> int:
        return self.num_azimuths * self.pattern.num_channels


def vlp16_config(**kw) -> LidarConfig:
    return LidarConfig(pattern=VLP16, **kw)


def os1_128_config(**kw) -> LidarConfig:
    """OS1-128 as on CODa: 1024 columns at 10 Hz, 120 m range (0.3 m blind zone)."""
    kw.setdefault("azimuth_step_deg", 360.0 / 1024)
    kw.setdefault("min_range", 0.3)
    kw.setdefault("max_range", 120.0)
    return LidarConfig(pattern=OS1_128, **kw)


@dataclass
class LidarSweep:
    """One sweep. Points are ordered by firing time."""

    points: np.ndarray  # (N, 5) float32 [x, y, z, intensity, t_offset] LiDAR frame; t_offset s, <= 0
    geom_ids: np.ndarray  # (N,) int32 hit geom
    agent_ids: np.ndarray  # (N,) int64 agent track id of the hit geom, -1 static
    rings: np.ndarray  # (N,) int16 channel index (firing order)
    ref_pose: np.ndarray  # (4, 4) world-from-LiDAR at the reference time (end of the sweep)
    num_rays: int  # rays fired

    def __len__(self) -> int:
        return len(self.points)

    def points_on(self, agent_id: int) -> int:
        return int(np.count_nonzero(self.agent_ids == agent_id))


# --------------------------------------------------------------------------------------------------------------------
# The sensor.


def _unit(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    """Azimuth from +x counter-clockwise, elevation up, radians -> (..., 3) unit vectors."""
    ce = np.cos(el)
    out = np.empty((*np.shape(az), 3))
    np.multiply(ce, np.cos(az), out=out[..., 0])
    np.multiply(ce, np.sin(az), out=out[..., 1])
    np.sin(el, out=out[..., 2])
    return out


@dataclass
class _Draws:
    """The noise of one sweep, drawn for every ray before casting."""

    jitter: np.ndarray  # (R, 2) rad, azimuth and elevation of each beam's true direction
    range_eps: np.ndarray  # (R,) m
    drop_u: np.ndarray  # (R,) uniform draws of the dropout
    inten_eps: np.ndarray | None  # (R,) intensity noise, None without


@dataclass
class _Hits:
    """What every ray of one sweep hit."""

    dist: np.ndarray  # (R,) m
    geom: np.ndarray  # (R,) int32 geom id, -1 for no hit
    normal: np.ndarray  # (R, 3) surface normal, world frame
    d_world: np.ndarray  # (R, 3) true beam directions, world frame
    slice_of: np.ndarray  # (R,) slice each ray was cast in
    poses: list  # per slice, (4, 4) world-from-LiDAR; the last is the sweep's reference


class Lidar:
    """A spinning LiDAR: the firing table is built once; ``sweep`` casts one rotation."""

    def __init__(self, config: LidarConfig | None = None):
        self.config = cfg = config or LidarConfig()
        pat = cfg.pattern
        n_az, n_ch = cfg.num_azimuths, pat.num_channels
        t_az = cfg.period / n_az  # s between sequences (>= the pattern's sequence, checked in the config)
        t_ch = np.asarray(pat.channel_times_us) * 1e-6  # (C,)
        t = np.arange(n_az)[:, None] * t_az + t_ch[None, :]  # (A, C) firing time from the sweep start, s
        omega = 2 * np.pi * cfg.rate_hz * (-1.0 if cfg.clockwise else 1.0)  # rad/s about +z
        off = np.deg2rad(np.asarray(pat.azimuth_offsets_deg or (0.0,) * n_ch))
        az = np.deg2rad(cfg.start_azimuth_deg) + omega * t + off[None, :]  # (A, C) rad
        el = np.broadcast_to(np.deg2rad(np.asarray(pat.elevations_deg))[None, :], (n_az, n_ch))
        order = np.argsort(t.reshape(-1), kind="stable")  # firing order (channels may share an instant)
        self.fire_time = t.reshape(-1)[order]  # (R,) s from sweep start
        self.azimuth = az.reshape(-1)[order]  # (R,) rad
        self.elevation = el.reshape(-1)[order]  # (R,) rad
        self.ring = np.broadcast_to(np.arange(n_ch, dtype=np.int16)[None, :], (n_az, n_ch)).reshape(-1)[order]
        self.dirs = _unit(self.azimuth, self.elevation)  # (R, 3) nominal directions, LiDAR frame

    @property
    def num_rays(self) -> int:
        return len(self.fire_time)

    def slice_bounds(self, slices: int) -> np.ndarray:
        """(S + 2,) ray index bounds: slice k holds rays fired nearest to k * period / S (k = 0..S)."""
        period = self.config.period
        if slices <= 1:
            return np.array([0, self.num_rays, self.num_rays])
        dt = period / slices
        edges = (np.arange(slices) + 0.5) * dt  # (S,) midpoints between casting instants
        inner = np.searchsorted(self.fire_time, edges, side="left")
        return np.concatenate([[0], inner, [self.num_rays]])

    def sweep(
        self,
        scene: RaycastScene,
        pose: Callable[[], np.ndarray],
        rng: np.random.Generator,
        advance: Callable[[float], object] | None = None,
        cast: Callable = cast_rays,
    ) -> LidarSweep:
        """Cast one rotation.

        pose() -> (4, 4) world-from-LiDAR of the current world state. advance(dt) moves the world by dt seconds; with
        it the sweep is cast in ``config.slices`` + 1 azimuth slices and the world ends one period later; without it
        (or with slices = 1) every ray sees the current state (a snapshot, as peer simulators do).
        Random draws come from ``rng`` in a fixed order, so one seed gives the same bytes. ``cast`` is the ray caster
        (``cast_rays_loop`` gives the per-ray reference of the same sweep).
        """
        draws = self._draw(rng)
        true_dirs = self.dirs  # (R, 3) where each beam really goes (jittered), LiDAR frame
        if self.config.noise.angle_sigma_deg > 0:
            true_dirs = _unit(self.azimuth + draws.jitter[:, 0], self.elevation + draws.jitter[:, 1])
        hits = self._cast(scene, pose, true_dirs, advance, cast)
        return self._measure(scene, hits, draws)

    def _draw(self, rng: np.random.Generator) -> _Draws:
        """The noise draws, first and for every ray, independent of what is hit."""
        noise, n = self.config.noise, self.num_rays
        jitter = rng.standard_normal((n, 2))
        jitter *= np.deg2rad(noise.angle_sigma_deg)
        range_eps = rng.standard_normal(n)
        range_eps *= noise.range_sigma
        drop_u = rng.random(n)
        inten_eps = rng.standard_normal(n) * noise.intensity_sigma if noise.intensity_sigma > 0 else None
        return _Draws(jitter, range_eps, drop_u, inten_eps)

    def _cast(
        self,
        scene: RaycastScene,
        pose: Callable[[], np.ndarray],
        true_dirs: np.ndarray,
        advance: Callable[[float], object] | None,
        cast: Callable,
    ) -> _Hits:
        """Every ray cast, slice by slice as the world advances (or once, for a snapshot)."""
        cfg, n = self.config, self.num_rays
        slices = cfg.slices if advance is not None else 1
        bounds = self.slice_bounds(slices)
        dist = np.empty(n)
        geom = np.empty(n, dtype=np.int32)
        normal = np.empty((n, 3))
        d_world = np.empty((n, 3))  # (R, 3) true beam directions, world frame
        slice_of = np.empty(n, dtype=np.int64)
        poses = []
        if advance is not None and slices == 1:
            advance(cfg.period)  # snapshot at the reference time (end of the sweep)
        n_cast = len(bounds) - 1 if slices > 1 else 1
        # the split caster casts a distorted sweep after its slices: the static geoms, which do not move, for all
        # slices at once, and the moving geoms with the frames recorded at each slice's instant (the same answer as
        # casting each slice whole as the world advances)
        split = isinstance(cast, SplitCaster) and n_cast > 1 and cast.batches_slices
        frames = []
        for k in range(n_cast):
            T = np.asarray(pose(), dtype=np.float64)
            poses.append(T)
            a, b = bounds[k], bounds[k + 1]
            np.matmul(true_dirs[a:b], T[:3, :3].T, out=d_world[a:b])
            if split:
                frames.append(cast.frames(scene))
            else:
                dist[a:b], geom[a:b], normal[a:b] = cast(scene, T[:3, 3], d_world[a:b], cfg.max_range)
            slice_of[a:b] = k
            if slices > 1 and k < n_cast - 1:
                advance(cfg.period / slices)
        if split:
            origins = np.stack([T[:3, 3] for T in poses])
            cells = cast.cells(d_world)
            ai, ei = cells[5], cells[4]
            dist, geom, normal = cast.cast_static(origins, bounds[: n_cast + 1], d_world, cfg.max_range, ai, ei)
            answers = cast.cast_moving_slices(origins, bounds[: n_cast + 1], d_world, cfg.max_range, frames, ai, ei)
            cast.merge(dist, geom, normal, answers)
        return _Hits(dist, geom, normal, d_world, slice_of, poses)

    def _measure(self, scene: RaycastScene, hits: _Hits, draws: _Draws) -> LidarSweep:
        """The measurement model on the rays that hit something in range: range noise, dropout, intensity, points
        along the nominal directions (deskewed if configured)."""
        cfg, noise = self.config, self.config.noise
        dist, geom, normal, d_world, poses = hits.dist, hits.geom, hits.normal, hits.d_world, hits.poses
        ref = poses[-1]
        # in place, the same operations in the same order as the plain expressions, so that the bytes stay pinned by
        # tests/sensors/test_sweep_bytes.py
        hit = np.flatnonzero((geom >= 0) & (dist >= cfg.min_range))  # (H,)
        d_hit, g_hit = dist[hit], geom[hit]
        r_meas = d_hit + draws.range_eps[hit]
        cos_inc = np.einsum("ni,ni->n", np.take(d_world, hit, axis=0), np.take(normal, hit, axis=0))
        np.abs(cos_inc, out=cos_inc)  # beam vs surface normal, world frame
        refl_cos = scene.geom_reflectivity[g_hit] * cos_inc  # (H,) reflectivity times cos(incidence)
        falloff = np.maximum(d_hit, 1e-3)
        np.divide(noise.reference_range, falloff, out=falloff)
        falloff *= falloff
        signal = refl_cos * falloff
        if noise.weak_signal > 0:
            signal /= noise.weak_signal
            np.negative(signal, out=signal)
            p_drop = np.exp(signal, out=signal)  # (H,) probability of losing each return
            p_drop *= 1.0 - noise.drop_rate
            p_drop += noise.drop_rate
        else:
            p_drop = noise.drop_rate
        keep = (draws.drop_u[hit] >= p_drop) & (r_meas > 0)
        idx = hit[keep]  # (N,) kept rays, in firing order

        local = np.take(self.dirs, idx, axis=0)
        local *= r_meas[keep][:, None]  # (N, 3) reported: nominal direction times measured range
        if cfg.deskew and len(poses) > 1:
            P = np.stack(poses)[hits.slice_of[idx]]  # (N, 4, 4) LiDAR pose at each point's firing slice
            world = np.einsum("nij,nj->ni", P[:, :3, :3], local) + P[:, :3, 3]
            local = (world - ref[:3, 3]) @ ref[:3, :3]
        intensity = refl_cos[keep] * np.exp(-noise.attenuation * d_hit[keep])
        if noise.intensity_sigma > 0:
            intensity = intensity + draws.inten_eps[idx]
        points = np.empty((len(idx), 5), dtype=np.float32)
        points[:, :3] = local
        points[:, 3] = np.clip(intensity, 0.0, 1.0)
        points[:, 4] = self.fire_time[idx] - cfg.period
        g = geom[idx]
        return LidarSweep(
            points=points,
            geom_ids=g.astype(np.int32),
            agent_ids=scene.geom_agent_ids[g],
            rings=self.ring[idx].copy(),
            ref_pose=ref,
            num_rays=self.num_rays,
        )
