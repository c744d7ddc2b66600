"""Byte stability of the LiDAR sweep on the campus scenario: the points and hit ids of a fixed seed are pinned, so a
change of the sweep's arithmetic, draw order or dtypes (e.g. a faster measurement model) is caught.

The hash is the code's own output (checked on mujoco 4.1.0; pyproject.toml bounds mujoco below the next minor
release), so it guards against change, not correctness: the geometry is guaranteed by the equality tests
against MuJoCo's own ray casts, ``test_lidar.py::test_multiray_equals_loop_of_mj_ray`` (``mj_multiRay`` against a
loop of ``mj_ray``), ``test_lidar.py::test_sweep_with_per_ray_reference_caster_is_identical``,
``test_raycast.py::test_split_caster_equals_multiray`` and the other ``*_equal*multiray*`` tests there, and
``test_rig.py::test_distorted_sweep_with_split_caster_equals_one_multiray_per_slice``. If a newer mujoco changes the
hash while those pass, re-record it (and move the bound)."""

import hashlib
from dataclasses import replace

import numpy as np

from simval.sensors.lidar import Lidar
from simval.sensors.raycast import _groups
from simval.sensors.rig import SensorRig, SensorRigConfig
from simval.world import World, load_scenario

MUJOCO_RECORDED = "4.1.0"  # the mujoco release the hash below is known to hold on

# sha256 of points, geom ids, agent ids and rings of: two snapshot sweeps, then two motion-distorted sweeps of the
# rig (default scenario, world seed 0 after 0.5 s, rng seed 7), recorded before the sweep was optimised
SWEEP_SHA256 = "7bb1fce8f75c83e2e367530575f555559a798b406b93e664dd30de35d9d90059"


def _sweeps_digest() -> str:
    world = World(load_scenario("default"), seed=0)
    world.step(0.5)
    h = hashlib.sha256()
    with SensorRig(world, SensorRigConfig(seed=0, camera=None)) as rig:
        site = rig.config.lidar_site
        snapshot = Lidar(replace(rig.lidar.config, slices=1))
        rng = np.random.default_rng(7)
        sweeps = [snapshot.sweep(rig.scene, lambda: world.site_pose(site), rng, cast=rig.caster) for _ in range(2)]
        sweeps += [rig.sweep(world, rng) for _ in range(2)]
    for s in sweeps:
        assert s.points.dtype == np.float32 and s.geom_ids.dtype == np.int32 and s.rings.dtype == np.int16
        assert len(s) > 10000
        for a in (s.points, s.geom_ids, s.agent_ids, s.rings, s.ref_pose):
            h.update(a.tobytes())
    return h.hexdigest()


def test_campus_sweeps_are_byte_stable():
    assert _sweeps_digest() == SWEEP_SHA256


def test_groups_equal_unique_and_masks():
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 13, size=5000) * 2  # gaps between the keys
    items = rng.permutation(5000) + 100
    got = list(_groups(items, keys))
    want = [(int(k), items[keys == k]) for k in np.unique(keys)]
    assert [k for k, _ in got] == [k for k, _ in want]
    assert all(np.array_equal(g, w) for (_, g), (_, w) in zip(got, want, strict=True))
    assert list(_groups(items[:0], keys[:0])) == []


def test_mujoco_is_bounded_around_the_release_the_hash_holds_on():
    """An unbounded mujoco lets a new release change the pinned bytes of an unchanged checkout."""
    import tomllib
    from importlib.metadata import version
    from pathlib import Path

    from packaging.requirements import Requirement

    pyproject = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())
    req = next(r for r in map(Requirement, pyproject["project"]["dependencies"]) if r.name == "mujoco")
    assert any(s.operator == "<" for s in req.specifier), f"pyproject.toml: mujoco has no upper bound ({req})"
    assert MUJOCO_RECORDED in req.specifier, req
    installed = version("mujoco")
    assert installed in req.specifier, f"mujoco {installed} installed, pyproject.toml asks for {req.specifier}"
