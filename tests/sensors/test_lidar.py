from dataclasses import replace

import mujoco
import numpy as np
import pytest
from sensor_scenes import SceneWorld, add_agent, ground_spec, pose

from simval.sensors.lidar import (
    NO_NOISE,
    OS1_128,
    RS16,
    VLP16,
    BeamPattern,
    Lidar,
    LidarConfig,
    LidarNoise,
    os1_128_config,
)
from simval.sensors.raycast import RaycastScene, cast_rays, cast_rays_loop

H = 1.2  # m, sensor height in the flat-ground tests


def _mixed_world() -> SceneWorld:
    spec = ground_spec()
    g = mujoco.mjtGeom
    spec.worldbody.add_geom(type=g.mjGEOM_SPHERE, size=[0.5, 0, 0], pos=[3, 1, 1])
    spec.worldbody.add_geom(type=g.mjGEOM_CAPSULE, size=[0.3, 0.6, 0], pos=[-2, 3, 1])
    spec.worldbody.add_geom(type=g.mjGEOM_CYLINDER, size=[0.4, 1.0, 0], pos=[-4, -2, 1], euler=[0.3, 0, 0])
    add_agent(spec, "a", (4, -3, 0.9))
    b = spec.worldbody.add_body(name="robot", pos=[0, 0, 0.5])
    b.add_geom(type=g.mjGEOM_BOX, size=[0.4, 0.3, 0.5])  # encloses the sensor at z = 0.9
    return SceneWorld(spec, {"a": 7})


def test_multiray_equals_loop_of_mj_ray():
    w = _mixed_world()
    scene = w.scene(bodyexclude=w.model.body("robot").id)
    rng = np.random.default_rng(0)
    dirs = rng.standard_normal((3000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origin = np.array([0.0, 0.0, 0.9])  # inside the robot box, which is excluded
    d1, g1, n1 = cast_rays(scene, origin, dirs, 50.0)
    d2, g2, n2 = cast_rays_loop(scene, origin, dirs, 50.0)
    assert np.array_equal(g1, g2)
    np.testing.assert_allclose(d1, d2, atol=1e-9)
    np.testing.assert_allclose(n1, n2, atol=1e-9)
    assert (g1 >= 0).sum() > 1000 and len(np.unique(g1)) >= 5  # ground, shapes and the agent are all hit
    assert not np.any(w.model.geom_bodyid[g1[g1 >= 0]] == w.model.body("robot").id)


def test_flat_ground_rings_at_h_over_tan():
    w = SceneWorld(ground_spec(500.0), {})
    cfg = LidarConfig(noise=LidarNoise(angle_sigma_deg=0.0, weak_signal=0.0))
    sweep = Lidar(cfg).sweep(w.scene(), lambda: pose((0, 0, H)), np.random.default_rng(1))
    p = sweep.points
    el = np.asarray(RS16.elevations_deg)
    for ring in np.nonzero(el < 0)[0]:
        sel = sweep.rings == ring
        assert sel.sum() == cfg.num_azimuths  # every downward beam returns from the ground
        radius = np.hypot(p[sel, 0], p[sel, 1])
        expected = H / np.tan(np.deg2rad(-el[ring]))
        cos_el = np.cos(np.deg2rad(el[ring]))
        # range noise sigma 2 cm along the beam: per point within 5 sigma, the ring mean within 5 sigma / sqrt(n)
        assert np.max(np.abs(radius - expected)) < 5 * 0.02 * cos_el
        assert abs(radius.mean() - expected) < 5 * 0.02 / np.sqrt(sel.sum())
        np.testing.assert_allclose(p[sel, 2], -H, atol=5 * 0.02)
    assert not np.any(el[sweep.rings] > 0)  # upward beams see nothing


def test_box_at_known_distance():
    spec = ground_spec()
    spec.worldbody.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[5.5, 0, 1.0], size=[0.5, 2.0, 1.0])
    w = SceneWorld(spec, {})
    sweep = Lidar(LidarConfig(noise=NO_NOISE)).sweep(w.scene(), lambda: pose((0, 0, H)), np.random.default_rng(0))
    on_box = sweep.geom_ids == w.model.geom("box").id
    assert on_box.sum() > 100
    np.testing.assert_allclose(sweep.points[on_box, 0], 5.0, atol=1e-5)  # the face at x = 5 m
    # the horizontal beam nearest azimuth 0 ranges 5 m / cos(elevation)
    rng_box = np.linalg.norm(sweep.points[on_box, :3], axis=1)
    el = np.deg2rad(np.asarray(RS16.elevations_deg))[sweep.rings[on_box]]
    az = np.arctan2(sweep.points[on_box, 1], sweep.points[on_box, 0])
    np.testing.assert_allclose(rng_box, 5.0 / (np.cos(el) * np.cos(az)), rtol=1e-5)


def test_robot_body_is_excluded():
    w = _mixed_world()
    robot = w.model.body("robot").id
    T = pose((0, 0, 0.9))
    blocked = Lidar(LidarConfig(noise=NO_NOISE)).sweep(w.scene(), lambda: T, np.random.default_rng(0))
    assert np.all(blocked.geom_ids == w.model.body_geomadr[robot])  # without exclusion the robot hides everything
    sweep = Lidar(LidarConfig(noise=NO_NOISE)).sweep(w.scene(bodyexclude=robot), lambda: T, np.random.default_rng(0))
    assert len(sweep) > 10000 and not np.any(w.model.geom_bodyid[sweep.geom_ids] == robot)
    assert sweep.points_on(7) > 0


def test_firing_table_and_time_offsets():
    for cfg in (LidarConfig(), LidarConfig(pattern=VLP16), os1_128_config()):
        lidar = Lidar(cfg)
        t = lidar.fire_time
        assert lidar.num_rays == cfg.num_rays and np.all(np.diff(t) >= 0)
        assert t[-1] < cfg.period
        seq = cfg.period / cfg.num_azimuths
        ch = np.asarray(cfg.pattern.channel_times_us) * 1e-6
        np.testing.assert_allclose(t, (np.arange(lidar.num_rays) // cfg.pattern.num_channels) * seq + ch[lidar.ring])
    assert Lidar(LidarConfig(pattern=OS1_128, azimuth_step_deg=360 / 1024)).num_rays == 131072
    lidar = Lidar()
    # RS16: channels 2.8 us apart, one sequence per 0.2 deg; azimuth follows the clockwise rotation at firing time
    np.testing.assert_allclose(np.diff(lidar.fire_time[:16]), 2.8e-6)
    np.testing.assert_allclose(lidar.azimuth - np.pi, -2 * np.pi * 10.0 * lidar.fire_time, atol=1e-12)
    w = SceneWorld(ground_spec(), {})
    sweep = lidar.sweep(w.scene(), lambda: pose((0, 0, H)), np.random.default_rng(0))
    assert sweep.points.dtype == np.float32 and sweep.points.shape[1] == 5
    assert np.all(sweep.points[:, 4] <= 0) and np.all(sweep.points[:, 4] >= -0.1)


def _moving_wall(v: float, d0: float = 4.0) -> SceneWorld:
    """A long wall parallel to x on the robot's left at y = d0, moving sideways (+y) at v m/s."""
    spec = ground_spec()
    body = spec.worldbody.add_body(name="wall", pos=[0, d0 + 0.1, 2.0], mocap=True)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[40.0, 0.1, 2.0])
    return SceneWorld(spec, {"wall": 5}, velocities={"wall": (0.0, v, 0.0)})


@pytest.mark.parametrize("slices", [10, 50])
def test_motion_distortion_of_moving_wall_matches_analytic_skew(slices):
    v, d0 = 3.0, 4.0
    w = _moving_wall(v, d0)
    cfg = LidarConfig(noise=NO_NOISE, slices=slices)
    sweep = Lidar(cfg).sweep(w.scene(), lambda: pose((0, 0, H)), np.random.default_rng(0), advance=w.advance)
    assert w.time == pytest.approx(cfg.period)
    on = sweep.agent_ids == 5
    y, t_fire = sweep.points[on, 1], sweep.points[on, 4] + cfg.period
    assert on.sum() > 1000 and np.ptp(t_fire) > 0.04
    # a spinning sensor sees the wall where it was at each beam's firing time, up to half a slice
    np.testing.assert_allclose(y, d0 + v * t_fire, atol=v * cfg.period / (2 * slices) + 1e-4)
    slope = np.polyfit(t_fire, y, 1)[0]
    assert slope == pytest.approx(v, rel=0.05)
    # snapshot (no advance): the wall is flat
    w2 = _moving_wall(v, d0)
    snap = Lidar(cfg).sweep(w2.scene(), lambda: pose((0, 0, H)), np.random.default_rng(0))
    np.testing.assert_allclose(snap.points[snap.agent_ids == 5, 1], d0, atol=1e-4)


def test_ego_motion_deskew():
    """Sensor driving at u m/s towards a wall at x = 10: raw points skew with firing time, deskewed ones do not."""
    u = 2.0
    spec = ground_spec()
    spec.worldbody.add_geom(name="wall", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[10.1, 0, 2], size=[0.1, 30, 2])
    for deskew in (False, True):
        w = SceneWorld(spec, {})
        cfg = LidarConfig(noise=NO_NOISE, slices=100, deskew=deskew)
        sweep = Lidar(cfg).sweep(w.scene(), lambda w=w: pose((u * w.time, 0, H)), np.random.default_rng(0), w.advance)
        on = sweep.geom_ids == w.model.geom("wall").id
        x, t_fire = sweep.points[on, 0], sweep.points[on, 4] + cfg.period
        tol = u * cfg.period / (2 * cfg.slices) + 1e-4
        if deskew:  # all in the frame at the end of the sweep, where the sensor is at u * period
            np.testing.assert_allclose(x, 10.0 - u * cfg.period, atol=tol)
        else:
            np.testing.assert_allclose(x, 10.0 - u * t_fire, atol=tol)
        np.testing.assert_allclose(sweep.ref_pose[0, 3], u * cfg.period)


def test_seed_reproduces_bytes():
    w = _mixed_world()
    scene = w.scene(bodyexclude=w.model.body("robot").id)
    cfg = LidarConfig(noise=LidarNoise(angle_sigma_deg=0.05, drop_rate=0.1, intensity_sigma=0.01))
    a = Lidar(cfg).sweep(scene, lambda: pose((0, 0, 0.9)), np.random.default_rng(42))
    b = Lidar(cfg).sweep(scene, lambda: pose((0, 0, 0.9)), np.random.default_rng(42))
    c = Lidar(cfg).sweep(scene, lambda: pose((0, 0, 0.9)), np.random.default_rng(43))
    assert a.points.tobytes() == b.points.tobytes() and a.geom_ids.tobytes() == b.geom_ids.tobytes()
    assert a.points.tobytes() != c.points.tobytes()


def test_intensity_and_dropout_model():
    w = SceneWorld(ground_spec(500.0), {})
    T = pose((0, 0, H))
    base = LidarNoise(range_sigma=0.0, angle_sigma_deg=0.0, weak_signal=0.0)
    sweep = Lidar(LidarConfig(noise=base)).sweep(w.scene(), lambda: T, np.random.default_rng(0))
    # ground rings: farther rings meet the ground at grazing incidence and longer range -> lower intensity
    ring_mean = [sweep.points[sweep.rings == r, 3].mean() for r in range(8)]
    assert np.all(np.diff(ring_mean) < 0)
    el = np.deg2rad(-15.0)
    expected = 0.5 * np.sin(-el) * np.exp(-base.attenuation * H / np.sin(-el))  # reflectivity * cos(incidence) * att
    assert ring_mean[0] == pytest.approx(expected, rel=1e-4)

    # random dropout keeps 1 - rate of the returns
    def run(noise):
        return Lidar(LidarConfig(noise=noise)).sweep(w.scene(), lambda: T, np.random.default_rng(0))

    dropped = run(replace(base, drop_rate=0.3))
    assert len(dropped) / len(sweep) == pytest.approx(0.7, abs=0.02)
    # intensity-dependent dropout removes weak (far, grazing) returns first
    weak = run(replace(base, weak_signal=0.01))
    kept = [np.sum(weak.rings == r) / np.sum(sweep.rings == r) for r in range(8)]
    assert kept[0] == pytest.approx(1.0, abs=1e-3) and kept[7] < 0.2 and np.all(np.diff(kept) <= 0)


def test_bad_configs_rejected():
    with pytest.raises(ValueError, match="azimuth_step_deg=0.1 .* 3600 firing sequences of 55.5 us"):
        LidarConfig(azimuth_step_deg=0.1)
    LidarConfig(azimuth_step_deg=0.1, rate_hz=5.0)  # RS16 at 5 Hz: 0.1 deg is its real resolution
    with pytest.raises(ValueError, match="slices"):
        LidarConfig(slices=0)
    with pytest.raises(ValueError, match="min_range"):
        LidarConfig(min_range=10.0, max_range=5.0)
    with pytest.raises(ValueError, match="rate_hz"):
        LidarConfig(rate_hz=0.0)
    with pytest.raises(ValueError, match="channel_times_us has 2 entries"):
        BeamPattern("x", (0.0, 1.0, 2.0), (0.0, 1.0), 10.0)
    with pytest.raises(ValueError, match="elevations_deg must lie"):
        BeamPattern("x", (95.0,), (0.0,), 10.0)
    with pytest.raises(ValueError, match="channel_times_us must lie"):
        BeamPattern("x", (0.0,), (12.0,), 10.0)
    with pytest.raises(ValueError, match="range_sigma"):
        LidarNoise(range_sigma=-1.0)
    with pytest.raises(ValueError, match="drop_rate"):
        LidarNoise(drop_rate=1.0)
    w = SceneWorld(ground_spec(), {})
    with pytest.raises(ValueError, match=r"geom_reflectivity\[0\] = 1.5"):
        RaycastScene(w.model, w.data, np.array([1.5]), np.array([-1]))
    with pytest.raises(ValueError, match="geom_agent_ids: expected shape"):
        RaycastScene(w.model, w.data, np.array([0.5]), np.array([-1, -1]))


def test_sweep_with_per_ray_reference_caster_is_identical():
    w = _moving_wall(1.0)
    cfg = LidarConfig(slices=5)
    fast = Lidar(cfg).sweep(w.scene(), lambda: pose((0, 0, H)), np.random.default_rng(9), advance=w.advance)
    w = _moving_wall(1.0)
    ref = Lidar(cfg).sweep(w.scene(), lambda: pose((0, 0, H)), np.random.default_rng(9), w.advance, cast_rays_loop)
    assert fast.points.tobytes() == ref.points.tobytes() and np.array_equal(fast.geom_ids, ref.geom_ids)
