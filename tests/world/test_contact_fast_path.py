"""The substep contact test of the lazy stepping (per-update constants, scalar box test) against its references."""

from __future__ import annotations

import numpy as np

from simval.world import World, load_scenario


def test_candidate_poses_and_box_test_equal_the_references():
    world = World(load_scenario("default"))
    world.step(2.0)
    rng = np.random.default_rng(7)
    cand = np.arange(len(world.state.pos))
    world.contacts._candidates = cand
    world.contacts._prepare_candidates()
    touching = 0
    for dt in (0.0, 0.02, 0.05, 0.1):
        ref_pos, ref_yaw, ref_phase = world.contacts._poses_ahead(cand, dt)
        pos, yaw = world.contacts._candidate_poses(dt)
        np.testing.assert_array_equal(pos, ref_pos)
        np.testing.assert_array_equal(yaw, ref_yaw)
        limbs = world.physics.limb_qpos[cand, 0] >= 0
        np.testing.assert_array_equal(world.contacts._candidate_phases(dt), ref_phase[limbs])
        for _ in range(50):  # the robot next to a random agent: some boxes overlap, most do not
            a = rng.integers(len(cand))
            world.robot.x, world.robot.y = pos[a] + rng.uniform(-2.0, 2.0, 2)
            world.robot.yaw = rng.uniform(-np.pi, np.pi)
            ref = world.contacts._boxes_touch_robot(cand, pos, yaw)
            np.testing.assert_array_equal(world.contacts._candidates_touch(pos, yaw), ref)
            touching += int(ref.sum())
    assert 0 < touching < 200 * len(cand) // 4
