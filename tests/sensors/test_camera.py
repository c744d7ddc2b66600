import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from sensor_scenes import SceneWorld, ground_spec, pose

from simval.sensors.camera import (
    D435I_640,
    NIGHT,
    OVERCAST,
    CalibrationError,
    Camera,
    CameraConfig,
    ImageNoise,
    Intrinsics,
    camera_pose_optical,
    make_calib,
)
from simval.sensors.lidar import NO_NOISE, Lidar, LidarConfig


def _project(K, T_opt_world, p):
    pc = T_opt_world[:3, :3] @ p + T_opt_world[:3, 3]
    return K[0, 0] * pc[0] / pc[2] + K[0, 2], K[1, 1] * pc[1] / pc[2] + K[1, 2]


def test_projection_matches_opencv_intrinsics():
    """Small spheres render where u = fx X / Z + cx, v = fy Y / Z + cy put them (pixel centres at integers)."""
    spec = ground_spec()
    rng = np.random.default_rng(3)
    mount = pose((0.3, -0.2, 1.1), yaw=0.4, pitch=0.15)
    T_opt_world = np.linalg.inv(camera_pose_optical(mount))
    targets = []
    while len(targets) < 8:  # random points in front of the camera, inside the image
        pc = np.array([rng.uniform(-2.5, 2.5), rng.uniform(-1.8, 1.8), rng.uniform(4.0, 8.0)])
        pw = np.linalg.inv(T_opt_world) @ np.append(pc, 1.0)
        if pw[2] > 0.3:
            targets.append(pw[:3])
    for i, p in enumerate(targets):
        spec.worldbody.add_geom(name=f"s{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0], pos=p)
    w = SceneWorld(spec, {})
    with Camera(w.model) as cam:
        ids = cam.render_geom_ids(w.data, mount)
    K = D435I_640.K
    for i, p in enumerate(targets):
        vs, us = np.nonzero(ids == w.model.geom(f"s{i}").id)
        assert len(us) > 10
        u, v = _project(K, T_opt_world, p)
        assert abs(us.mean() - u) < 0.3 and abs(vs.mean() - v) < 0.3, (i, us.mean(), u, vs.mean(), v)


def test_lidar_point_lands_on_same_agent_in_segmentation(crowd_world):
    w = crowd_world
    lidar_pose = pose((0.0, 0.0, 1.2))
    cam_mount = pose((0.25, 0.05, 0.95), pitch=0.05)  # camera below and ahead of the LiDAR
    sweep = Lidar(LidarConfig(noise=NO_NOISE)).sweep(w.scene(), lambda: lidar_pose, np.random.default_rng(0))
    calib = make_calib(CameraConfig(), lidar_pose, cam_mount)
    with Camera(w.model) as cam:
        ids = cam.render_geom_ids(w.data, cam_mount)
    pix_agent = np.where(ids >= 0, w.geom_agent_ids[np.maximum(ids, 0)], -1)
    on_agent = sweep.agent_ids >= 0
    pts = np.c_[sweep.points[on_agent, :3], np.ones(on_agent.sum())]
    uvd = pts @ calib.lidar2img.T
    u, v, d = uvd[:, 0] / uvd[:, 2], uvd[:, 1] / uvd[:, 2], uvd[:, 2]
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (d > 0) & (ui >= 1) & (ui < calib.width - 1) & (vi >= 1) & (vi < calib.height - 1)
    assert inside.sum() > 100 and len(np.unique(sweep.agent_ids[on_agent][inside])) >= 2
    match = pix_agent[vi[inside], ui[inside]] == sweep.agent_ids[on_agent][inside]
    assert match.mean() > 0.97  # the rest are points on an agent's silhouette edge


def test_calibration_error_injection():
    lidar_pose, cam_mount = pose((0, 0, 1.2)), pose((0.2, 0.0, 1.0))
    true = make_calib(CameraConfig(), lidar_pose, cam_mount)
    err = CalibrationError(rotation_deg=(0.0, 1.5, 0.0), translation_m=(0.02, -0.01, 0.0))
    reported = make_calib(CameraConfig(calibration_error=err), lidar_pose, cam_mount)
    delta = reported.lidar2cam @ np.linalg.inv(true.lidar2cam)
    angle = np.degrees(np.arccos((np.trace(delta[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(1.5, abs=1e-9)
    np.testing.assert_allclose(delta[:3, 3], (0.02, -0.01, 0.0), atol=1e-12)
    # true extrinsics: LiDAR origin is 0.2 m behind and 0.2 m above the camera -> optical (0, +0.2, -0.2)
    np.testing.assert_allclose(true.lidar2cam[:3, 3], (0.0, -0.2, -0.2), atol=1e-12)
    np.testing.assert_allclose(true.lidar2img[:3, :3], D435I_640.K @ true.lidar2cam[:3, :3])


def test_lighting_exposure_and_noise(crowd_world):
    w = crowd_world
    mount = pose((0.0, 0.0, 1.0))
    means = {}
    for name, cfg in (("day", CameraConfig()), ("overcast", CameraConfig(lighting=OVERCAST)),
                      ("night", CameraConfig(lighting=NIGHT))):  # fmt: skip
        with Camera(w.model, cfg) as cam:
            means[name] = cam.render_rgb(w.data, mount).mean()
    assert means["night"] < 0.4 * means["day"] and means["night"] < means["overcast"]
    with Camera(w.model) as cam:
        clean = cam.render_rgb(w.data, mount)
    noisy_cfg = CameraConfig(noise=ImageNoise(exposure=1.5, read_sigma=3.0))
    with Camera(w.model, noisy_cfg) as cam:
        a = cam.render_rgb(w.data, mount, np.random.default_rng(5))
        b = cam.render_rgb(w.data, mount, np.random.default_rng(5))
        c = cam.render_rgb(w.data, mount, np.random.default_rng(6))
        with pytest.raises(ValueError, match="needs an rng"):
            cam.render_rgb(w.data, mount)
    assert a.dtype == np.uint8 and a.shape == (480, 640, 3)
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
    dark = (clean > 15) & (clean < 100)  # neither clipped at 0 by the noise nor saturated by the gain
    assert np.mean(a[dark].astype(float) - 1.5 * clean[dark]) == pytest.approx(0.0, abs=0.1)


def test_render_is_deterministic_and_closes(crowd_world):
    w = crowd_world
    cam = Camera(w.model)
    img1 = cam.render_rgb(w.data, pose((0, 0, 1.0)))
    img2 = cam.render_rgb(w.data, pose((0, 0, 1.0)))
    assert img1.tobytes() == img2.tobytes() and img1.std() > 5
    cam.close()
    cam.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        cam.render_rgb(w.data, pose())


def test_bad_camera_config_rejected():
    with pytest.raises(ValueError, match="focal lengths"):
        Intrinsics(fx=0.0, fy=1.0, cx=0, cy=0, width=10, height=10)
    with pytest.raises(ValueError, match="image size"):
        Intrinsics(fx=1.0, fy=1.0, cx=0, cy=0, width=0, height=10)
    with pytest.raises(ValueError, match="exposure"):
        ImageNoise(exposure=0.0)
    with pytest.raises(ValueError, match="read_sigma"):
        ImageNoise(read_sigma=-1.0)


def test_missing_gl_backend_gives_clear_error():
    code = (
        "import simval, mujoco\n"
        "from simval.sensors.camera import Camera, GLBackendError\n"
        "try:\n"
        "    Camera(mujoco.MjModel.from_xml_string('<mujoco/>'))\n"
        "except GLBackendError as e:\n"
        "    print('ERR', e)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"  # an on-screen backend without a display
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert "ERR off-screen rendering needs an OpenGL backend (MUJOCO_GL=glfw, mujoco loaded 'glfw')" in out.stdout, (
        out.stderr
    )
    assert "MUJOCO_GL=egl" in out.stdout


def test_fast_segmentation_equals_the_renderer_segmentation(crowd_world):
    from simval.world import World, load_scenario

    world = World(load_scenario("default"), seed=0)
    world.step(0.5)
    for model, data, mount in ((crowd_world.model, crowd_world.data, pose((0, 0, 1.0))),
                               (world.model, world.data, world.site_pose("robot/camera"))):  # fmt: skip
        with Camera(model) as cam:
            cam.update(data, mount)
            fast = cam.render_geom_ids()
            ref = cam.render_geom_ids_reference()
            counts = cam.geom_pixel_counts()
            keep = np.zeros(model.ngeom, dtype=bool)
            keep[np.unique(ref[ref >= 0])[::2]] = True
            iso = cam.render_isolated(keep)
            iso_counts = cam.geom_pixel_counts(keep)
            again = cam.render_geom_ids()  # the hidden geoms are restored
        np.testing.assert_array_equal(fast, ref)
        np.testing.assert_array_equal(counts, np.bincount(ref[ref >= 0], minlength=model.ngeom))
        np.testing.assert_array_equal(again, ref)
        assert np.all(keep[iso[iso >= 0]]) and np.all(iso[np.isin(ref, np.flatnonzero(keep))] >= 0)
        np.testing.assert_array_equal(iso_counts, np.bincount(iso[iso >= 0], minlength=model.ngeom))
        assert len(np.unique(ref)) > 4


def test_rgb_with_depth_equals_the_renderer_image(crowd_world):
    """render_rgb reads colour and depth from one render: the colour is mujoco.Renderer's, the depth that of the
    same scene rendered again in ID colours (the surfaces are the same whatever is painted on them)."""
    w = crowd_world
    with Camera(w.model) as cam:
        img = cam.render_rgb(w.data, pose((0, 0, 1.0)))
        ref = cam.render_rgb_reference(w.data, pose((0, 0, 1.0)))
        depth = cam.scene_depth.copy()
        seg_depth = np.empty_like(depth)
        ids = cam.render_segids(seg_depth)
        again = cam.render_segids()
    np.testing.assert_array_equal(img, ref)
    np.testing.assert_array_equal(ids, again)
    np.testing.assert_array_equal(seg_depth, depth)
    assert np.unique(depth[ids > 0]).size > 100 and np.all((depth >= 0) & (depth <= 1))


def test_tessellation_is_the_cameras_and_the_model_is_left_as_it_was():
    """The camera's context is built with its own tessellation (CameraConfig.num_slices / num_stacks) and
    off-screen size; the model's visual settings are restored after; MuJoCo's own 28 x 16 changes only the silhouettes
    of round parts; bad values are refused."""
    from simval.world import World, load_scenario

    world = World(load_scenario("default"), seed=0)
    q = world.model.vis.quality
    before = (q.numslices, q.numstacks, q.offsamples, world.model.vis.global_.offwidth)
    mount = world.site_pose("robot/camera")
    with (
        Camera(world.model) as fast,
        Camera(world.model, CameraConfig(num_slices=28, num_stacks=16)) as fine,
    ):
        a, b = fast.render_rgb(world.data, mount).astype(int), fine.render_rgb(world.data, mount).astype(int)
    assert (q.numslices, q.numstacks, q.offsamples, world.model.vis.global_.offwidth) == before
    changed = np.abs(a - b).max(axis=2) > 8
    assert 0 < changed.mean() < 0.01
    for bad in ({"num_slices": 2}, {"num_stacks": 1}):
        with pytest.raises(ValueError, match="num_slices / num_stacks"):
            Camera(world.model, CameraConfig(**bad))
