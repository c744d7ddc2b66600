"""World: determinism, geometry of the ground truth, model tables, robot kinematics, collisions, history."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from perception.core.boxes import points_in_boxes, transform_boxes
from perception.core.classes import ObjectClass
from simval.world import ROBOT_ID, STATIC_ID, DiffDrive, WheelchairConfig, World, load_scenario, mount_matrix
from simval.world.materials import REFLECTIVITY
from simval.world.scene import COLLISION_BIT


def run_hash(seed: int, frames: int = 30) -> tuple[str, np.ndarray]:
    world = World(load_scenario("default"), seed=seed)
    for _ in range(frames):
        world.step(0.1)
    truth = world.truth()
    return world.state_hash(), np.concatenate(
        [truth.boxes.ravel(), truth.boxes_world.ravel(), truth.velocities.ravel()]
    )


def test_same_seed_same_states_and_truth_other_seed_differs():
    h0, t0 = run_hash(0)
    h1, t1 = run_hash(0)
    h2, t2 = run_hash(1)
    assert h0 == h1
    assert t0.tobytes() == t1.tobytes()
    assert h0 != h2
    assert not np.array_equal(t0, t2)


def test_time_slicing_does_not_change_the_trajectory():
    """Frames of 0.1 s and LiDAR-like slices of 0.005 s give the same states (agents exactly up to rounding)."""
    a, b = World(load_scenario("default")), World(load_scenario("default"))
    for _ in range(20):
        a.step(0.1)
        for _ in range(20):
            b.step(0.005)
    assert a.time == pytest.approx(b.time, abs=1e-9)
    np.testing.assert_allclose(a.state.pos, b.state.pos, atol=1e-6)
    np.testing.assert_allclose([a.robot.x, a.robot.y, a.robot.yaw], [b.robot.x, b.robot.y, b.robot.yaw], atol=1e-4)


def test_lazy_contacts_reproduce_the_reference_stepping(scenario):
    """The lazy path (contacts only when something is within reach) against kinematics + collision of everything at
    every substep: same agent states, same collisions, same model poses."""
    sc = scenario(
        [
            {"class": "pedestrian", "behaviour": "walk", "count": 12, "spawn": {"center": [0, 0], "size": [16, 12]}},
            {"class": "pedestrian", "behaviour": "stand", "positions": [[-6.0, -4.9, 0.0], [-2.0, -2.2, 1.0]]},
        ],
        robot={"start": [-12.0, -9.0, 0.6], "goal": [5.0, 5.0], "command": [1.0, 0.0]},
    )
    lazy, ref = World(sc), World(sc, lazy_contacts=False)
    for _ in range(120):
        lazy.step(0.1)
        ref.step(0.1)
    np.testing.assert_allclose(lazy.state.pos, ref.state.pos, atol=1e-9)
    assert [(round(c.time, 6), c.other) for c in lazy.collisions] == [
        (round(c.time, 6), c.other) for c in ref.collisions
    ]
    assert len(ref.collisions) >= 1  # the chair drives through the standing pair: the comparison has content
    np.testing.assert_allclose(lazy.data.geom_xpos, ref.data.geom_xpos, atol=1e-9)


def geom_surface_points(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> np.ndarray:
    """Points on a primitive geom's surface (corners, poles, rims), in the world frame."""
    size, R, p, t = m.geom_size[g], d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], int(m.geom_type[g])
    if t in (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)):
        local = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * size
        if t == int(mujoco.mjtGeom.mjGEOM_ELLIPSOID):
            local = np.vstack([np.diag(size), -np.diag(size)])
    elif t == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        local = np.vstack([np.eye(3), -np.eye(3)]) * size[0]
    else:
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        ring = np.c_[np.cos(ang), np.sin(ang), np.zeros_like(ang)] * size[0]
        local = np.vstack([ring + [0, 0, size[1]], ring - [0, 0, size[1]]])
        if t == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            local = np.vstack([local, [[0, 0, size[1] + size[0]], [0, 0, -size[1] - size[0]]]])
    return p + local @ R.T


def test_boxes_enclose_every_proxy_geom(default_world):
    world = default_world
    m, d = world.model, world.data
    for _ in range(4):  # a few instants: walkers at different gait phases
        world.step(0.37)
        truth = world.truth()
        for a, info in enumerate(world.agents):
            geoms = np.flatnonzero(world.geom_agent_ids == info.track_id)
            assert len(geoms) >= 5
            pts = np.vstack([geom_surface_points(m, d, g) for g in geoms])
            grown = truth.boxes_world[a : a + 1].copy()
            grown[:, 3:6] += 2e-3  # 1 mm tolerance on every face
            assert points_in_boxes(pts, grown).all(), f"agent {info.track_id} ({info.cls.name}) leaves its box"


def test_box_sizes_are_in_the_class_ranges(default_world):
    for info in default_world.agents:
        l, w, h = info.size
        if info.cls is ObjectClass.PEDESTRIAN:
            assert 1.5 <= h <= 1.96 and 0.2 < l < 1.0 and 0.4 < w < 0.8
        elif info.cls is ObjectClass.CYCLIST:
            assert 1.6 <= l <= 1.91 and 0.4 < w < 0.8 and 1.4 < h < 1.95
        else:
            assert 3.8 <= l <= 4.91 and 1.6 <= w <= 1.96 and 1.4 <= h <= 1.71


def test_truth_frames_and_fields(default_world):
    world = default_world
    lidar = world.site_pose("robot/lidar")
    np.testing.assert_allclose(lidar, world.robot_pose() @ mount_matrix(world.wheelchair.lidar_mount), atol=1e-9)
    assert lidar[2, 3] == pytest.approx(world.wheelchair.lidar_mount[0][2])  # mast height above the ground
    truth = world.truth()
    n = len(world.agents)
    assert truth.boxes.shape == truth.boxes_world.shape == (n, 7) and truth.velocities.shape == (n, 3)
    np.testing.assert_allclose(transform_boxes(truth.boxes, lidar), truth.boxes_world, atol=1e-9)
    np.testing.assert_array_equal(truth.track_ids, [a.track_id for a in world.agents])
    np.testing.assert_array_equal(truth.labels, [int(a.cls) for a in world.agents])
    np.testing.assert_array_equal(truth.ego_pose, lidar)
    assert truth.timestamp == world.time
    assert np.all(np.abs(truth.boxes[:, 6]) <= np.pi)
    moving = np.hypot(truth.velocities[:, 0], truth.velocities[:, 1]) > 0.3  # headings follow velocity
    heading = np.arctan2(truth.velocities[moving, 1], truth.velocities[moving, 0])
    assert np.abs((truth.boxes_world[moving, 6] - heading + np.pi) % (2 * np.pi) - np.pi).max() < 0.6
    other = world.truth(ego_pose=np.eye(4))
    np.testing.assert_allclose(other.boxes, truth.boxes_world)


def test_model_tables(default_world):
    world = default_world
    m = world.model
    assert world.geom_agent_ids.shape == world.geom_reflectivity.shape == (m.ngeom,)
    for info in world.agents:
        body = m.body(info.body)
        assert info.body == f"agent_{info.track_id}/root" and body.mocapid[0] >= 0
        assert set(world.geom_agent_ids[m.geom_bodyid == body.id]) == {info.track_id}
    robot_geoms = world.geom_agent_ids == ROBOT_ID
    assert set(m.geom_bodyid[robot_geoms]) <= set(world.robot_body_ids)
    assert all(m.body(int(b)).name.startswith("robot/") for b in world.robot_body_ids)
    assert m.geom(int(np.flatnonzero(world.geom_agent_ids == STATIC_ID)[0])).name == "floor"
    assert np.all((world.geom_reflectivity >= 0) & (world.geom_reflectivity <= 1))
    tyre = [g for g in range(m.ngeom) if m.material(int(m.geom_matid[g])).name.endswith("/tyre")]
    assert tyre and np.all(world.geom_reflectivity[tyre] == REFLECTIVITY["tyre"])
    assert world.site_pose("robot/camera").shape == (4, 4)
    with pytest.raises(ValueError, match="robot/nothing"):
        world.site_pose("robot/nothing")


def test_camera_looks_along_the_camera_site_x_axis(default_world):
    world = default_world
    cam = world.model.camera("robot/camera").id
    site = world.site_pose("robot/camera")
    look = -world.data.cam_xmat[cam].reshape(3, 3)[:, 2]  # MuJoCo cameras look along -z
    np.testing.assert_allclose(look, site[:3, 0], atol=1e-9)
    np.testing.assert_allclose(world.data.cam_xpos[cam], site[:3, 3], atol=1e-9)


def test_diff_drive_limits_and_exact_arcs():
    cfg = WheelchairConfig()
    robot = DiffDrive(cfg)
    robot.set_command(10.0, -10.0)
    assert robot.command == (cfg.max_speed, -cfg.max_omega)
    robot.step(0.1)
    assert robot.v == pytest.approx(cfg.max_accel * 0.1) and robot.omega == pytest.approx(-cfg.max_alpha * 0.1)
    assert math.hypot(robot.x, robot.y) == pytest.approx(0.5 * cfg.max_accel * 0.1**2, rel=0.01)  # s = a t^2 / 2
    for _ in range(200):
        robot.step(0.01)
        assert abs(robot.v) <= cfg.max_speed + 1e-12 and abs(robot.omega) <= cfg.max_omega + 1e-12
    assert robot.v == pytest.approx(cfg.max_speed)
    robot.set_command(-5.0, 0.0)
    assert robot.command[0] == -cfg.max_reverse
    with pytest.raises(ValueError, match="finite"):
        robot.set_command(float("nan"), 0.0)
    # constant v, omega: a full circle returns to the start, with radius v / omega
    circle = DiffDrive(cfg, v=1.0, omega=0.5, command=(1.0, 0.5))
    far = 0.0
    for _ in range(1000):
        circle.step(2 * math.pi / 0.5 / 1000)
        far = max(far, math.hypot(circle.x, circle.y))
    assert math.hypot(circle.x, circle.y) < 1e-6
    assert far == pytest.approx(2 * 1.0 / 0.5, rel=1e-4)


def test_world_applies_robot_limits_and_pose(scenario):
    world = World(scenario([], robot={"start": [0.0, 0.0, 0.3], "goal": [5.0, 0.0]}))
    world.set_robot_command(5.0, 0.0)
    world.step(1.0)
    assert world.robot.v == pytest.approx(world.wheelchair.max_accel * 1.0, abs=1e-9)
    pose = world.robot_pose()
    assert np.hypot(pose[0, 3], pose[1, 3]) == pytest.approx(0.5 * world.wheelchair.max_accel, abs=0.01)
    assert math.atan2(pose[1, 0], pose[0, 0]) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="dt"):
        world.step(0.0)


def test_collisions_with_agents_and_static_geometry_are_reported_once(scenario):
    # the chair drives straight through a standing pedestrian and then into the west wall of building_east
    sc = scenario(
        [{"class": "pedestrian", "behaviour": "stand", "positions": [[22.0, 4.0, 0.0]]}],
        robot={"start": [19.0, 4.0, 0.0], "goal": [30.0, 4.0], "command": [1.2, 0.0]},
    )
    world = World(sc)
    for _ in range(100):
        world.step(0.1)
    others = [c.other for c in world.collisions]
    assert others[0] == world.agents[0].track_id
    assert "building_east" in others
    assert others.count("building_east") == 1 and others.count(world.agents[0].track_id) == 1
    first = world.collisions[0]
    # first contact when the footprints meet: front of the chair at the pedestrian's back
    assert 0.5 < first.time < 3.5 and first.robot_geom.startswith("robot/")


def test_history_is_sampled_at_every_frame(default_world):
    world = World(load_scenario("default"))
    for _ in range(7):
        world.step(0.1)
    history = world.history
    assert set(history) == {a.track_id for a in world.agents}
    h = history[world.agents[0].track_id]
    assert h.shape == (8, 4)
    np.testing.assert_allclose(h[:, 0], np.arange(8) * 0.1, atol=1e-9)
    truth = world.truth()
    np.testing.assert_allclose(h[-1, 1:], truth.boxes_world[0, [0, 1, 6]])
    assert world.robot_history.shape == (8, 4)


def test_agent_geoms_only_collide_with_the_robot(default_world):
    m = default_world.model
    agents = default_world.geom_agent_ids >= 0
    robot = default_world.geom_agent_ids == ROBOT_ID
    assert np.all(m.geom_contype[agents] == 0)
    assert np.all(m.geom_contype[robot] == COLLISION_BIT) and np.all(m.geom_conaffinity[robot] == 0)


def test_positions_outside_the_map_are_rejected(scenario):
    bad = [
        ({"start": [50.0, 0.0, 0.0], "goal": [0.0, 0.0]}, [], "robot.start", "[50.0, 0.0]"),
        (
            None,
            [
                {
                    "class": "pedestrian",
                    "behaviour": "walk",
                    "count": 2,
                    "spawn": {"center": [30.0, 0.0], "size": [20.0, 4.0]},
                }
            ],
            "agents[0].spawn",
            "[40.0, -2.0]",
        ),
        (
            None,
            [{"class": "cyclist", "behaviour": "path", "count": 1, "path": [[0.0, 0.0], [0.0, 90.0]]}],
            "agents[0].path",
            "[0.0, 90.0]",
        ),
    ]
    for robot, agents, field, value in bad:
        with pytest.raises(ValueError) as err:
            World(scenario(agents, robot=robot))
        message = str(err.value)
        assert "test scenario" in message and field in message and value in message and "campus" in message
