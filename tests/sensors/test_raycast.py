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


@pytest.mark.parametrize("static", [True, False])
def test_split_caster_equals_multiray(static):
    w = _busy_world()
    scene = w.scene(geomgroup=(1, 1, 1, 1, 0, 1), bodyexclude=w.model.body("robot").id)
    caster = SplitCaster(scene)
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
