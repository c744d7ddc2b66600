"""The sensor rig on the real World (campus scenario)."""

from dataclasses import replace

import numpy as np
import pytest

from simval.sensors.camera import D435I_640
from simval.sensors.lidar import LidarConfig
from simval.sensors.raycast import cast_rays
from simval.sensors.rig import SensorRig, SensorRigConfig, robot_exclusion
from simval.world import ROBOT_ID, World, load_scenario
from simval.world.simulation import Simulation


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("default")


def _frames(scenario, seed=0, n=2, **rig_kw):
    with Simulation(scenario, seed=0, sensors=SensorRigConfig(seed=seed, **rig_kw)) as sim:
        return [sim.step() for _ in range(n)], sim.world


def test_simulation_frames_carry_points_images_and_visibility(scenario):
    frames, world = _frames(scenario)
    assert world.time == pytest.approx(0.2)
    for k, (frame, truth) in enumerate(frames):
        assert frame.points.dtype == np.float32 and frame.points.shape[1] == 5 and len(frame.points) > 5000
        assert frame.timestamp == pytest.approx(0.1 * (k + 1)) and truth.timestamp == frame.timestamp
        assert np.all((frame.points[:, 4] <= 0) & (frame.points[:, 4] >= -0.1))
        assert len(frame.images) == 1 and frame.images[0].shape == (D435I_640.height, D435I_640.width, 3)
        np.testing.assert_allclose(frame.cameras[0].intrinsics, D435I_640.K)
        np.testing.assert_allclose(frame.ego_pose, truth.ego_pose)
        assert len(truth) == scenario.num_agents
        assert truth.num_points.sum() > 0 and truth.visible.max() > 0.9 and np.all(truth.visible <= 1)
        assert set(np.unique(truth.occlusion)) <= {0, 1, 2}
        assert np.all(truth.unseen == ((truth.num_points == 0) & (truth.visible == 0)))
    # the camera sits 0.9 m ahead of and 0.35 m below the LiDAR (WheelchairConfig mounts), looking forward
    l2c = frames[0][0].cameras[0].lidar2cam
    np.testing.assert_allclose(np.linalg.inv(l2c)[:3, 3], [0.9, 0.0, -0.35], atol=1e-9)


def test_frames_reproduce_bytes_and_seed_matters(scenario):
    a, _ = _frames(scenario, seed=3, n=1)
    b, _ = _frames(scenario, seed=3, n=1)
    c, _ = _frames(scenario, seed=4, n=1)
    (fa, ta), (fb, tb), (fc, _) = a[0], b[0], c[0]
    assert fa.points.tobytes() == fb.points.tobytes() and fa.images[0].tobytes() == fb.images[0].tobytes()
    np.testing.assert_array_equal(ta.num_points, tb.num_points)
    np.testing.assert_array_equal(ta.visible, tb.visible)
    assert fa.points.tobytes() != fc.points.tobytes()


def test_rig_never_sees_the_robot_and_split_caster_is_exact(scenario):
    world = World(scenario, seed=0)
    world.step(0.3)
    with SensorRig(world, SensorRigConfig(camera=None)) as rig:
        sweep = rig.sweep(world, np.random.default_rng(0))
        assert not np.any(sweep.agent_ids == ROBOT_ID) and len(sweep) > 5000
        T = world.site_pose("robot/lidar")
        dirs = rig.lidar.dirs @ T[:3, :3].T
        d_ref, g_ref, n_ref = cast_rays(rig.scene, T[:3, 3], dirs, 150.0)
        d, g, n = rig.caster(rig.scene, T[:3, 3], dirs, 150.0)
        np.testing.assert_array_equal(g, g_ref)
        np.testing.assert_allclose(d, d_ref, atol=1e-9)
        np.testing.assert_allclose(n, n_ref, atol=1e-9)
        bounds = rig.lidar.slice_bounds(rig.lidar.config.slices)  # the batches of a sweep with motion distortion
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            d_ref, g_ref, n_ref = cast_rays(rig.scene, T[:3, 3], dirs[a:b], 150.0)
            d, g, n = rig.caster(rig.scene, T[:3, 3], dirs[a:b], 150.0)
            np.testing.assert_array_equal(g, g_ref)
            np.testing.assert_allclose(d, d_ref, atol=1e-9)
            np.testing.assert_allclose(n, n_ref, atol=1e-9)
    # the LiDAR housing encloses the sensor: without the exclusion every ray would stop on the robot
    assert robot_exclusion(world.model, world.robot_body_ids)[1] == world.robot_body_ids[0]


def test_distorted_sweep_with_split_caster_equals_one_multiray_per_slice(scenario):
    """The split caster casts a distorted sweep's moving geoms slice by slice and its static geoms once afterwards:
    the same bytes as one mj_multiRay call per slice on the full model, while the robot drives through the rebuilds
    of the static grid."""
    sweeps = {}
    for name in ("split", "multiray"):
        world = World(scenario, seed=0)
        world.step(0.3)
        with SensorRig(world, SensorRigConfig(camera=None)) as rig:
            rig.caster.STATIC_REACH = 0.05  # rebuilt every few slices
            cast = rig.caster if name == "split" else cast_rays
            site = rig.config.lidar_site
            rng = np.random.default_rng(1)
            sweeps[name] = [
                rig.lidar.sweep(rig.scene, lambda w=world, s=site: w.site_pose(s), rng, advance=world.step, cast=cast)
                for _ in range(3)
            ]
    for a, b in zip(sweeps["split"], sweeps["multiray"], strict=True):
        assert len(a) > 5000
        assert a.points.tobytes() == b.points.tobytes()
        np.testing.assert_array_equal(a.geom_ids, b.geom_ids)


def test_rig_config_errors(scenario):
    world = World(scenario, seed=0)
    with pytest.raises(ValueError, match="no site 'robot/nope'"):
        SensorRig(world, SensorRigConfig(lidar_site="robot/nope", camera=None))
    ideal = SensorRigConfig(noise=False, lidar=replace(LidarConfig(), slices=5))
    assert ideal.effective_lidar().noise.range_sigma == 0 and ideal.effective_lidar().slices == 5
