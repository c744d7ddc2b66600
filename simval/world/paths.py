"""Paths for cyclists and cars: smoothed polylines with arc-length lookup, a curve speed limit and car-following.

Waypoints from the scenario get extra points ``corner`` metres before and after every corner, are then rounded with
Chaikin's corner cutting (which leaves straight runs straight) and resampled every 0.25 m, so headings turn smoothly
through corners of a few metres' radius. Each follower keeps an arc position ``s`` and a speed; its target speed is
the lowest of its cruise speed, the curve limit ``sqrt(a_lat / curvature)`` over the stopping distance ahead, and the
speed from which it can still stop before anything in its corridor ahead (pedestrians, other vehicles, the robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DrivingConfig:
    accel: float  # m/s^2, comfortable acceleration
    decel: float  # m/s^2, braking
    lateral_accel: float  # m/s^2, sets the curve speed limit
    min_gap: float  # m, standstill gap to what is ahead (front bumper to its centre minus its radius)
    corridor_margin: float  # m, added to the half width when looking for what is ahead
    look_ahead: float  # m, farthest distance checked for things to yield to


def stack_configs(configs: list[DrivingConfig]) -> DrivingConfig:
    """One config whose fields are (K,) arrays, one entry per follower (the functions here broadcast over them)."""
    names = DrivingConfig.__dataclass_fields__
    return DrivingConfig(**{n: np.array([getattr(c, n) for c in configs], dtype=np.float64) for n in names})


CYCLIST_DRIVING = DrivingConfig(
    accel=1.0, decel=2.5, lateral_accel=1.5, min_gap=1.5, corridor_margin=0.6, look_ahead=15.0
)
CAR_DRIVING = DrivingConfig(accel=1.5, decel=3.5, lateral_accel=2.0, min_gap=2.5, corridor_margin=0.7, look_ahead=25.0)


_CURVE_PROBES = np.linspace(0.0, 1.0, 9)  # fractions of the look-ahead distance where the curvature is sampled


class Path:
    """A smoothed, resampled polyline with arc-length parametrisation."""

    def __init__(self, waypoints, loop: bool, spacing: float = 0.25, smoothing: int = 3, corner: float = 3.0):
        pts = _corner_points(np.asarray(waypoints, dtype=np.float64), loop, corner)
        for _ in range(smoothing):
            pts = _chaikin(pts, loop)
        if loop:
            pts = np.concatenate([pts, pts[:1]])
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(s[-1])  # m
        self.loop = loop
        n = max(int(np.ceil(self.length / spacing)), 2)
        self.s = np.linspace(0.0, self.length, n + 1)  # (P,)
        self.xy = np.stack([np.interp(self.s, s, pts[:, 0]), np.interp(self.s, s, pts[:, 1])], axis=1)  # (P, 2)
        d = np.gradient(self.xy, axis=0)
        if loop:  # central differences across the seam
            d[0] = d[-1] = self.xy[1] - self.xy[-2]
        self.heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))  # (P,) unwrapped, so it interpolates
        dh = np.diff(self.heading)
        curvature = np.abs(np.concatenate([dh, dh[-1:]])) / (self.length / n)
        self.curvature = np.maximum(curvature, 1e-6)  # (P,) 1/m

    def wrap(self, s: np.ndarray) -> np.ndarray:
        return np.mod(s, self.length) if self.loop else np.clip(s, 0.0, self.length)

    def pose(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K,) arc positions -> (K, 2) positions and (K,) headings."""
        s = self.wrap(s)
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        heading = np.interp(s, self.s, self.heading)
        return np.stack([x, y], axis=1), (heading + np.pi) % (2 * np.pi) - np.pi

    def curve_speed(self, s: np.ndarray, distance: np.ndarray, lateral_accel) -> np.ndarray:
        """Lowest curve speed limit over [s, s + distance] (9 samples); lateral_accel a float or (K,). (K,)."""
        probes = s[:, None] + distance[:, None] * _CURVE_PROBES[None, :]  # (K, 9)
        kappa = np.interp(self.wrap(probes), self.s, self.curvature)
        return np.sqrt(np.reshape(lateral_accel, (-1, 1)) / kappa).min(axis=1)

    def remaining(self, s: np.ndarray) -> np.ndarray:
        """Distance to the end of an open path (infinite on loops). (K,)."""
        return np.full(s.shape, np.inf) if self.loop else self.length - s


class PathSet:
    """Several paths concatenated, so that the poses of all followers come from one interpolation per coordinate."""

    GAP = 1.0  # m between consecutive paths on the common arc axis

    def __init__(self, paths: list[Path]):
        self.paths = paths
        self.offset = np.zeros(len(paths))  # (P,) start of each path on the common axis
        s, x, y, h = [], [], [], []
        start = 0.0
        for i, p in enumerate(paths):
            self.offset[i] = start
            s.append(p.s + start)
            x.append(p.xy[:, 0])
            y.append(p.xy[:, 1])
            h.append(p.heading)
            start += p.length + self.GAP
        cat = (lambda a: np.concatenate(a)) if paths else (lambda a: np.zeros(0))
        self.s, self.x, self.y, self.h = cat(s), cat(x), cat(y), cat(h)
        self.length = np.array([p.length for p in paths])
        self.loop = np.array([p.loop for p in paths], dtype=bool)

    def wrap(self, path_index: np.ndarray, s: np.ndarray) -> np.ndarray:
        length = self.length[path_index]
        return np.where(self.loop[path_index], np.mod(s, length), np.clip(s, 0.0, length))

    def pose(self, path_index: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K,) path indices and wrapped arc positions -> (K, 2) positions and (K,) headings in (-pi, pi]."""
        g = self.offset[path_index] + s
        xy = np.stack([np.interp(g, self.s, self.x), np.interp(g, self.s, self.y)], axis=1)
        heading = np.interp(g, self.s, self.h)
        return xy, np.pi - np.mod(np.pi - heading, 2 * np.pi)


def _corner_points(pts: np.ndarray, loop: bool, corner: float) -> np.ndarray:
    """Insert points ``corner`` m (at most 40 % of the segment) on both sides of every corner, so that corner
    cutting only rounds the corners."""
    n = len(pts)
    out = []
    for i in range(n):
        if not loop and i in (0, n - 1):
            out.append(pts[i])
            continue
        prev, nxt = pts[i - 1], pts[(i + 1) % n]
        for other in (prev, None, nxt):
            if other is None:
                out.append(pts[i])
                continue
            seg = other - pts[i]
            length = float(np.hypot(*seg))
            out.append(pts[i] + seg / length * min(corner, 0.4 * length))
    out = np.array(out)
    keep = np.concatenate([[True], np.hypot(*np.diff(out, axis=0).T) > 1e-9])  # drop duplicates
    return out[keep]


def _chaikin(pts: np.ndarray, loop: bool) -> np.ndarray:
    nxt = np.roll(pts, -1, axis=0)
    q = 0.75 * pts + 0.25 * nxt
    r = 0.25 * pts + 0.75 * nxt
    out = np.stack([q, r], axis=1).reshape(-1, 2)
    if loop:
        return out
    return np.concatenate([pts[:1], out[:-2], pts[-1:]])  # keep the end points of an open path


_PRUNE_MIN_PAIRS = 2048  # fewer (K x A) pairs than this are evaluated densely (same result)
_PRUNE_SLACK = 1.0  # m added to the candidate radius of ``yield_speed`` (rounding safety; any value >= 0 is exact)


def yield_speed(
    cfg: DrivingConfig,  # fields are floats or (K,) arrays (stack_configs)
    pos: np.ndarray,  # (K, 2) followers
    heading: np.ndarray,  # (K,)
    half_length: np.ndarray,  # (K,) m
    half_width: np.ndarray,  # (K,) m
    others_pos: np.ndarray,  # (A, 2) everything to yield to (followers included: the diagonal is ignored)
    others_radius: np.ndarray,  # (A,) m
    self_index: np.ndarray,  # (K,) index of each follower among the others, or -1
    vel: np.ndarray | None = None,  # (K, 2) m/s, followers' velocities (for crossing conflicts)
    others_vel: np.ndarray | None = None,  # (A, 2) m/s
    horizon: float = 3.0,  # s, how far ahead crossing conflicts are predicted
) -> np.ndarray:
    """Largest speed from which each follower still stops ``min_gap`` before the nearest thing ahead. (K,).

    "Ahead" is what is in the follower's corridor now, and (with velocities) what will cross it: a pair whose
    constant-velocity closest approach within ``horizon`` is nearer than the corridor half width, at a point in
    front of the follower. Two followers that see each other ahead (at a crossing) would both stop forever; the one
    with the lower index keeps going and the other waits.

    Same result as ``yield_speed_reference`` (exactly: the same elementwise operations on fewer pairs, and a minimum),
    evaluated (``yield_speed_pruned``, from ``_PRUNE_MIN_PAIRS`` pairs on) only on the pairs that can be ahead.
    ``fwd`` and ``lat`` are computed for every pair, as in the reference; a pair in the corridor now has ``0 < fwd <
    look_ahead + half_length + r`` and ``lat < corridor <= corridor_max`` (with the largest radius of the others). A
    crossing conflict needs ``fwd > -half_length`` and a miss distance below ``corridor``, and the miss is at least
    ``|d| - horizon |v_j - v_i| >= |d| - horizon (|v_i| + |v_j|)``: the candidates are within that distance with the
    largest speed of the others, and the crossing test runs on those within it with each pair's own speeds. All
    other pairs are never ahead and leave the minimum unchanged.
    """
    args = (cfg, pos, heading, half_length, half_width, others_pos, others_radius, self_index, vel, others_vel, horizon)
    if len(pos) * len(others_pos) < _PRUNE_MIN_PAIRS:  # small scenes: the dense evaluation is cheaper
        return yield_speed_reference(*args)
    return yield_speed_pruned(*args)


def yield_speed_pruned(
    cfg,
    pos,
    heading,
    half_length,
    half_width,
    others_pos,
    others_radius,
    self_index,
    vel=None,
    others_vel=None,
    horizon=3.0,
) -> np.ndarray:
    """``yield_speed`` on the candidate pairs only (arguments as there; see its docstring for the bounds). (K,)."""
    k, a = len(pos), len(others_pos)
    if k == 0 or a == 0:
        return yield_speed_reference(
            cfg, pos, heading, half_length, half_width, others_pos, others_radius, self_index, vel, others_vel, horizon
        )
    margin = np.broadcast_to(np.asarray(cfg.corridor_margin, dtype=np.float64), (k,))
    look_ahead = np.broadcast_to(np.asarray(cfg.look_ahead, dtype=np.float64), (k,))
    r_max = float(others_radius.max())
    corridor_max = half_width + r_max + margin  # (K,) m
    dx = others_pos[None, :, 0] - pos[:, 0, None]  # (K, A)
    dy = others_pos[None, :, 1] - pos[:, 1, None]
    cos_h, sin_h = np.cos(heading)[:, None], np.sin(heading)[:, None]  # (K, 1)
    fwd = dx * cos_h + dy * sin_h  # (K, A), the same values as the reference's
    lat = np.abs(dy * cos_h - dx * sin_h)
    # in the corridor now: corridor <= corridor_max (r <= r_max) and gap < look_ahead needs fwd < look_ahead + hl + r
    near = (fwd > 0) & (lat < corridor_max[:, None])
    near &= fwd < (look_ahead + half_length + r_max + _PRUNE_SLACK)[:, None]
    crossing = vel is not None and others_vel is not None
    if crossing:  # a conflict needs fwd > -hl and a distance within the crossing reach
        speed = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2)  # (K,)
        others_speed = np.sqrt(others_vel[:, 0] ** 2 + others_vel[:, 1] ** 2)  # (A,)
        cross = corridor_max + horizon * (speed + others_speed.max()) + _PRUNE_SLACK  # (K,) m, pairs that can conflict
        d2 = dx * dx
        d2 += dy * dy
        near |= (fwd > -half_length[:, None]) & (d2 < (cross * cross)[:, None])
    flat = np.flatnonzero(near)  # (P,) candidate pairs, row-major (2-d nonzero is several times slower)
    i, j = np.divmod(flat, a)
    dx, dy, c, s = dx.ravel()[flat], dy.ravel()[flat], cos_h[i, 0], sin_h[i, 0]
    hl, r = half_length[i], others_radius[j]
    fwd, lat = fwd.ravel()[flat], lat.ravel()[flat]
    gap = fwd - hl - r
    corridor = half_width[i] + r + margin[i]  # (P,) m
    ahead = (fwd > 0) & (gap < look_ahead[i]) & (lat < corridor)
    ahead_full = np.zeros(k * a, dtype=bool)  # (K A,)
    gap_full = np.full(k * a, np.inf)
    ahead_full[flat], gap_full[flat] = ahead, gap
    if crossing:  # crossing conflicts: closest approach at constant velocity, for the pairs within ``cross``
        cross = corridor_max[i] + horizon * (speed[i] + others_speed[j]) + _PRUNE_SLACK  # (P,) m, with each speed
        q = np.flatnonzero((d2.ravel()[flat] < cross * cross) & (fwd > -hl))  # (Q,) among the candidates
        i, j, dx, dy, c, s, hl, r = i[q], j[q], dx[q], dy[q], c[q], s[q], hl[q], r[q]
        fwd, gap, corridor, ahead = fwd[q], gap[q], corridor[q], ahead[q]
        ovx, ovy = others_vel[j, 0], others_vel[j, 1]
        wx = ovx - vel[i, 0]
        wy = ovy - vel[i, 1]
        tca = np.clip(-(dx * wx + dy * wy) / np.maximum(wx * wx + wy * wy, 1e-9), 0.0, horizon)
        mx, my = dx + wx * tca, dy + wy * tca
        miss = np.sqrt(mx * mx + my * my)
        fwd_then = (dx + ovx * tca) * c + (dy + ovy * tca) * s
        gap_then = fwd_then - hl - r
        conflict = (miss < corridor) & (tca > 0) & (gap_then > -hl)
        conflict &= fwd > -hl
        gap_full[flat[q]] = np.where(conflict & ~ahead, np.maximum(gap_then, 0.0), gap)
        ahead_full[flat[q]] = ahead | conflict
    ahead_full, gap_full = ahead_full.reshape(k, a), gap_full.reshape(k, a)
    return _resolve_ahead(cfg, ahead_full, gap_full, self_index)


def _resolve_ahead(cfg, ahead: np.ndarray, gap: np.ndarray, self_index: np.ndarray) -> np.ndarray:
    """(K, A) ahead mask and gaps -> (K,) stopping speeds, without oneself and with crossings resolved by index."""
    valid = np.flatnonzero(self_index >= 0)
    cols = self_index[valid]
    ahead[valid, cols] = False  # not oneself
    # two followers that see each other ahead: the lower index keeps going (ignores the other)
    sub = ahead[valid[:, None], cols[None, :]]  # (Kv, Kv): follower a sees follower b ahead
    ignore = np.triu(sub & sub.T, 1)
    if ignore.any():
        a, b = np.nonzero(ignore)
        ahead[valid[a], cols[b]] = False
    gap = np.where(ahead, gap, np.inf).min(axis=1, initial=np.inf)  # (inf with nothing to yield to)
    return np.sqrt(2.0 * cfg.decel * np.maximum(gap - cfg.min_gap, 0.0))


def yield_speed_reference(
    cfg: DrivingConfig,  # fields are floats or (K,) arrays (stack_configs)
    pos: np.ndarray,  # (K, 2) followers
    heading: np.ndarray,  # (K,)
    half_length: np.ndarray,  # (K,) m
    half_width: np.ndarray,  # (K,) m
    others_pos: np.ndarray,  # (A, 2) everything to yield to (followers included: the diagonal is ignored)
    others_radius: np.ndarray,  # (A,) m
    self_index: np.ndarray,  # (K,) index of each follower among the others, or -1
    vel: np.ndarray | None = None,  # (K, 2) m/s, followers' velocities (for crossing conflicts)
    others_vel: np.ndarray | None = None,  # (A, 2) m/s
    horizon: float = 3.0,  # s, how far ahead crossing conflicts are predicted
) -> np.ndarray:
    """Readable reference of ``yield_speed``: every follower against everything, as dense (K, A) arrays. (K,).

    Largest speed from which each follower still stops ``min_gap`` before the nearest thing ahead.

    "Ahead" is what is in the follower's corridor now, and (with velocities) what will cross it: a pair whose
    constant-velocity closest approach within ``horizon`` is nearer than the corridor half width, at a point in
    front of the follower. Two followers that see each other ahead (at a crossing) would both stop forever; the one
    with the lower index keeps going and the other waits.
    """
    dx = others_pos[None, :, 0] - pos[:, 0, None]  # (K, A)
    dy = others_pos[None, :, 1] - pos[:, 1, None]
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    fwd = dx * c + dy * s
    lat = np.abs(dy * c - dx * s)
    gap = fwd - half_length[:, None] - others_radius[None, :]
    margin, look_ahead = np.asarray(cfg.corridor_margin), np.asarray(cfg.look_ahead)
    corridor = half_width[:, None] + others_radius[None, :] + margin.reshape(-1, 1)  # (K, A) m
    ahead = (fwd > 0) & (gap < look_ahead.reshape(-1, 1)) & (lat < corridor)
    if vel is not None and others_vel is not None:  # crossing conflicts: closest approach at constant velocity
        wx = others_vel[None, :, 0] - vel[:, 0, None]
        wy = others_vel[None, :, 1] - vel[:, 1, None]
        tca = np.clip(-(dx * wx + dy * wy) / np.maximum(wx * wx + wy * wy, 1e-9), 0.0, horizon)
        mx, my = dx + wx * tca, dy + wy * tca
        miss = np.sqrt(mx * mx + my * my)  # (np.hypot is several times slower)
        # where the other will be, along the follower's heading, at the closest approach
        fwd_then = (dx + others_vel[None, :, 0] * tca) * c + (dy + others_vel[None, :, 1] * tca) * s
        gap_then = fwd_then - half_length[:, None] - others_radius[None, :]
        conflict = (miss < corridor) & (tca > 0) & (gap_then > -half_length[:, None])
        conflict &= fwd > -half_length[:, None]  # not for things already behind the follower
        gap = np.where(conflict & ~ahead, np.maximum(gap_then, 0.0), gap)
        ahead |= conflict
    return _resolve_ahead(cfg, ahead, gap, self_index)
