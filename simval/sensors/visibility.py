"""Visibility ground truth: LiDAR points per agent (exact, from hit ids), the LiDAR-visible fraction (the rays that
would hit the agent alone, cast against its geoms only, and those of them that return from it), camera visibility
fraction and the extent of the visible pixels (segmentation renders) and an occlusion level.

Camera visibility of an agent = its pixels in the full scene / its pixels when nothing else is drawn.
The unoccluded counts come from renders in which only a group of agents is drawn; agents whose screen rectangles
(projected bounding boxes of their geoms) do not overlap share one render, so a crowd needs a few renders, not one
per agent, and each count stays exact.

Two ways to get the visible counts: ``camera_visibility_reference`` renders the full scene's segmentation again;
``camera_visibility`` (the default) reuses the depth buffer of the RGB render (``Camera.render_rgb`` keeps it) and
counts, in each isolation render, the agent's pixels whose depth equals the scene's there: the agent is the front
surface of those pixels. That saves the full segmentation render, which costs about as much as the RGB one. The two
agree exactly on the unoccluded counts (the same renders) and on the visible counts except where another surface has
bit-for-bit the same depth as the agent at a pixel (coplanar contact, or depths closer than the 24-bit depth buffer
resolves): the test allows 0.5% of an agent's pixels; on 80 generated frames of six suites they were all equal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from simval.sensors.camera import Camera, camera_pose_optical, geom_pixel_extents
from simval.sensors.lidar import Lidar
from simval.sensors.raycast import SplitCaster, _Frames


@dataclass(frozen=True)
class VisibilityConfig:
    full: float = 0.8  # visible fraction at or above which an agent is unoccluded (level 0)
    partial: float = 0.4  # visible fraction at or above which it is partly occluded (level 1); below: level 2

    def __post_init__(self) -> None:
        if not 0.0 < self.partial <= self.full <= 1.0:
            raise ValueError(f"VisibilityConfig: need 0 < partial <= full <= 1, got {self.partial}, {self.full}")


def lidar_point_counts(point_agent_ids: np.ndarray, track_ids: np.ndarray) -> np.ndarray:
    """(P,) agent id of every LiDAR point, (N,) track ids -> (N,) int64 number of points on each agent."""
    track_ids = np.asarray(track_ids, dtype=np.int64)
    ids, counts = np.unique(np.asarray(point_agent_ids, dtype=np.int64), return_counts=True)
    lut = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    return np.array([lut.get(int(t), 0) for t in track_ids], dtype=np.int64)


def track_sums(geom_values: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray) -> np.ndarray:
    """(ngeom,) per-geom counts -> (N,) int64 sums over the geoms of each track id."""
    track_ids = np.asarray(track_ids, dtype=np.int64)
    out = np.zeros(len(track_ids), dtype=np.int64)
    if len(track_ids) == 0:
        return out
    order = np.argsort(track_ids, kind="stable")
    sorted_ids = track_ids[order]
    k = np.minimum(np.searchsorted(sorted_ids, geom_agent_ids), len(track_ids) - 1)
    valid = sorted_ids[k] == geom_agent_ids
    np.add.at(out, order[k[valid]], np.asarray(geom_values, dtype=np.int64)[valid])
    return out


def track_extents(geom_extents: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray) -> np.ndarray:
    """(ngeom, 4) per-geom pixel extents (NaN: none) -> (N, 4) the extent of each track id's geoms together."""
    track_ids = np.asarray(track_ids, dtype=np.int64)
    geom_agent_ids = np.asarray(geom_agent_ids, dtype=np.int64)
    out = np.full((len(track_ids), 4), np.nan)
    for i, tid in enumerate(track_ids):
        ext = geom_extents[(geom_agent_ids == tid) & ~np.isnan(geom_extents[:, 0])]
        if len(ext):
            out[i] = np.r_[ext[:, :2].min(axis=0), ext[:, 2:].max(axis=0)]
    return out


class CameraVisibility(NamedTuple):
    """Camera visibility truth of N agents."""

    visible: np.ndarray  # (N,) int64 pixels of the agent in the full scene
    unoccluded: np.ndarray  # (N,) int64 pixels of the agent drawn alone (0: off-screen)
    fraction: np.ndarray  # (N,) visible / unoccluded in [0, 1], 0 when off-screen
    boxes: np.ndarray  # (N, 4) [u0, v0, u1, v1] tight extent of the visible pixels (Truth.bbox2d); NaN: none


_SIGNS = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0], indexing="ij")).reshape(3, -1).T  # (8, 3)


class AgentGeoms(NamedTuple):
    """The geoms of each agent, and of those that have any, concatenated agent by agent."""

    per_agent: list[np.ndarray]  # per track id, its geom ids
    agents: np.ndarray  # (A,) indices of the agents with geoms
    flat: np.ndarray  # (G,) their geom ids, agent after agent
    count: np.ndarray  # (A,) geoms of each
    starts: np.ndarray  # (A,) where each agent's geoms start in ``flat``


def agent_geoms(geom_agent_ids: np.ndarray, track_ids: np.ndarray) -> AgentGeoms:
    """Each agent's geoms (``geom_agent_ids`` (ngeom,): the agent id of each geom, -1 none) and those of the agents
    with geoms concatenated, for work on every agent at once."""
    per_agent = [np.flatnonzero(np.asarray(geom_agent_ids) == t) for t in np.asarray(track_ids)]
    agents = np.array([j for j, g in enumerate(per_agent) if len(g)], dtype=np.int64)
    flat = np.concatenate([per_agent[j] for j in agents]) if len(agents) else np.zeros(0, dtype=np.int64)
    count = np.array([len(per_agent[j]) for j in agents], dtype=np.int64)
    return AgentGeoms(per_agent, agents, flat, count, np.r_[0, np.cumsum(count)[:-1]].astype(np.int64))


def screen_rects(
    camera: Camera, data: mujoco.MjData, mount_pose: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray
) -> np.ndarray:
    """(N, 4) [u0, v0, u1, v1] conservative pixel rectangle of each agent (the corners of its geoms' bounding boxes),
    clipped to the image; rows of agents entirely behind the camera or off the image are all -1. Every agent's geoms
    at once (``screen_rects_reference`` is the loop over agents)."""
    intr = camera.config.intrinsics
    track_ids = np.asarray(track_ids)
    rects = np.full((len(track_ids), 4), -1.0)
    ag = agent_geoms(geom_agent_ids, track_ids)
    agents, flat = ag.agents, ag.flat
    if not len(agents):
        return rects
    starts = ag.starts * 8  # 8 corners per geom
    opt = np.linalg.inv(camera_pose_optical(mount_pose))  # optical-from-world
    aabb = camera.model.geom_aabb[flat]  # (G, 6) centre and half sizes in the geom frame
    local = aabb[:, None, :3] + aabb[:, None, 3:] * _SIGNS[None]  # (G, 8, 3)
    world = np.einsum("gij,gkj->gki", data.geom_xmat[flat].reshape(-1, 3, 3), local) + data.geom_xpos[flat, None]
    pc = world.reshape(-1, 3) @ opt[:3, :3].T + opt[:3, 3]
    z = pc[:, 2]
    ahead = z > 1e-3
    n_ahead = np.add.reduceat(ahead.astype(np.int64), starts)
    n_corners = np.diff(np.r_[starts, len(z)])
    zs = np.where(ahead, z, 1.0)  # corners at or behind the camera plane: their agents are handled below
    u = intr.fx * pc[:, 0] / zs + intr.cx
    v = intr.fy * pc[:, 1] / zs + intr.cy
    u0 = np.maximum(np.minimum.reduceat(u, starts) - 1.0, 0.0)  # 1 px margin: rasterisation
    u1 = np.minimum(np.maximum.reduceat(u, starts) + 1.0, intr.width - 1.0)
    v0 = np.maximum(np.minimum.reduceat(v, starts) - 1.0, 0.0)
    v1 = np.minimum(np.maximum.reduceat(v, starts) + 1.0, intr.height - 1.0)
    box = np.c_[u0, v0, u1, v1]
    straddle = (n_ahead > 0) & (n_ahead < n_corners)  # across the camera plane: anywhere on screen
    box[straddle] = (0.0, 0.0, intr.width - 1.0, intr.height - 1.0)
    on = (n_ahead > 0) & (straddle | ((u0 <= u1) & (v0 <= v1)))
    rects[agents[on]] = box[on]
    return rects


def screen_rects_reference(
    camera: Camera, data: mujoco.MjData, mount_pose: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray
) -> np.ndarray:
    """``screen_rects`` agent by agent (the reference)."""
    intr = camera.config.intrinsics
    m = camera.model
    opt = np.linalg.inv(camera_pose_optical(mount_pose))  # optical-from-world
    rects = np.full((len(track_ids), 4), -1.0)
    for i, tid in enumerate(np.asarray(track_ids)):
        geoms = np.nonzero(geom_agent_ids == tid)[0]
        if len(geoms) == 0:
            continue
        aabb = m.geom_aabb[geoms]  # (G, 6) centre and half sizes in the geom frame
        local = aabb[:, None, :3] + aabb[:, None, 3:] * _SIGNS[None]  # (G, 8, 3)
        world = np.einsum("gij,gkj->gki", data.geom_xmat[geoms].reshape(-1, 3, 3), local) + data.geom_xpos[geoms, None]
        pc = world.reshape(-1, 3) @ opt[:3, :3].T + opt[:3, 3]
        z = pc[:, 2]
        if np.all(z <= 1e-3):
            continue
        if np.any(z <= 1e-3):  # straddles the camera plane: anywhere on screen
            u0, v0, u1, v1 = 0.0, 0.0, intr.width - 1.0, intr.height - 1.0
        else:
            u = intr.fx * pc[:, 0] / z + intr.cx
            v = intr.fy * pc[:, 1] / z + intr.cy
            u0, u1 = max(u.min() - 1.0, 0.0), min(u.max() + 1.0, intr.width - 1.0)  # 1 px margin: rasterisation
            v0, v1 = max(v.min() - 1.0, 0.0), min(v.max() + 1.0, intr.height - 1.0)
            if u0 > u1 or v0 > v1:
                continue
        rects[i] = (u0, v0, u1, v1)
    return rects


def group_disjoint(rects: np.ndarray) -> list[list[int]]:
    """Greedy grouping of on-screen rectangles (rows not -1) so that no two in a group overlap; largest first."""
    on = [i for i in range(len(rects)) if rects[i, 0] >= 0]
    area = [(rects[i, 2] - rects[i, 0]) * (rects[i, 3] - rects[i, 1]) for i in on]
    groups: list[list[int]] = []
    for i in [on[j] for j in np.argsort(area, kind="stable")[::-1]]:
        a = rects[i]
        for grp in groups:
            if all(a[2] < rects[j, 0] or rects[j, 2] < a[0] or a[3] < rects[j, 1] or rects[j, 3] < a[1] for j in grp):
                grp.append(i)
                break
        else:
            groups.append([i])
    return groups


def camera_visibility(
    camera: Camera,
    data: mujoco.MjData,
    mount_pose: np.ndarray,
    geom_agent_ids: np.ndarray,
    track_ids: np.ndarray,
    scene_depth: np.ndarray | None = None,
) -> CameraVisibility:
    """Per agent: visible and unoccluded pixels, the visible fraction and the visible pixels' extent.

    ``scene_depth``: the depth buffer of the full scene from ``mount_pose`` (``camera.scene_depth`` right after
    ``camera.render_rgb(data, mount_pose)``); None renders it (``Camera.render_scene_depth``). One isolation render
    per group of non-overlapping agents, each counting its agents' pixels and those where they are in front of the
    scene.
    """
    if camera.config.msaa_samples:  # multisampled depth and ID colours blend at edges: only the reference is exact
        return camera_visibility_reference(camera, data, mount_pose, geom_agent_ids, track_ids)
    geom_agent_ids = np.asarray(geom_agent_ids, dtype=np.int64)
    track_ids = np.asarray(track_ids, dtype=np.int64)
    if scene_depth is None:
        scene_depth = camera.render_scene_depth(data, mount_pose)
    else:
        camera.update(data, mount_pose)
    visible = np.zeros(len(track_ids), dtype=np.int64)
    unoccluded = np.zeros(len(track_ids), dtype=np.int64)
    boxes = np.full((len(track_ids), 4), np.nan)
    rects = screen_rects(camera, data, mount_pose, geom_agent_ids, track_ids)
    geoms = agent_geoms(geom_agent_ids, track_ids).per_agent
    for grp in group_disjoint(rects):
        keep = np.isin(geom_agent_ids, track_ids[grp])
        own = [geoms[j] for j in grp]  # each agent's pixels lie in its rect
        drawn, in_front, extents = camera.geom_pixel_counts_in_front(keep, scene_depth, rects[grp], own)
        unoccluded[grp] = track_sums(drawn, geom_agent_ids, track_ids[grp])
        visible[grp] = track_sums(in_front, geom_agent_ids, track_ids[grp])
        boxes[grp] = track_extents(extents, geom_agent_ids, track_ids[grp])
    frac = np.where(unoccluded > 0, visible / np.maximum(unoccluded, 1), 0.0)
    return CameraVisibility(visible, unoccluded, np.clip(frac, 0.0, 1.0), boxes)


def camera_visibility_reference(
    camera: Camera, data: mujoco.MjData, mount_pose: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray
) -> CameraVisibility:
    """``camera_visibility`` from a segmentation render of the full scene plus one isolation render per group."""
    geom_agent_ids = np.asarray(geom_agent_ids, dtype=np.int64)
    track_ids = np.asarray(track_ids, dtype=np.int64)
    camera.update(data, mount_pose)
    scene_ids = camera.render_geom_ids()
    ngeom = camera.model.ngeom
    visible = track_sums(np.bincount(scene_ids[scene_ids >= 0], minlength=ngeom), geom_agent_ids, track_ids)
    boxes = track_extents(geom_pixel_extents(scene_ids, ngeom), geom_agent_ids, track_ids)
    unoccluded = np.zeros(len(track_ids), dtype=np.int64)
    for grp in group_disjoint(screen_rects(camera, data, mount_pose, geom_agent_ids, track_ids)):
        keep = np.isin(geom_agent_ids, track_ids[grp])
        unoccluded[grp] = track_sums(camera.geom_pixel_counts(keep), geom_agent_ids, track_ids[grp])
    frac = np.where(unoccluded > 0, visible / np.maximum(unoccluded, 1), 0.0)
    return CameraVisibility(visible, unoccluded, np.clip(frac, 0.0, 1.0), boxes)


def occlusion_levels(
    fraction: np.ndarray, in_view: np.ndarray, num_points: np.ndarray, config: VisibilityConfig | None = None
) -> np.ndarray:
    """(N,) int64 occlusion level 0 (visible) .. 2 (mostly hidden).

    In the camera's view the level follows the visible fraction. Outside it only the LiDAR can tell: 0 with at least
    one point on the agent, 2 without.
    """
    cfg = config or VisibilityConfig()
    fraction = np.asarray(fraction, dtype=np.float64)
    cam_level = np.where(fraction >= cfg.full, 0, np.where(fraction >= cfg.partial, 1, 2))
    lidar_level = np.where(np.asarray(num_points) > 0, 0, 2)
    return np.where(np.asarray(in_view, dtype=bool), cam_level, lidar_level).astype(np.int64)


# ---------------------------------------------------------------------------------------------------------------------
# LiDAR visibility: rays that would hit the agent alone, and those of them that return from it


@dataclass
class SweepSlices:
    """What a sweep's casting instants were: per cast slice (in order) the LiDAR pose and the geoms' frames."""

    poses: list[np.ndarray]  # per slice, (4, 4) world-from-LiDAR
    frames: list[_Frames]  # per slice, the geoms' world frames (``SplitCaster.frames``)


def slice_bounds_of(lidar: Lidar, num_slices: int) -> np.ndarray:
    """(K + 1,) ray index bounds of the K cast slices of a sweep (``Lidar._cast``: K = 1 for a snapshot, else
    ``config.slices`` + 1)."""
    if num_slices == 1:
        return np.array([0, lidar.num_rays])
    bounds = lidar.slice_bounds(num_slices - 1)
    if len(bounds) - 1 != num_slices:
        raise ValueError(f"lidar visibility: {num_slices} recorded slices do not match the sweep's {len(bounds) - 1}")
    return bounds


def point_rays(lidar: Lidar, rings: np.ndarray, t_offset: np.ndarray) -> np.ndarray:
    """(P,) ray index (firing order, as ``Lidar.dirs``) of each point, from its ring and its ``t_offset``.

    Ray (i, c) fires at ``i * T_az + t_c``; ``t_offset`` (float32) is that time minus the period, exact to well under
    ``T_az`` / 2, so the azimuth index rounds back exactly."""
    cfg = lidar.config
    n_az, n_ch = cfg.num_azimuths, cfg.pattern.num_channels
    t_az = cfg.period / n_az
    t_ch = np.asarray(cfg.pattern.channel_times_us, dtype=np.float64) * 1e-6  # (C,)
    lut = np.empty(lidar.num_rays, dtype=np.int64)  # (A * C) grid cell -> firing-order index
    az = np.rint((lidar.fire_time - t_ch[lidar.ring]) / t_az).astype(np.int64)
    lut[az * n_ch + lidar.ring] = np.arange(lidar.num_rays)
    rings = np.asarray(rings, dtype=np.int64)
    i = np.rint((np.asarray(t_offset, dtype=np.float64) + cfg.period - t_ch[rings]) / t_az).astype(np.int64)
    if len(i) and (i.min() < 0 or i.max() >= n_az):
        raise ValueError("point_rays: a point's t_offset lies outside the sweep")
    return lut[i * n_ch + rings]


def lidar_visibility(
    caster: SplitCaster,
    lidar: Lidar,
    slices: SweepSlices,
    ray_agent: np.ndarray,
    geom_agent_ids: np.ndarray,
    track_ids: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per agent: (rays that return from it (N,), rays that would hit it alone (N,), their ratio (N,) in [0, 1]).

    The second count casts the sweep's rays (nominal directions, from each slice's pose, against the agent's geoms
    in that slice's frames, within [min_range, max_range]) against the agent alone: the rays that pass through it.
    Of those, the first count is the rays whose answer in the scene, ``ray_agent`` (R,) (the agent id of each ray's
    return, -1 none), is the agent. The ratio is 0 where no ray reaches the agent (check the second count).
    Candidate rays are those passing within each agent's bounding sphere (its geoms' bounding spheres) at the slice.
    """
    model, cfg = caster.model, lidar.config
    geom_agent_ids = np.asarray(geom_agent_ids, dtype=np.int64)
    track_ids = np.asarray(track_ids, dtype=np.int64)
    ray_agent = np.asarray(ray_agent, dtype=np.int64)
    n = len(track_ids)
    hits, rays = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    geoms, agents, flat, count, starts = agent_geoms(geom_agent_ids, track_ids)
    if n == 0 or not len(agents):
        return hits, rays, np.zeros(n)
    rbound = caster.model.geom_rbound[flat]
    bounds = slice_bounds_of(lidar, len(slices.poses))
    for k, (T, frame) in enumerate(zip(slices.poses, slices.frames, strict=True)):
        a, b = int(bounds[k]), int(bounds[k + 1])
        if a == b:
            continue
        origin = np.asarray(T[:3, 3], dtype=np.float64)
        # each agent's bounding sphere at this slice: its geoms' centroid, and the farthest geom bound from it
        p = frame.geom_xpos[flat]  # (G, 3)
        centre = np.add.reduceat(p, starts, axis=0) / count[:, None]  # (A, 3)
        reach = np.sqrt(((p - np.repeat(centre, count, axis=0)) ** 2).sum(axis=1)) + rbound
        radius = np.maximum.reduceat(reach, starts) * (1 + 1e-9) + 1e-9  # (A,)
        v = centre - origin  # (A, 3)
        in_range = np.sqrt((v * v).sum(axis=1)) - radius <= cfg.max_range
        if not in_range.any():
            continue
        sel, v, radius = agents[in_range], v[in_range], radius[in_range]
        dirs = lidar.dirs[a:b] @ np.asarray(T[:3, :3]).T  # (R_k, 3) world
        along = dirs @ v.T  # (R_k, A) distance along each ray to the closest approach
        perp2 = (v * v).sum(axis=1)[None, :] - along * along
        # (along - radius <= max_range holds for every ray: along <= |v| and |v| - radius <= max_range above)
        near = (perp2 <= radius * radius) & (along >= -radius)
        for i in np.flatnonzero(near.any(axis=0)):
            j = sel[i]
            cand = np.flatnonzero(near[:, i])
            dist, geom, _ = caster._cast_slots(model, frame, geoms[j], origin, dirs[cand], cfg.max_range)
            alone = cand[(geom >= 0) & (dist >= cfg.min_range)] + a  # rays through the agent
            rays[j] += len(alone)
            hits[j] += int(np.count_nonzero(ray_agent[alone] == track_ids[j]))
    return hits, rays, np.where(rays > 0, hits / np.maximum(rays, 1), 0.0)


def lidar_visibility_reference(
    caster: SplitCaster,
    lidar: Lidar,
    slices: SweepSlices,
    ray_agent: np.ndarray,
    geom_agent_ids: np.ndarray,
    track_ids: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``lidar_visibility`` without candidate rays: every ray of every slice cast against each agent alone (slow;
    the reference of the bounding-sphere candidates)."""
    geom_agent_ids = np.asarray(geom_agent_ids, dtype=np.int64)
    track_ids, ray_agent = np.asarray(track_ids, dtype=np.int64), np.asarray(ray_agent, dtype=np.int64)
    cfg, n = lidar.config, len(track_ids)
    hits, rays = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    bounds = slice_bounds_of(lidar, len(slices.poses))
    for k, (T, frame) in enumerate(zip(slices.poses, slices.frames, strict=True)):
        a, b = int(bounds[k]), int(bounds[k + 1])
        dirs = lidar.dirs[a:b] @ np.asarray(T[:3, :3]).T
        for j, tid in enumerate(track_ids):
            geoms = np.flatnonzero(geom_agent_ids == tid)
            if a == b or not len(geoms):
                continue
            dist, geom, _ = caster._cast_slots(caster.model, frame, geoms, T[:3, 3], dirs, cfg.max_range)
            alone = np.flatnonzero((geom >= 0) & (dist >= cfg.min_range)) + a
            rays[j] += len(alone)
            hits[j] += int(np.count_nonzero(ray_agent[alone] == tid))
    return hits, rays, np.where(rays > 0, hits / np.maximum(rays, 1), 0.0)
