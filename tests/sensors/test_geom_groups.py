"""The camera draws every geom the LiDAR's rays can hit (the corridor's ceiling included); overviews hide ceilings."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from simval.sensors.camera import CAMERA_GEOMGROUP
from simval.sensors.rig import SensorRigConfig
from simval.world import load_scenario
from simval.world.preview import HIDDEN_GROUPS
from simval.world.simulation import Simulation


@pytest.fixture(scope="module")
def corridor():
    """(simulation, frame) of the corridor's first sensor frame, LiDAR and camera."""
    sim = Simulation(load_scenario("corridor"), seed=0, sensors=SensorRigConfig(seed=0))
    frame, _ = sim.step()
    yield sim, frame
    sim.close()


def test_camera_draws_every_geom_the_lidar_can_hit(corridor):
    sim, _ = corridor
    model, rig = sim.world.model, sim.rig
    lidar = rig.scene.ray_visible()  # (ngeom,) what mj_ray may hit with the rig's geomgroup mask
    drawn = np.asarray(rig.camera.scene_option.geomgroup, dtype=bool)[np.clip(model.geom_group, 0, 5)]
    hidden = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in np.flatnonzero(lidar & ~drawn)]
    assert not hidden, f"the LiDAR sees geoms the camera does not draw: {hidden}"
    assert tuple(rig.camera.scene_option.geomgroup) == CAMERA_GEOMGROUP == (1,) * 6


def test_ceiling_is_hit_by_the_lidar_and_drawn_by_the_camera(corridor):
    sim, frame = corridor
    model, rig = sim.world.model, sim.rig
    ceiling = model.geom("ceiling").id
    assert model.geom_group[ceiling] in HIDDEN_GROUPS  # a group MuJoCo's default MjvOption would hide as well
    assert rig.scene.ray_visible()[ceiling]
    pts = frame.points[:, :3] @ frame.ego_pose[:3, :3].T + frame.ego_pose[:3, 3]  # world frame
    assert (pts[:, 2] > 2.95).sum() > 100, "the LiDAR's upper beams should hit the 3 m ceiling"
    ids = rig.camera.render_geom_ids()  # the scene of the frame's render
    assert (ids == ceiling).mean() > 0.1, "the ceiling should cover a good part of the camera image"


def test_no_black_void_above_the_horizon(corridor):
    _, frame = corridor
    img, cam = frame.images[0], frame.cameras[0]
    world_from_opt = frame.ego_pose @ np.linalg.inv(cam.lidar2cam)
    centre, forward = world_from_opt[:3, 3], world_from_opt[:3, 2]
    level = np.array([forward[0], forward[1], 0.0]) / np.hypot(forward[0], forward[1])
    far = np.linalg.inv(world_from_opt) @ np.append(centre + 1000.0 * level, 1.0)  # a point on the horizon
    v = cam.intrinsics[1, 1] * far[1] / far[2] + cam.intrinsics[1, 2]
    rows = int(np.clip(v, 0, img.shape[0]))
    assert rows > img.shape[0] // 4  # the camera looks about level: a good band above the horizon
    black = (img[:rows] == 0).all(-1)
    # door openings show the void outside the hall (a few narrow slits); the ceiling must not
    assert black.mean() < 0.05, f"{100 * black.mean():.1f} % of the image above the horizon is pure black"
