import mujoco
import numpy as np
import pytest
from sensor_scenes import SceneWorld, add_agent, ground_spec

from simval.sensors.raycast import RaycastScene, SplitCaster, cast_rays


def _busy_world() -> SceneWorld:
    """Static shapes (some in child bodies, one transparent, one in a hidden group) and articulated mocap agents."""
    spec = ground_spec()
    g = mujoco.mjtGeom
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[0.2, 3.0, 1.5], pos=[6, 0, 1.5], euler=[0, 0, 0.3])
    spec.worldbody.add_geom(type=g.mjGEOM_CYLINDER, size=[0.3, 2.0, 0], pos=[-3, 4, 2])
    spec.worldbody.add_geom(type=g.mjGEOM_SPHERE, size=[0.5, 0, 0], pos=[0, -5, 1], rgba=[1, 1, 1, 0])  # invisible
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[0.5, 0.5, 0.5], pos=[-5, -1, 0.5], group=4)
    tree = spec.worldbody.add_body(name="tree", pos=[2, 6, 0])
    tree.add_geom(type=g.mjGEOM_CAPSULE, size=[0.2, 1.5, 0], pos=[0, 0, 1.5])
    tree.add_geom(type=g.mjGEOM_ELLIPSOID, size=[1.0, 1.0, 0.7], pos=[0, 0, 3.5])
    agents = {}
    for i, (x, y) in enumerate([(4, 1), (3, -2), (-4, -3), (8, 4), (-2, 1.5), (10, -1)]):
        body = add_agent(spec, f"p{i}", (x, y, 0.0), size=(0.2, 0.15, 0.3))
        body.geoms[0].pos = [0, 0, 1.2]
        leg = body.add_body(name=f"p{i}_leg", pos=[0, 0, 0.9])
        leg.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
        leg.add_geom(type=g.mjGEOM_CAPSULE, size=[0.07, 0.4, 0], pos=[0, 0, -0.45])
        agents[f"p{i}"] = i + 1
        agents[f"p{i}_leg"] = i + 1
    robot = spec.worldbody.add_body(name="robot", pos=[0, 0, 0.5], mocap=True)
    robot.add_geom(type=g.mjGEOM_BOX, size=[0.4, 0.3, 0.5])
    return SceneWorld(spec, agents, velocities={f"p{i}": (0.5, -0.3 * i, 0) for i in range(6)})


@pytest.mark.parametrize("grid_min_rays", [0, 1 << 30])  # the static cast restricted by the grid, or not
@pytest.mark.parametrize("static", [True, False])
def test_split_caster_equals_multiray(static, grid_min_rays):
    w = _busy_world()
    scene = w.scene(geomgroup=(1, 1, 1, 1, 0, 1), bodyexclude=w.model.body("robot").id)
    caster = SplitCaster(scene)
    caster.STATIC_GRID_MIN_RAYS = grid_min_rays
    assert len(caster.static_ids) == 5  # ground, box, cylinder, the tree's two geoms (not the hidden/transparent)
    rng = np.random.default_rng(0)
    for step in range(4):  # agents move between casts; the static model stays valid
        origin = np.array([0.1 * step, 0.0, 1.0])
        dirs = rng.standard_normal((4000, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        d_ref, g_ref, n_ref = cast_rays(scene, origin, dirs, 40.0, static)
        d, g, n = caster(scene, origin, dirs, 40.0, static)
        np.testing.assert_array_equal(g, g_ref)
        np.testing.assert_allclose(d, d_ref, atol=1e-9)
        np.testing.assert_allclose(n, n_ref, atol=1e-9)
        assert np.isin(w.geom_agent_ids[g[g >= 0]], np.arange(1, 7)).sum() > 20  # agents are hit
        assert caster.candidates(scene, origin, dirs, 40.0).mean() < 0.3  # most rays skip the full model
        w.advance(0.5)


def test_split_caster_rejects_another_model():
    w1, w2 = _busy_world(), SceneWorld(ground_spec(), {})
    caster = SplitCaster(w1.scene())
    with pytest.raises(ValueError, match="another model"):
        caster(RaycastScene.from_model(w2.model, w2.data), np.zeros(3), np.array([[1.0, 0, 0]]), 10.0)


def _planes_and_slabs_world() -> SceneWorld:
    """A finite ground plane, a tilted finite plane, a thin slab under the origin, a canopy over it and a pole."""
    spec = ground_spec(20.0)
    g = mujoco.mjtGeom
    spec.worldbody.add_geom(type=g.mjGEOM_PLANE, size=[3.0, 2.0, 0.1], pos=[-8, 2, 2], euler=[10, 70, 5])  # degrees
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[4.0, 3.0, 0.02], pos=[0.5, -0.5, 0.02])  # slab under the origin
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[2.0, 2.0, 0.1], pos=[0.3, 0.2, 4.0])  # canopy over it
    spec.worldbody.add_geom(type=g.mjGEOM_CYLINDER, size=[0.2, 1.5, 0], pos=[5, 5, 1.5])
    add_agent(spec, "a", (3.0, -2.0, 0.9))
    return SceneWorld(spec, {"a": 1}, velocities={"a": (0.4, 0.2, 0)})


def test_split_caster_planes_and_slabs_equal_multiray():
    """Rays away from every static solid take the analytic plane or slab-top answer (finite, tilted, back faces,
    beyond the plane's size and beyond the cutoff): the same ids, distances and normals, bit for bit where the
    geom's frame is upright (the transform is then exact); within 1e-9 on the tilted plane (an ulp or two: MuJoCo
    sums its frame transform in another order)."""
    w = _planes_and_slabs_world()
    scene = w.scene()
    caster = SplitCaster(scene)
    caster.STATIC_GRID_MIN_RAYS = 0  # the grid on these small batches too
    rng = np.random.default_rng(3)
    # the last origin lies farther from the ground plane's centre than the cutoff (a plane is not culled by it) and
    # from every solid
    for step, (x0, cutoff) in enumerate(((0.0, 60.0), (0.2, 15.0), (0.4, 6.0), (15.0, 8.0))):
        origin = np.array([x0, 0.1, 1.2])
        dirs = rng.standard_normal((6000, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        d_ref, g_ref, n_ref = cast_rays(scene, origin, dirs, cutoff)
        d, g, n = caster(scene, origin, dirs, cutoff)
        np.testing.assert_array_equal(g, g_ref)
        upright = g_ref != 1
        np.testing.assert_array_equal(d[upright], d_ref[upright])
        np.testing.assert_array_equal(n[upright], n_ref[upright])
        np.testing.assert_allclose(d, d_ref, atol=1e-9)
        np.testing.assert_allclose(n, n_ref, atol=1e-9)
        near = caster.near_static(origin, dirs, cutoff)
        assert x0 > 10 or 0.05 < near.mean() < 0.95  # the canopy bounds an elevation band, not every ray
        far = ~near
        assert not np.isin(g[far], [3, 4]).any()  # no static solid other than the flat slab away from them
        if step == 0:  # within the first cutoff: the slab's top, ground beyond it and the tilted plane are hit
            assert (g[far] == 2).sum() > 500 and (g[far] == 0).sum() > 50 and (g_ref == 1).sum() > 5
        w.advance(0.5)
    # a plane seen from behind is not hit; an empty batch is fine
    d, g, _ = caster(scene, np.array([0.0, 0.0, -1.0]), np.array([[0.0, 0.0, 1.0]]), 60.0)
    assert g[0] != 0
    assert len(caster(scene, np.zeros(3), np.zeros((0, 3)), 10.0)[0]) == 0


def _slabs_world() -> SceneWorld:
    """Ground patches: axis-aligned, turned about z, 1 mm thin, overlapping and stacked, a kerb-like slab on
    the edge of another, and a building."""
    spec = ground_spec(40.0)
    g = mujoco.mjtGeom
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[3.0, 2.0, 0.01], pos=[4, 0, 0.01])
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[5.0, 1.0, 0.02], pos=[-3, 4, 0.02], euler=[0, 0, 35])
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[6.0, 0.1, 0.001], pos=[4, 0, 0.021])  # a marking on the first
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[20.0, 2.0, 0.01], pos=[0, -6, 0.01])
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[20.0, 0.1, 0.05], pos=[0, -4.1, 0.05])  # kerb on its edge
    spec.worldbody.add_geom(type=g.mjGEOM_BOX, size=[4.0, 3.0, 5.0], pos=[-12, -2, 5])
    return SceneWorld(spec, {})


def test_flat_slab_tops_equal_multiray_bit_for_bit():
    """The slab tops answered directly, and the rays near their edges cast, give the bytes of one mj_multiRay call,
    from origins that move far enough for the static grid to be rebuilt, on LiDAR-like rays."""
    w = _slabs_world()
    scene = w.scene()
    caster = SplitCaster(scene)
    assert len(caster._slab_ids) == 5  # not the building
    rng = np.random.default_rng(5)
    az, el = np.meshgrid(np.linspace(-np.pi, np.pi, 900, endpoint=False), np.deg2rad(np.arange(-15.0, 16.0, 2.0)))
    az = az.reshape(-1) + rng.normal(0, 1e-3, az.size)
    el = el.reshape(-1) + rng.normal(0, 1e-3, el.size)
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    hit_slab = 0
    for step in range(6):
        origin = np.array([0.5 * step - 1.0, 0.2 * step, 1.15])
        d_ref, g_ref, n_ref = cast_rays(scene, origin, dirs, 30.0)
        d, g, n = caster(scene, origin, dirs, 30.0)
        np.testing.assert_array_equal(g, g_ref)
        np.testing.assert_array_equal(d, d_ref)
        np.testing.assert_array_equal(n, n_ref)
        far = ~caster.near_static(origin, dirs, 30.0)
        hit_slab += np.isin(g[far], [1, 2, 3, 4, 5]).sum()
    assert hit_slab > 5000  # most slab hits came from the direct answer


def test_slices_cast_after_the_sweep_equal_multiray_per_slice():
    """cast_static for all slices and cast_moving_slices with each slice's recorded frames give what mj_multiRay
    gives on each slice in the world's state at that slice, also from an origin inside an agent's bounding circle at
    its height (every ray of that slice is then a candidate); an empty slice is refused."""
    w = _busy_world()
    scene = w.scene(geomgroup=(1, 1, 1, 1, 0, 1), bodyexclude=w.model.body("robot").id)
    caster = SplitCaster(scene)
    rng = np.random.default_rng(2)
    az = np.sort(rng.uniform(-np.pi, np.pi, 6000))  # slices are azimuth sectors, as in a sweep
    el = rng.uniform(-0.4, 0.4, 6000)
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    bounds = np.array([0, 1000, 2500, 4000, 6000])
    origins = np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.0], [4.0, 1.2, 1.2], [0.15, 0.1, 1.0]])
    frames, refs = [], []
    for k in range(4):
        a, b = bounds[k], bounds[k + 1]
        refs.append(cast_rays(scene, origins[k], dirs[a:b], 40.0))
        frames.append(caster.frames(scene))
        w.advance(0.05)
    cells = caster.cells(dirs)
    d, g, n = caster.cast_static(origins, bounds, dirs, 40.0, cells[5], cells[4])
    answers = caster.cast_moving_slices(origins, bounds, dirs, 40.0, frames, cells[5], cells[4])
    caster.merge(d, g, n, answers)
    np.testing.assert_array_equal(g, np.concatenate([r[1] for r in refs]))
    np.testing.assert_allclose(d, np.concatenate([r[0] for r in refs]), atol=1e-9)
    np.testing.assert_allclose(n, np.concatenate([r[2] for r in refs]), atol=1e-9)
    third = np.concatenate([rays for rays, *_ in answers])
    assert np.isin(np.arange(2500, 4000), third).all()  # the slice from inside an agent's circle: every ray
    assert np.isin(w.geom_agent_ids[g[g >= 0]], np.arange(1, 7)).sum() > 20
    with pytest.raises(ValueError, match="empty slice"):
        caster.cast_moving_slices(origins, np.array([0, 1000, 1000, 4000, 6000]), dirs, 40.0, frames, *cells[5:3:-1])


def test_rectangle_fill_equals_difference_array():
    """The static grids painted one slice per rectangle equal the difference-array paint (overlapping rectangles,
    single cells, the grid's edges), as bools and as or-ed bit labels."""
    caster = SplitCaster(_busy_world().scene())
    rng = np.random.default_rng(4)
    lo_a, lo_e = rng.integers(0, 60, 40), rng.integers(0, 20, 40)
    hi_a, hi_e = np.minimum(lo_a + rng.integers(0, 15, 40), 59), np.minimum(lo_e + rng.integers(0, 6, 40), 19)
    lo_a[0], hi_a[0], lo_e[0], hi_e[0] = 0, 59, 19, 19
    rects = (None, None, lo_a, hi_a, lo_e, hi_e)
    want = caster._grid(rects, 20, 60)
    np.testing.assert_array_equal(caster._fill(rects, np.zeros((20, 60), dtype=bool), True), want)
    bits = rng.integers(0, 3, 40)
    labels = caster._fill(rects, np.zeros((20, 60), dtype=np.uint8), [np.uint8(1 << b) for b in bits])
    for b in range(3):
        mine = bits == b
        one = (None, None, lo_a[mine], hi_a[mine], lo_e[mine], hi_e[mine])
        np.testing.assert_array_equal((labels >> b) & 1 == 1, caster._grid(one, 20, 60))
