import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import simval.envs
from simval.envs.wheelchair import EnvConfig, WheelchairEnv

FAST_IDS = [i for i in simval.envs.ENV_IDS if "Sensors" not in i]


@pytest.mark.parametrize("env_id", list(simval.envs.ENV_IDS))
def test_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def _rollout(env, seed, steps=15):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for i in range(steps):
        obs, *_ = env.step(np.array([0.6, 0.3 * np.sin(i / 3)], np.float32))
        out.append(obs)
    return out


def test_reset_with_a_seed_is_reproducible():
    a, b = gym.make("simval/WheelchairCrowd-v0"), gym.make("simval/WheelchairCrowd-v0")
    ra, rb = _rollout(a, 7), _rollout(b, 7)
    for x, y in zip(ra, rb, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)
    rc = _rollout(a, 8)
    assert not np.array_equal(ra[-1]["trajs"], rc[-1]["trajs"])
    again = _rollout(a, 7)  # the same env object, reset again with the first seed
    np.testing.assert_array_equal(again[-1]["trajs"], ra[-1]["trajs"])


def test_vector_env_steps():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("simval/WheelchairPlaza-v0") for _ in range(2)])
    obs, _ = envs.reset(seed=[1, 2])
    assert obs["trajs"].shape[0] == 2 and obs["robot"].shape == (2, 5)
    obs, reward, term, trunc, info = envs.step(np.array([[0.5, 0.0], [0.5, 0.1]], np.float32))
    assert reward.shape == (2,) and obs["mask"].shape == (2, 8)
    assert not np.array_equal(obs["robot"][0], obs["robot"][1])
    envs.close()


def _scenario(tmp_path, agents=""):
    p = tmp_path / "s.toml"
    p.write_text('map = "campus"\nduration = 10.0\n[robot]\nstart = [-16.0, 1.0, 0.0]\ngoal = [-12.0, 1.0]\n' + agents)
    return str(p)


def test_goal_terminates_with_the_goal_reward_and_progress(tmp_path):
    env = WheelchairEnv(EnvConfig(scenario=_scenario(tmp_path)))
    env.reset(seed=0)
    total_progress, info, terminated = 0.0, {}, False
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        total_progress += info["reward_terms"]["progress"]
        if terminated or truncated:
            break
    assert terminated and info["reward_terms"]["goal"] == 10.0
    assert info["distance_to_goal"] <= 0.5
    # progress sums to the cost-to-go gained: 4 m start-to-goal minus the remaining distance (within a grid cell)
    assert abs(total_progress - (4.0 - info["distance_to_goal"])) < 0.3


def test_collision_terminates_with_penalty_and_intrusion_before(tmp_path):
    standing = '[[agents]]\nclass = "pedestrian"\nbehaviour = "stand"\npositions = [[-13.0, 1.0, 0.0]]\n'
    env = WheelchairEnv(EnvConfig(scenario=_scenario(tmp_path, standing)))
    env.reset(seed=0)
    intrusion, info, terminated = [], {}, False
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(np.array([0.8, 0.0], np.float32))
        intrusion.append(info["reward_terms"]["intrusion"])
        if terminated or truncated:
            break
    assert terminated and info["reward_terms"]["collision"] == -10.0 and info["collisions"] == 1
    assert min(intrusion) < 0.0 and intrusion[0] == 0.0  # charged only when close to the predicted positions
    assert info["reward_terms"]["discomfort"] < 0.0


def test_render_is_an_rgb_frame_centred_on_the_robot():
    env = gym.make("simval/WheelchairPlaza-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (256, 256, 3) and img.dtype == np.uint8
    assert (img[128, 128] == [20, 20, 20]).all()  # the robot is drawn at the centre


def test_bad_input_is_named():
    env = gym.make("simval/WheelchairPlaza-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be 2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="max_agents"):
        EnvConfig(max_agents=0)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        WheelchairEnv(EnvConfig(scenario="nowhere"))


@pytest.mark.slow
def test_async_vector_env_with_spawn():
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("simval.envs:simval/WheelchairPlaza-v0") for _ in range(2)], context="spawn"
    )
    obs, _ = envs.reset(seed=[1, 2])
    obs, reward, *_ = envs.step(np.array([[0.5, 0.0], [0.5, 0.1]], np.float32))
    assert obs["trajs"].shape == (2, 8, 5, 12, 2) and reward.shape == (2,)
    envs.close()
