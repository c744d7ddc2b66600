"""The wrapper stack of an SB3 / CleanRL training script, run with random actions across several episodes."""

import gymnasium as gym
import numpy as np
import pytest

import simval  # noqa: F401  (registers the ids)


def make_env(env_id: str, episode_steps: int):
    """As CleanRL's ``make_env`` for continuous control (without reward normalisation, to check the returns)."""
    env = gym.make(env_id, max_episode_steps=episode_steps, max_steps=episode_steps)
    env = gym.wrappers.FlattenObservation(env)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env = gym.wrappers.ClipAction(env)
    env = gym.wrappers.NormalizeObservation(env)
    return env


def test_random_policy_through_the_training_wrappers():
    env = make_env("simval/WheelchairPlaza-v0", episode_steps=60)
    assert env.observation_space.dtype == np.float32 and len(env.observation_space.shape) == 1
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    episodes, ret, length = [], 0.0, 0
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape and np.isfinite(obs).all()
        ret, length = ret + reward, length + 1
        if terminated or truncated:
            assert info["episode"]["l"] == length and info["episode"]["r"] == pytest.approx(ret)
            assert info["episode_stats"]["steps"] == length and isinstance(info["is_success"], bool)
            episodes.append(length)
            obs, _ = env.reset()
            ret, length = 0.0, 0
    assert len(episodes) >= 4 and all(n <= 60 for n in episodes)
    assert np.abs(env.get_wrapper_attr("obs_rms").mean).sum() > 0.0  # NormalizeObservation has seen the data
    env.close()


def test_vector_env_with_the_wrappers_resets_itself():
    envs = gym.vector.SyncVectorEnv([lambda: make_env("simval/WheelchairPlaza-v0", episode_steps=20)] * 2)
    envs.action_space.seed(1)
    envs.reset(seed=[3, 4])
    ended = 0
    for _ in range(50):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert obs.dtype == np.float32 and obs.shape[0] == 2 and reward.shape == (2,)
        ended += int(np.sum(terminated | truncated))
    assert ended >= 4  # both sub-environments finished episodes of at most 20 steps and went on
    envs.close()
