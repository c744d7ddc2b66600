"""Visibility ground truth: LiDAR points per agent (exact, from hit ids), camera visibility fraction (segmentation
renders) and an occlusion level.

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

import mujoco
import numpy as np

from simval.sensors.camera import Camera, camera_pose_optical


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


_SIGNS = np.array(np.meshgrid([-1.0, 1.0], [-1.0, 1.0], [-1.0, 1.0], indexing="ij")).reshape(3, -1).T  # (8, 3)


def screen_rects(
    camera: Camera, data: mujoco.MjData, mount_pose: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray
) -> np.ndarray:
    """(N, 4) [u0, v0, u1, v1] conservative pixel rectangle of each agent (the corners of its geoms' bounding boxes),
    clipped to the image; rows of agents entirely behind the camera or off the image are all -1."""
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
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per agent: (visible pixels (N,), unoccluded pixels (N,), visible fraction (N,) in [0, 1], 0 when off-screen).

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
    for grp in group_disjoint(screen_rects(camera, data, mount_pose, geom_agent_ids, track_ids)):
        keep = np.isin(geom_agent_ids, track_ids[grp])
        drawn, in_front = camera.geom_pixel_counts_in_front(keep, scene_depth)
        unoccluded[grp] = track_sums(drawn, geom_agent_ids, track_ids[grp])
        visible[grp] = track_sums(in_front, geom_agent_ids, track_ids[grp])
    frac = np.where(unoccluded > 0, visible / np.maximum(unoccluded, 1), 0.0)
    return visible, unoccluded, np.clip(frac, 0.0, 1.0)


def camera_visibility_reference(
    camera: Camera, data: mujoco.MjData, mount_pose: np.ndarray, geom_agent_ids: np.ndarray, track_ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``camera_visibility`` from a segmentation render of the full scene plus one isolation render per group."""
    geom_agent_ids = np.asarray(geom_agent_ids, dtype=np.int64)
    track_ids = np.asarray(track_ids, dtype=np.int64)
    camera.update(data, mount_pose)
    visible = track_sums(camera.geom_pixel_counts(), geom_agent_ids, track_ids)
    unoccluded = np.zeros(len(track_ids), dtype=np.int64)
    for grp in group_disjoint(screen_rects(camera, data, mount_pose, geom_agent_ids, track_ids)):
        keep = np.isin(geom_agent_ids, track_ids[grp])
        unoccluded[grp] = track_sums(camera.geom_pixel_counts(keep), geom_agent_ids, track_ids[grp])
    frac = np.where(unoccluded > 0, visible / np.maximum(unoccluded, 1), 0.0)
    return visible, unoccluded, np.clip(frac, 0.0, 1.0)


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
