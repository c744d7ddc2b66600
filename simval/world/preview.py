"""Previews of a world: an overview render (mujoco.Renderer, off-screen) and a bird's-eye-view plot (matplotlib) of
the map, the agents' ground-truth boxes and trails, and the wheelchair with its path and goal."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from perception.core.boxes import bev_corners
from perception.core.classes import CLASS_NAMES, ObjectClass
from simval.world.scene import COLLISION_BIT
from simval.world.world import STATIC_ID, World

CLASS_COLOURS = {ObjectClass.PEDESTRIAN: "tab:red", ObjectClass.CAR: "tab:blue", ObjectClass.CYCLIST: "tab:orange"}
HIDDEN_GROUPS = (3,)  # geom groups left out of overview renders (ceilings), to show the inside from above; the
# sensor camera draws every group (simval.sensors.camera.CAMERA_GEOMGROUP), ceilings included


def map_extent(world: World) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of the map's floor plane, m."""
    floor = world.model.geom("floor")
    cx, cy = world.data.geom_xpos[floor.id][:2]
    hx, hy = world.model.geom_size[floor.id][:2]
    return cx - hx, cx + hx, cy - hy, cy + hy


def render_overview(world: World, width: int = 1280, height: int = 960) -> np.ndarray:
    """(H, W, 3) uint8 RGB view of the whole map from above at an angle (ceilings hidden)."""
    x0, x1, y0, y1 = map_extent(world)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [(x0 + x1) / 2, (y0 + y1) / 2 - 0.1 * (y1 - y0), 0.0]
    cam.distance = 0.95 * max(x1 - x0, (y1 - y0) * width / height)
    cam.elevation = -60.0
    cam.azimuth = 90.0
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1  # every group but the hidden ones (MuJoCo's default would also hide 4 and 5)
    for g in HIDDEN_GROUPS:
        option.geomgroup[g] = 0
    renderer = mujoco.Renderer(world.model, height=height, width=width)
    try:
        renderer.update_scene(world.data, camera=cam, scene_option=option)
        return renderer.render().copy()
    finally:
        renderer.close()


def plot_bev(world: World, path: Path, title: str = "", trails: bool = True) -> Path:
    """Write a bird's-eye-view PNG of the world now: ground areas, solid obstacles, agents' boxes (by class, with
    track ids and velocity arrows), their trails, and the wheelchair's footprint, path and goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    m, d = world.model, world.data
    x0, x1, y0, y1 = map_extent(world)
    fig, ax = plt.subplots(figsize=(10, 10 * (y1 - y0) / (x1 - x0) + 0.6), dpi=110)
    ax.set_facecolor("#e9e7e1")
    # flat ground areas (roads, lawns, markings) and solid static geoms, from the model's own geoms
    for g in np.flatnonzero(world.geom_agent_ids == STATIC_ID):
        if int(m.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_BOX):
            continue
        solid = bool(m.geom_conaffinity[g] & COLLISION_BIT)
        if not solid and m.geom_size[g, 2] > 0.1:  # ground boxes are thin
            continue
        R = d.geom_xmat[g].reshape(3, 3)
        box = np.array([[*d.geom_xpos[g][:2], 0, 2 * m.geom_size[g, 0], 2 * m.geom_size[g, 1], 1, 0]])
        box[0, 6] = np.arctan2(R[1, 0], R[0, 0])
        rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else (0.5, 0.5, 0.5, 1)
        colour = "#5b5b5b" if solid else tuple(0.55 + 0.45 * np.asarray(rgba[:3]))
        ax.add_patch(Polygon(bev_corners(box)[0], closed=True, fc=colour, ec="none", zorder=1 if not solid else 2))
    for cx, cy, r in world.static_obstacles.circles:
        ax.add_patch(Circle((cx, cy), r, fc="#5b5b5b", ec="none", zorder=2))
    truth = world.truth()
    history = world.history if trails else {}
    for a, info in enumerate(world.agents):
        colour = CLASS_COLOURS[info.cls]
        if info.track_id in history:
            h = history[info.track_id]
            ax.plot(h[:, 1], h[:, 2], "-", color=colour, lw=0.8, alpha=0.45, zorder=3)
        ax.add_patch(
            Polygon(
                bev_corners(truth.boxes_world[a : a + 1])[0],
                closed=True,
                fc=colour,
                ec="k",
                lw=0.6,
                alpha=0.85,
                zorder=4,
            )
        )
        bx, by = truth.boxes_world[a, :2]
        vx, vy = truth.velocities[a, :2]
        if vx * vx + vy * vy > 0.01:
            ax.arrow(bx, by, vx, vy, width=0.05, head_width=0.3, color="k", zorder=5, length_includes_head=True)
        ax.text(bx, by + 0.5 * truth.boxes_world[a, 4] + 0.3, str(info.track_id), fontsize=6, ha="center", zorder=6)
    robot_hist = world.robot_history
    ax.plot(robot_hist[:, 1], robot_hist[:, 2], "-", color="tab:green", lw=1.5, zorder=3)
    base = world.robot_pose()
    yaw = np.arctan2(base[1, 0], base[0, 0])
    c = world.wheelchair
    ax.add_patch(
        Polygon(
            bev_corners(np.array([[base[0, 3], base[1, 3], 0, c.length, c.width, 1, yaw]]))[0],
            closed=True,
            fc="tab:green",
            ec="k",
            zorder=5,
        )
    )
    gx, gy = world.scenario.robot.goal
    ax.plot([gx], [gy], marker="*", ms=14, color="tab:green", mec="k", zorder=6)
    handles = [Polygon(np.zeros((3, 2)), fc=CLASS_COLOURS[k], ec="k", label=CLASS_NAMES[k]) for k in ObjectClass]
    handles.append(Polygon(np.zeros((3, 2)), fc="tab:green", ec="k", label="wheelchair"))
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{world.scenario.name}: t = {world.time:.1f} s")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
