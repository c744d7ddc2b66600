import numpy as np
import pytest
from sensor_scenes import pose

from perception.core.boxes import points_in_boxes
from perception.core.types import Truth
from simval.sensors.camera import Camera, CameraConfig, ImageNoise
from simval.sensors.lidar import NO_NOISE, Lidar, LidarConfig
from simval.sensors.visibility import (
    VisibilityConfig,
    camera_visibility,
    camera_visibility_reference,
    group_disjoint,
    lidar_point_counts,
    occlusion_levels,
    screen_rects,
)

TRACKS = np.array([1, 2, 3, 4])
D435I_W, D435I_H = 640, 480  # the default camera (CameraConfig().intrinsics)


def test_visibility_truth_of_a_crowd(crowd_world):
    """a1 in full view, a2 partly behind a1, a3 behind the wall, a4 beside the robot outside the camera's view."""
    w = crowd_world
    lidar_pose, cam_mount = pose((0.0, 0.0, 1.2)), pose((0.0, 0.0, 1.0))
    sweep = Lidar(LidarConfig(noise=NO_NOISE)).sweep(w.scene(), lambda: lidar_pose, np.random.default_rng(0))
    truth = Truth(track_ids=TRACKS)
    truth.num_points = lidar_point_counts(sweep.agent_ids, TRACKS)
    with Camera(w.model) as cam:
        visible_px, unoccluded_px, frac, px_boxes = camera_visibility(cam, w.data, cam_mount, w.geom_agent_ids, TRACKS)
        full = cam.render_geom_ids(w.data, cam_mount)
    truth.visible = frac
    truth.occlusion = occlusion_levels(frac, unoccluded_px > 0, truth.num_points)

    # exact LiDAR counts: the hit ids, which equal the points inside the (slightly grown) agent boxes
    boxes = np.array([[5.0, 0.0, 0.9], [8.0, 0.55, 0.9], [9.0, -4.0, 0.9], [4.0, 3.0, 0.9]])
    boxes_lidar = np.c_[boxes - lidar_pose[:3, 3], np.full((4, 3), [0.62, 0.62, 1.82]), np.zeros(4)]
    inside = points_in_boxes(sweep.points, boxes_lidar).sum(axis=0)
    np.testing.assert_array_equal(truth.num_points, inside)
    assert truth.num_points[0] > 50 and truth.num_points[1] > 5 and truth.num_points[2] == 0

    assert frac[0] > 0.99 and 0.45 < frac[1] < 0.75 and frac[2] == 0.0 and frac[3] == 0.0
    assert visible_px[2] == 0 and unoccluded_px[2] > 50  # in view but hidden
    assert unoccluded_px[3] == 0  # out of view
    for i in range(4):  # visible pixels are those of the full segmentation render, and so is their extent
        mask = np.isin(full, np.nonzero(w.geom_agent_ids == TRACKS[i])[0])
        assert visible_px[i] == mask.sum()
        if mask.any():
            rows, cols = np.nonzero(mask)
            np.testing.assert_array_equal(px_boxes[i], [cols.min(), rows.min(), cols.max(), rows.max()])
        else:
            assert np.isnan(px_boxes[i]).all()
    assert np.isnan(px_boxes[2:]).all() and np.isfinite(px_boxes[:2]).all()  # hidden and out of view: no box
    np.testing.assert_array_equal(truth.occlusion, [0, 1, 2, 0])
    np.testing.assert_array_equal(truth.unseen, [False, False, True, False])  # flagged, still present


def test_groups_never_hold_overlapping_rectangles(crowd_world):
    w = crowd_world
    with Camera(w.model) as cam:
        rects = screen_rects(cam, w.data, pose((0, 0, 1.0)), w.geom_agent_ids, TRACKS)
    assert np.all(rects[:3, 0] >= 0)  # a4's bounding spheres reach into the image edge: conservative is fine
    behind = screen_rects(cam, w.data, pose((0, 0, 1.0), yaw=np.pi), w.geom_agent_ids, TRACKS)
    assert np.all(behind[:3] == -1)  # looking backwards: agents ahead are off-screen
    groups = group_disjoint(rects)
    assert sorted(i for g in groups for i in g) == [i for i in range(4) if rects[i, 0] >= 0]
    assert any(0 in g and 1 not in g for g in groups)  # a1 and a2 overlap on screen
    rng = np.random.default_rng(0)
    r = rng.uniform(0, 600, (40, 2))
    rects = np.c_[r, r + rng.uniform(5, 120, (40, 2))]
    for g in group_disjoint(rects):
        for i in g:
            for j in g:
                if i < j:
                    a, b = rects[i], rects[j]
                    assert a[2] < b[0] or b[2] < a[0] or a[3] < b[1] or b[3] < a[1]


def test_occlusion_levels_and_bad_config():
    frac = np.array([1.0, 0.8, 0.79, 0.4, 0.39, 0.0, 0.0])
    in_view = np.array([1, 1, 1, 1, 1, 0, 0], dtype=bool)
    pts = np.array([0, 0, 0, 0, 0, 3, 0])
    np.testing.assert_array_equal(occlusion_levels(frac, in_view, pts), [0, 0, 1, 1, 2, 0, 2])
    with pytest.raises(ValueError, match="partial <= full"):
        VisibilityConfig(full=0.3, partial=0.5)


def test_depth_visibility_equals_the_segmentation_reference(crowd_world):
    """The fast visible counts (isolation pixels at the RGB render's depth) against the reference (a segmentation
    render of the full scene), on the test scene and on frames of the default campus scenario. Unoccluded counts come
    from the same renders and must be equal; visible counts may differ only where another surface has exactly the
    agent's depth at a pixel (a tie the reference's draw order settles): allowed 0.5% of the agent's pixels, measured
    0 on 80 generated frames (1,750 boxes) of six suites."""
    from simval.world import World, load_scenario

    world = World(load_scenario("default"), seed=0)
    checked = 0
    with Camera(world.model) as cam_world, Camera(crowd_world.model) as cam_crowd:
        for step in range(4):  # the test scene, then the campus scenario at 0.5, 1.0 and 1.5 s
            if step == 0:
                cam, w, gids, tracks, mount = (
                    cam_crowd,
                    crowd_world,
                    crowd_world.geom_agent_ids,
                    TRACKS,
                    pose((0, 0, 1)),
                )
            else:
                world.step(0.5)
                cam, w, gids, mount = cam_world, world, world.geom_agent_ids, world.site_pose("robot/camera")
                tracks = world.truth(world.site_pose("robot/lidar")).track_ids
            cam.render_rgb(w.data, mount)
            vis, unocc, frac, boxes = camera_visibility(cam, w.data, mount, gids, tracks, cam.scene_depth)
            vis_ref, unocc_ref, frac_ref, boxes_ref = camera_visibility_reference(cam, w.data, mount, gids, tracks)
            np.testing.assert_array_equal(unocc, unocc_ref)
            np.testing.assert_array_equal(boxes, boxes_ref)  # NaN where nothing is visible, in both
            assert np.all(np.abs(vis - vis_ref) <= 0.005 * unocc_ref)
            np.testing.assert_allclose(frac, frac_ref, atol=0.005, rtol=0)
            assert np.all(vis <= unocc)
            checked += int((unocc_ref > 0).sum())
    assert checked >= 10  # agents in view, partly hidden ones among them (the crowd scene's a2, a3)


def test_depth_visibility_bad_input_and_msaa_fallback(crowd_world):
    w, mount = crowd_world, pose((0.0, 0.0, 1.0))
    keep = np.isin(w.geom_agent_ids, TRACKS)
    with Camera(w.model) as cam:
        cam.render_rgb(w.data, mount)
        with pytest.raises(ValueError, match=r"scene_depth has shape \(48, 64\)"):
            cam.geom_pixel_counts_in_front(keep, np.zeros((48, 64), dtype=np.float32))
    with Camera(w.model, CameraConfig(noise=ImageNoise(read_sigma=3.0))) as cam:  # no RGB image needed, no rng
        got = camera_visibility(cam, w.data, mount, w.geom_agent_ids, TRACKS)
        ref = camera_visibility_reference(cam, w.data, mount, w.geom_agent_ids, TRACKS)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    with Camera(w.model, CameraConfig(msaa_samples=4)) as cam:  # blended depths and ID colours: the reference is used
        with pytest.raises(ValueError, match="msaa_samples = 0"):
            cam.geom_pixel_counts_in_front(keep, cam.scene_depth)
        got = camera_visibility(cam, w.data, mount, w.geom_agent_ids, TRACKS)
        ref = camera_visibility_reference(cam, w.data, mount, w.geom_agent_ids, TRACKS)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    assert got[2][0] > 0.9 and got[2][2] == 0.0  # a1 in view, a3 hidden behind the wall


def test_region_readback_equals_the_whole_image(crowd_world):
    """``camera_visibility`` reads back and scans only each agent's screen rectangle of an isolation render; the
    whole image scanned (``rects=None``) gives the same pixel counts and extents, bit for bit, on the test scene and
    campus frames (where neighbours' integer regions touch: each region counts its own agent only)."""
    checked = touching = 0
    with Camera(crowd_world.model) as cam_crowd:
        cam_crowd.render_rgb(crowd_world.data, pose((0, 0, 1)))
        _compare_regions(cam_crowd, crowd_world, pose((0, 0, 1)), TRACKS)
        from simval.world import World, load_scenario

        world = World(load_scenario("default"), seed=0)
        with Camera(world.model) as cam:
            for _ in range(6):
                world.step(0.5)
                mount = world.site_pose("robot/camera")
                tracks = world.truth(world.site_pose("robot/lidar")).track_ids
                cam.render_rgb(world.data, mount)
                c, t = _compare_regions(cam, world, mount, tracks)
                checked, touching = checked + c, touching + t
    assert checked >= 20 and touching >= 1


def _compare_regions(cam, w, mount, tracks) -> tuple[int, int]:
    gids = np.asarray(w.geom_agent_ids)
    rects = screen_rects(cam, w.data, mount, gids, tracks)
    checked = touching = 0
    for grp in group_disjoint(rects):
        keep = np.isin(gids, tracks[grp])
        own = [np.flatnonzero(gids == tracks[j]) for j in grp]
        whole = cam.geom_pixel_counts_in_front(keep, cam.scene_depth)
        parts = cam.geom_pixel_counts_in_front(keep, cam.scene_depth, rects[grp], own)
        for a, b in zip(whole, parts, strict=True):
            np.testing.assert_array_equal(a, b)
        checked += int((whole[0][keep] > 0).sum())
        r = rects[grp]  # integer regions (floor / ceil) of two rectangles of the group that overlap
        lo, hi = np.floor(r[:, :2]), np.ceil(r[:, 2:])
        for i in range(len(r)):
            for j in range(i + 1, len(r)):
                touching += bool(np.all(np.maximum(lo[i], lo[j]) <= np.minimum(hi[i], hi[j])))
    with pytest.raises(ValueError, match="rect_geoms"):
        cam.geom_pixel_counts_in_front(np.ones(cam.model.ngeom, bool), cam.scene_depth, rects[:1], None)
    return checked, touching


def test_lidar_visibility_candidates_equal_casting_every_ray():
    """The LiDAR-visible counts cast only the rays passing an agent's bounding sphere at each slice of a motion-
    distorted sweep; casting every ray of every slice against each agent alone gives the same counts."""
    from simval.sensors.rig import SensorRig, SensorRigConfig
    from simval.sensors.visibility import lidar_visibility, lidar_visibility_reference, point_rays
    from simval.world import World, load_scenario

    world = World(load_scenario("default"), seed=0)
    world.step(1.0)
    with SensorRig(world, SensorRigConfig(camera=None)) as rig:
        sweep = rig.sweep(world, np.random.default_rng(0))
        truth = world.truth(sweep.ref_pose)
        _, slices = rig._last_slices
        assert len(slices.poses) > 1  # the sweep is cast in slices while the world moves
        near = np.argsort(np.hypot(truth.boxes[:, 0], truth.boxes[:, 1]))[:8]
        tracks = truth.track_ids[near]
        ray_agent = np.full(rig.lidar.num_rays, -1, dtype=np.int64)
        ray_agent[point_rays(rig.lidar, sweep.rings, sweep.points[:, 4])] = sweep.agent_ids
        args = (rig.caster, rig.lidar, slices, ray_agent, world.geom_agent_ids)
        fast = lidar_visibility(*args, tracks)
        ref = lidar_visibility_reference(*args, tracks)
    for a, b in zip(fast, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    assert (ref[1] > 0).sum() >= 4 and (ref[0] < ref[1]).any()  # rays reach most; some are partly hidden


def test_screen_rects_of_all_agents_at_once_equal_the_loop(crowd_world):
    """``screen_rects`` projects every agent's geom corners at once; the per-agent loop is its reference: in view,
    straddling the camera plane (full image), behind the camera and off-screen (-1), on campus frames too."""
    from simval.sensors.visibility import screen_rects_reference
    from simval.world import World, load_scenario

    world = World(load_scenario("default"), seed=0)
    cases = []
    with Camera(crowd_world.model) as cam:
        for mount in (pose((0, 0, 1.0)), pose((0, 0, 1.0), yaw=np.pi), pose((4.0, 3.0, 1.0), yaw=np.pi / 2)):
            cases.append(
                (screen_rects(cam, crowd_world.data, mount, crowd_world.geom_agent_ids, TRACKS),
                 screen_rects_reference(cam, crowd_world.data, mount, crowd_world.geom_agent_ids, TRACKS))
            )  # fmt: skip
    with Camera(world.model) as cam:
        for _ in range(3):
            world.step(0.5)
            mount, tracks = world.site_pose("robot/camera"), world.truth(world.site_pose("robot/lidar")).track_ids
            args = (cam, world.data, mount, world.geom_agent_ids, np.r_[tracks, 10**6])  # an id without geoms
            cases.append((screen_rects(*args), screen_rects_reference(*args)))
    for fast, ref in cases:
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)
    every = np.concatenate([ref for _, ref in cases])
    assert (every[:, 0] == -1).any() and (every[:, 0] >= 0).any()
    assert ((every[:, 2] - every[:, 0] == D435I_W - 1) & (every[:, 3] - every[:, 1] == D435I_H - 1)).any()
