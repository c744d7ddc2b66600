"""Truth fields for scoring by visibility class: truncation in the camera image, LiDAR-visible fraction, and their
round trip through the native format (older sequences read as "unknown")."""

import json
import warnings
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from sensor_scenes import SceneWorld, add_agent, ground_spec

from perception.core.boxes import transform_boxes
from perception.core.types import CameraCalib, Frame, Truth
from perception.data.native import NativeSequence, truth_from_json, truth_to_json
from simval.bench.detection import visibility_groups
from simval.io.kitti_export import Box2D, KittiExportConfig, box_truncation, camera_objects
from simval.io.native import write_sequence
from simval.sensors.camera import D435I_640
from simval.sensors.lidar import LidarConfig
from simval.sensors.rig import SensorRig, SensorRigConfig

K, W, H = D435I_640.K, D435I_640.width, D435I_640.height


class RigWorld(SceneWorld):
    """A ``SceneWorld`` with a mocap robot carrying the LiDAR (1.2 m up) and camera (1.0 m up) sites, looking along
    +x, and the rest of what ``SensorRig`` needs of a world. Agents: name -> (track id, half sizes)."""

    def __init__(self, spec: mujoco.MjSpec, agents: dict[str, tuple[int, tuple]], velocities=None):
        robot = spec.worldbody.add_body(name="robot/base", mocap=True)
        robot.add_site(name="robot/lidar", pos=[0.0, 0.0, 1.2])
        robot.add_site(name="robot/camera", pos=[0.0, 0.0, 1.0])
        super().__init__(spec, {n: tid for n, (tid, _) in agents.items()}, velocities)
        self.agents = agents
        self.robot_body_ids = np.array([self.model.body("robot/base").id])

    def step(self, dt: float, command=None) -> None:
        self.advance(dt)

    def site_pose(self, name: str) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.site(name).xmat.reshape(3, 3)
        T[:3, 3] = self.data.site(name).xpos
        return T

    def truth(self, ego_pose: np.ndarray) -> Truth:
        names = list(self.agents)
        bw = np.zeros((len(names), 7))
        for i, n in enumerate(names):
            bw[i, :3] = self.data.body(n).xpos
            bw[i, 3:6] = 2 * np.asarray(self.agents[n][1])
        return Truth(
            boxes=transform_boxes(bw, np.linalg.inv(ego_pose)),
            labels=np.zeros(len(names), dtype=np.int64),
            track_ids=np.array([self.agents[n][0] for n in names], dtype=np.int64),
            boxes_world=bw,
            velocities=np.zeros((len(names), 3)),
            ego_pose=ego_pose,
            timestamp=self.time,
        )


HALF = (0.5, 0.5, 0.9)  # half sizes of a 1 x 1 x 1.8 m box agent


def walled_world() -> RigWorld:
    """Box agents 6 m ahead: "lone" in the open, "half" with a wall hiding its y < 0 half (the wall's edge on the
    LiDAR's line of sight through the agent's centre), "hidden" behind a wall, "far" beyond the LiDAR's range."""
    spec = ground_spec(300.0)
    add_agent(spec, "lone", (6.0, 8.0, 0.9), HALF)
    add_agent(spec, "half", (6.0, 0.0, 0.9), HALF)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[3.0, -1.0, 1.5], size=[0.05, 1.0, 1.5])
    add_agent(spec, "hidden", (6.0, -8.0, 0.9), HALF)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[3.0, -4.0, 1.5], size=[0.05, 1.5, 1.5])
    add_agent(spec, "far", (200.0, 0.0, 0.9), HALF)
    agents = {"lone": (1, HALF), "half": (2, HALF), "hidden": (3, HALF), "far": (4, HALF)}
    return RigWorld(spec, agents)


# ---------------------------------------------------------------------------------------------------------------------
# truncation


def test_truncation_inside_half_outside_and_behind():
    """Camera optical frame = box frame. A thin box (1 mm deep) projects to a rectangle centred on its centre's pixel:
    centred on the right image border, half of it is outside."""
    z = 10.0
    u_border = W - 1.0
    x_half = (u_border - K[0, 2]) * z / K[0, 0]  # the centre projects onto the border
    boxes = np.array(
        [
            [0.0, 0.0, z, 1.0, 1.0, 1.0, 0.0],  # in front, inside
            [x_half, 0.0, z, 1.0, 1.0, 1e-3, 0.0],  # h (along z, the depth) 1 mm: a rectangle, half outside
            [0.0, 0.0, -5.0, 1.0, 1.0, 1.0, 0.0],  # behind the camera
            [1000.0, 0.0, z, 1.0, 1.0, 1.0, 0.0],  # in front, off the image
        ]
    )
    t = box_truncation(boxes, np.eye(4), K, W, H)
    assert t[0] == 0.0 and t[2] == 1.0 and t[3] == 1.0
    assert t[1] == pytest.approx(0.5, abs=1e-4)  # 1e-4: the 1 mm depth makes the front face 1e-4 wider


def test_truncation_shortcuts_equal_the_polygon_path():
    """``box_truncation`` answers boxes inside the image (0) and behind the camera or beyond a border (1) without
    polygons; 2,000 random boxes around the camera (inside, straddling borders and the near plane, behind, flat)
    give the reference's values exactly."""
    from simval.io.kitti_export import box_truncation_reference

    rng = np.random.default_rng(5)
    n = 2000
    boxes = np.c_[
        rng.uniform(-15, 15, n), rng.uniform(-4, 4, n), rng.uniform(-3, 30, n),
        rng.uniform(0.1, 5, (n, 3)), rng.uniform(-np.pi, np.pi, n),
    ]  # fmt: skip
    boxes[:50, 5] = 0.0  # flat boxes: no area
    fast = box_truncation(boxes, np.eye(4), K, W, H)
    ref = box_truncation_reference(boxes, np.eye(4), K, W, H)
    np.testing.assert_array_equal(fast, ref)
    assert (ref == 0).sum() > 100 and (ref == 1).sum() > 100 and ((ref > 0) & (ref < 1)).sum() > 100


def test_kitti_export_takes_the_truth_truncation():
    calib = CameraCalib(intrinsics=K, lidar2cam=np.eye(4), width=W, height=H)
    x_edge = (W - 1 - K[0, 2]) * 10.0 / K[0, 0]
    boxes = np.array([[0.0, 0.0, 10.0, 1.0, 1.0, 1.0, 0.0], [x_edge, 0.0, 10.0, 1.0, 1.0, 1.0, 0.0]])
    truth = Truth(boxes=boxes, labels=np.zeros(2, np.int64), track_ids=np.arange(2), num_points=np.full(2, 9))
    computed = camera_objects(truth, calib).truncation  # truncation unknown (NaN): computed from the calibration
    np.testing.assert_array_equal(computed, box_truncation(boxes, calib.lidar2cam, K, W, H))
    assert 0 < computed[1] < 1
    truth.truncation = np.array([0.0, 0.25])
    np.testing.assert_array_equal(camera_objects(truth, calib).truncation, [0.0, 0.25])


def test_rig_fills_truncation_from_the_image():
    spec = ground_spec()
    add_agent(spec, "ahead", (6.0, 0.0, 0.9), HALF)
    add_agent(spec, "edge", (6.0, -6.0 * (W - 1 - K[0, 2]) / K[0, 0], 0.9), HALF)  # on the image's right border
    add_agent(spec, "behind", (-6.0, 0.0, 0.9), HALF)
    world = RigWorld(spec, {"ahead": (1, HALF), "edge": (2, HALF), "behind": (3, HALF)})
    with SensorRig(world, SensorRigConfig(noise=False, lidar=LidarConfig(slices=1))) as rig:
        frame, truth = rig.capture(world)
    cam = frame.cameras[0]
    expect = box_truncation(truth.boxes, cam.lidar2cam, cam.intrinsics, cam.width, cam.height)
    np.testing.assert_allclose(truth.truncation, expect, atol=1e-9)
    assert truth.truncation[0] == 0.0 and 0.05 < truth.truncation[1] < 0.95 and truth.truncation[2] == 1.0


def test_rig_fills_pixel_boxes_and_the_kitti_export_labels_them():
    """Truth.bbox2d is the tight extent of the agent's visible pixels. A box agent in the open renders exactly its
    3-D box, so its pixel box equals the silhouette box to a pixel; one whose right half (y < 0) is hidden by a wall
    ends at the image column of the wall's edge; one behind a wall has no pixel box. The KITTI export labels the pixel
    boxes by default, the silhouettes on request, and falls back to the silhouette for the hidden one."""
    spec = ground_spec()
    add_agent(spec, "open", (8.0, 2.0, 0.9), HALF)
    add_agent(spec, "cut", (6.0, 0.0, 0.9), HALF)
    # the wall's edge at y = 0 on x = 3: the camera's line of sight through the agent's centre (camera 1 m up)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[3.0, -0.5, 1.5], size=[0.02, 0.5, 1.5])
    add_agent(spec, "hidden", (7.0, -3.5, 0.9), HALF)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[4.0, -2.0, 1.5], size=[0.05, 0.6, 1.5])
    world = RigWorld(spec, {"open": (1, HALF), "cut": (2, HALF), "hidden": (3, HALF)})
    with SensorRig(world, SensorRigConfig(noise=False, lidar=LidarConfig(slices=1))) as rig:
        frame, truth = rig.capture(world)
    calib = frame.cameras[0]
    truth.num_points = np.full(3, 10)  # every one labelled (the hidden one may have no LiDAR return)
    sil = camera_objects(truth, calib, KittiExportConfig(box2d=Box2D.SILHOUETTE))
    assert list(sil.index) == [0, 1, 2]
    box = truth.bbox2d
    assert np.isfinite(box[:2]).all() and np.isnan(box[2]).all() and truth.visible[2] == 0.0
    np.testing.assert_allclose(box[0], sil.bbox2d[0], atol=1.0)  # in the open: the rendered box is the 3-D box
    assert abs(box[1, 0] - sil.bbox2d[1, 0]) <= 1.0 and abs(box[1, 1] - sil.bbox2d[1, 1]) <= 1.0
    assert abs(box[1, 2] - calib.intrinsics[0, 2]) <= 1.5  # cut at the wall's edge: the principal column
    assert box[1, 2] < sil.bbox2d[1, 2] - 40
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the hidden one has no visible pixel: the silhouette, without a warning
        objs = camera_objects(truth, calib)
    np.testing.assert_array_equal(objs.bbox2d[:2], box[:2])
    np.testing.assert_array_equal(objs.bbox2d[2], sil.bbox2d[2])
    old = replace(truth, bbox2d=np.zeros((0, 4)))  # as read from data written before the field
    old.__post_init__()
    with pytest.warns(UserWarning, match=r"2 visible object\(s\) have no pixel box"):
        np.testing.assert_array_equal(camera_objects(old, calib).bbox2d, sil.bbox2d)


# ---------------------------------------------------------------------------------------------------------------------
# LiDAR visibility


@pytest.fixture(scope="module")
def walled_truth():
    world = walled_world()
    with SensorRig(world, SensorRigConfig(noise=False, camera=None)) as rig:
        _, truth = rig.capture(world)
    return truth


def test_lidar_visible_lone_half_hidden_and_out_of_range(walled_truth):
    t = walled_truth
    assert t.lidar_rays[0] > 100 and t.lidar_visible[0] == 1.0  # nothing in front: every ray through it returns
    # the wall's edge splits the agent's front face in two: about 52 azimuth columns cross it, one column is 2%
    assert t.lidar_rays[1] > 100 and t.lidar_visible[1] == pytest.approx(0.5, abs=0.04)
    assert t.lidar_rays[2] > 100 and t.lidar_visible[2] == 0.0 and t.num_points[2] == 0  # fully hidden
    assert t.lidar_rays[3] == 0 and t.lidar_visible[3] == 0.0  # no ray reaches it: 0 with lidar_rays = 0
    assert np.all(t.num_points <= t.lidar_rays)


def test_lidar_visible_is_unknown_for_a_foreign_sweep():
    world = walled_world()
    with SensorRig(world, SensorRigConfig(noise=False, camera=None)) as rig:
        sweep = rig.sweep(world, np.random.default_rng(0))
        rig.sweep(world, np.random.default_rng(1))  # another sweep since: the casting instants are not sweep's
        truth = world.truth(sweep.ref_pose)
        rig.fill_visibility(truth, sweep, world)
    assert np.all(np.isnan(truth.lidar_visible)) and np.all(truth.lidar_rays == -1)
    assert np.all(np.isnan(truth.truncation))  # no camera: unknown


def test_old_truth_constructors_get_unknown_values():
    t = Truth(boxes=np.zeros((3, 7)))
    assert np.all(np.isnan(t.truncation)) and np.all(np.isnan(t.lidar_visible)) and np.all(t.lidar_rays == -1)
    assert t.camera_time_offset == 0.0 and len(Truth().truncation) == 0


# ---------------------------------------------------------------------------------------------------------------------
# native format


def _pair(truth: Truth, time_offset: float) -> tuple[Frame, Truth]:
    calib = CameraCalib(intrinsics=K, lidar2cam=np.eye(4), width=8, height=6, time_offset=time_offset)
    frame = Frame(points=np.zeros((3, 5), np.float32), images=[np.zeros((6, 8, 3), np.uint8)], cameras=[calib])
    return frame, truth


def _truth(n: int) -> Truth:
    return Truth(
        boxes=np.arange(7.0 * n).reshape(n, 7),
        labels=np.zeros(n, np.int64),
        track_ids=np.arange(n),
        boxes_world=np.zeros((n, 7)),
        velocities=np.zeros((n, 3)),
        num_points=np.full(n, 5),
        visible=np.full(n, 0.5),
        occlusion=np.ones(n, np.int64),
    )


def test_native_round_trip_of_the_new_fields(tmp_path):
    a = _truth(3)
    a.truncation, a.lidar_visible = np.array([0.0, 0.1234567890123, 1.0]), np.array([1.0, np.nan, 0.0])
    a.lidar_rays, a.camera_time_offset = np.array([12, 0, -1]), -0.0371
    a.bbox2d = np.array([[3.0, 4.0, 117.0, 230.0], [np.nan] * 4, [0.0, 0.0, 639.0, 479.0]])
    b = _truth(2)
    write_sequence(tmp_path / "s", [_pair(a, -0.04), _pair(b, 0.0)])
    seq = NativeSequence(tmp_path / "s")
    ra, rb = seq.truth(0), seq.truth(1)
    np.testing.assert_array_equal(ra.truncation, a.truncation)
    np.testing.assert_array_equal(ra.lidar_visible, a.lidar_visible)  # NaN (unknown) written as null
    np.testing.assert_array_equal(ra.lidar_rays, a.lidar_rays)
    np.testing.assert_array_equal(ra.bbox2d, a.bbox2d)
    assert rb.bbox2d.shape == (2, 4) and np.isnan(rb.bbox2d).all()
    assert ra.camera_time_offset == -0.0371 and rb.camera_time_offset == 0.0
    assert np.all(np.isnan(rb.truncation)) and np.all(rb.lidar_rays == -1)
    assert seq.frame(0).cameras[0].time_offset == -0.04 and seq.frame(1).cameras[0].time_offset == 0.0
    line = (tmp_path / "s" / "truth.jsonl").read_text().splitlines()[0]
    assert '"lidar_visible":[1.0,null,0.0]' in line and "NaN" not in line


def test_native_sequence_written_before_the_fields_reads_unknown(tmp_path):
    write_sequence(tmp_path / "s", [_pair(_truth(2), -0.02)])
    root = tmp_path / "s"
    lines = [json.loads(x) for x in (root / "truth.jsonl").read_text().splitlines()]
    for d in lines:  # as written before the fields existed
        for k in ("truncation", "lidar_visible", "lidar_rays", "bbox2d", "camera_time_offset"):
            del d[k]
    (root / "truth.jsonl").write_text("\n".join(json.dumps(d) for d in lines) + "\n")
    poses = json.loads((root / "poses.json").read_text())
    for f in poses["frames"]:
        del f["camera_time_offsets"]
    (root / "poses.json").write_text(json.dumps(poses))
    seq = NativeSequence(root)
    t = seq.truth(0)
    assert np.all(np.isnan(t.truncation)) and np.all(np.isnan(t.lidar_visible)) and np.all(t.lidar_rays == -1)
    assert t.camera_time_offset == 0.0 and seq.frame(0).cameras[0].time_offset == 0.0
    assert t.bbox2d.shape == (2, 4) and np.isnan(t.bbox2d).all()
    assert not visibility_groups([t])["lidar_visible_0.66-1"].any()  # unknown: in no bin


def test_native_rejects_bad_visibility_values():
    d = json.loads(json.dumps(truth_to_json(0, _truth(1))))
    d["lidar_visible"] = [1.5]
    with pytest.raises(ValueError, match=r"lidar_visible.*outside"):
        truth_from_json(d, np.eye(4), "truth.jsonl:1")
    d["lidar_visible"], d["lidar_rays"] = [0.5], [None]
    with pytest.raises(ValueError, match="lidar_rays"):
        truth_from_json(d, np.eye(4), "truth.jsonl:1")
    d["lidar_rays"], d["bbox2d"] = [3], [[1.0, 2.0, 3.0]]
    with pytest.raises(ValueError, match=r"field 'bbox2d' has shape \(1, 3\), expected \(1, 4\)"):
        truth_from_json(d, np.eye(4), "truth.jsonl:1")
    d["bbox2d"] = [[1.0, -2.0, 3.0, 4.0]]
    with pytest.raises(ValueError, match=r"'bbox2d'\[0\] = \[1.0, -2.0, 3.0, 4.0\] lies outside"):
        truth_from_json(d, np.eye(4), "truth.jsonl:1")


# ---------------------------------------------------------------------------------------------------------------------
# scoring splits


def test_visibility_groups_bin_the_truth():
    t = _truth(6)
    t.lidar_visible = np.array([0.0, 0.32, 0.33, 0.7, 1.0, np.nan])
    t.truncation = np.array([0.0, 0.15, 0.49, 0.5, 1.0, np.nan])
    g = visibility_groups([t, Truth()])
    np.testing.assert_array_equal(g["lidar_visible_0-0.33"], [1, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(g["lidar_visible_0.33-0.66"], [0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(g["lidar_visible_0.66-1"], [0, 0, 0, 1, 1, 0])
    np.testing.assert_array_equal(g["truncation_0-0.15"], [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(g["truncation_0.15-0.5"], [0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(g["truncation_0.5-1"], [0, 0, 0, 1, 0, 0])
    np.testing.assert_array_equal(g["truncation_out"], [0, 0, 0, 0, 1, 0])


def test_truth_select_keeps_every_row_field_aligned():
    t = _truth(4)
    t.lidar_visible = np.array([0.1, 0.2, 0.3, 0.4])
    s = t.select(np.array([True, False, True, False]))
    assert len(s) == 2 and np.all(s.lidar_rays == -1) and np.all(np.isnan(s.truncation))
    assert s.bbox2d.shape == (2, 4)
    np.testing.assert_array_equal(s.lidar_visible, [0.1, 0.3])
    np.testing.assert_array_equal(s.track_ids, [0, 2])
