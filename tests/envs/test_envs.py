import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import simval.envs
from simval.envs.wheelchair import EnvConfig, WheelchairEnv, command_from_action
from simval.world import WheelchairConfig, load_scenario


@pytest.mark.parametrize("env_id", list(simval.envs.ENV_IDS))
def test_check_env_passes_without_a_warning(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checker reports through warnings: any of them fails the test
        env = gym.make(env_id, render_mode="rgb_array")
        check_env(env.unwrapped, skip_render_check=False)
        env.close()


@pytest.mark.parametrize("env_id", list(simval.envs.ENV_SPECS))
def test_max_episode_steps_is_the_scenarios_duration(env_id):
    spec = gym.spec(env_id)
    scenario = load_scenario(spec.kwargs["scenario"])
    assert spec.max_episode_steps == scenario.num_frames  # the registry's TimeLimit and the env's own agree


def _rollout(env, seed, steps=15):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for i in range(steps):
        obs, *_ = env.step(np.array([0.4, 0.25 * np.sin(i / 3)], np.float32))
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
    obs, reward, term, trunc, info = envs.step(np.array([[0.3, 0.0], [0.3, 0.1]], np.float32))
    assert reward.shape == (2,) and obs["mask"].shape == (2, 8) and obs["classes"].shape == (2, 8, 3)
    assert not np.array_equal(obs["robot"][0], obs["robot"][1])
    envs.close()


def _scenario(tmp_path, agents=""):
    p = tmp_path / "s.toml"
    p.write_text('map = "campus"\nduration = 10.0\n[robot]\nstart = [-16.0, 1.0, 0.0]\ngoal = [-12.0, 1.0]\n' + agents)
    return str(p)


def test_action_is_normalised_to_the_wheelchair_limits():
    wc = WheelchairConfig()
    assert command_from_action(np.array([1.0, 1.0]), wc) == (wc.max_speed, wc.max_omega)
    assert command_from_action(np.array([-1.0, -1.0]), wc) == (-wc.max_reverse, -wc.max_omega)
    assert command_from_action(np.array([0.5, 0.0]), wc) == (0.5 * wc.max_speed, 0.0)
    assert command_from_action(np.array([-0.5, 0.25]), wc) == (-0.5 * wc.max_reverse, 0.25 * wc.max_omega)
    assert command_from_action(np.array([3.0, -7.0]), wc) == (wc.max_speed, -wc.max_omega)  # clipped


def test_goal_terminates_with_the_goal_reward_progress_and_success(tmp_path):
    env = WheelchairEnv(EnvConfig(scenario=_scenario(tmp_path)))
    _, info = env.reset(seed=0)
    assert info["is_success"] is False and "episode_stats" not in info
    total_progress, total_reward, steps, terminated = 0.0, 0.0, 0, False
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(np.array([0.6, 0.0], np.float32))
        total_progress += info["reward_terms"]["progress"]
        total_reward += reward
        steps += 1
        if terminated or truncated:
            break
        assert info["is_success"] is False and "episode_stats" not in info
    assert terminated and info["reward_terms"]["goal"] == 10.0 and info["is_success"] is True
    assert info["distance_to_goal"] <= 0.5
    np.testing.assert_allclose(info["command"], [0.6 * WheelchairConfig().max_speed, 0.0])
    # progress sums to the cost-to-go gained: 4 m start-to-goal minus the remaining distance (within a grid cell)
    assert abs(total_progress - (4.0 - info["distance_to_goal"])) < 0.3
    stats = info["episode_stats"]
    assert stats["steps"] == steps and stats["reached_goal"] and stats["collisions"] == 0
    assert stats["reward"] == pytest.approx(total_reward)
    assert stats["path_length"] == pytest.approx(4.0 - info["distance_to_goal"], abs=0.1)  # a straight drive
    assert stats["time"] == pytest.approx(0.1 * (steps + 1))  # the reset observes one frame
    assert stats["min_clearance"] == float("inf")  # nobody in the scene


def test_collision_terminates_with_penalty_and_intrusion_before(tmp_path):
    standing = '[[agents]]\nclass = "pedestrian"\nbehaviour = "stand"\npositions = [[-13.0, 1.0, 0.0]]\n'
    env = WheelchairEnv(EnvConfig(scenario=_scenario(tmp_path, standing)))
    env.reset(seed=0)
    intrusion, info, terminated = [], {}, False
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(np.array([0.5, 0.0], np.float32))
        intrusion.append(info["reward_terms"]["intrusion"])
        if terminated or truncated:
            break
    assert terminated and info["reward_terms"]["collision"] == -10.0 and info["collisions"] == 1
    assert min(intrusion) < 0.0 and intrusion[0] == 0.0  # charged only when close to the predicted positions
    assert info["reward_terms"]["discomfort"] < 0.0
    assert info["is_success"] is False
    stats = info["episode_stats"]
    assert stats["collisions"] == 1 and not stats["reached_goal"]
    assert stats["min_clearance"] < 0.2 and stats["discomfort_time"] >= 0.1


def test_stepping_after_the_end_raises_until_reset(tmp_path):
    standing = '[[agents]]\nclass = "pedestrian"\nbehaviour = "stand"\npositions = [[-14.0, 1.0, 0.0]]\n'
    env = WheelchairEnv(EnvConfig(scenario=_scenario(tmp_path, standing)))
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(np.zeros(2, np.float32))  # before the first reset
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, truncated, _ = env.step(np.array([1.0, 0.0], np.float32))
        assert not truncated
    with pytest.raises(gym.error.ResetNeeded, match="episode ended"):
        env.step(np.array([1.0, 0.0], np.float32))  # no more collision or goal rewards after the end
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))  # a reset starts a new episode

    short = WheelchairEnv(EnvConfig(scenario=_scenario(tmp_path), max_steps=2))
    short.reset(seed=0)
    assert short.step(np.zeros(2, np.float32))[3] is False
    _, _, terminated, truncated, info = short.step(np.zeros(2, np.float32))
    assert truncated and not terminated and info["episode_stats"]["steps"] == 2
    with pytest.raises(gym.error.ResetNeeded):
        short.step(np.zeros(2, np.float32))  # after a truncation as well


def test_render_follows_the_render_mode():
    env = gym.make("simval/WheelchairPlaza-v0", render_mode="rgb_array")
    assert env.metadata["render_fps"] == 10 and env.metadata["render_modes"] == ["rgb_array"]
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (256, 256, 3) and img.dtype == np.uint8
    assert (img[128, 128] == [20, 20, 20]).all()  # the robot is drawn at the centre
    plain = WheelchairEnv(EnvConfig(scenario="default"))
    plain.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert plain.render() is None
    with pytest.raises(ValueError, match="render_mode 'human'"):
        WheelchairEnv(EnvConfig(scenario="default"), render_mode="human")


def test_bad_input_is_named():
    env = gym.make("simval/WheelchairPlaza-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be 2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="max_agents"):
        EnvConfig(max_agents=0)
    with pytest.raises(ValueError, match="max_steps must be >= 1 or None, got 0"):
        EnvConfig(max_steps=0)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        WheelchairEnv(EnvConfig(scenario="nowhere"))


@pytest.mark.slow
def test_async_vector_env_with_spawn():
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("simval.envs:simval/WheelchairPlaza-v0") for _ in range(2)], context="spawn"
    )
    obs, _ = envs.reset(seed=[1, 2])
    obs, reward, *_ = envs.step(np.array([[0.3, 0.0], [0.3, 0.1]], np.float32))
    assert obs["trajs"].shape == (2, 8, 5, 12, 2) and reward.shape == (2,)
    envs.close()


def test_progress_stays_finite_when_the_robot_grazes_an_obstacle():
    """Inside a cell the cost-to-go blocks (within the robot radius of an obstacle) progress is 0, not -1e6."""
    import simval  # noqa: F401

    env = gym.make("simval/WheelchairPlaza-v0")
    env.reset(seed=3)
    inner = env.unwrapped
    world = inner.loop.world
    ob = world.static_obstacles
    x, y = (ob.boxes[0, :2] if len(ob.boxes) else ob.circles[0, :2]) + 0.0
    assert inner.loop.costmap(np.array([x, y])) >= 1e6  # an obstacle's centre is blocked
    world.robot.x, world.robot.y = float(x), float(y)
    assert inner._cost_to_go(12.0) == 12.0
    env.close()
