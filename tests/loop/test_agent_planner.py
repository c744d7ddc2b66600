"""A trained policy as a planner: the observation it rebuilds from the loop equals the environment's, it drives the
closed loop, and bad files are refused with their names."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import FilterObservation, FlattenObservation

import simval  # noqa: F401 (registers the ids)
from simval.planner import load_planner
from simval.planner.agent import VARIANTS, AgentPlanner, normalise


def _policy(tmp_path, variant):
    """An untrained PPO policy of the environment's flattened observation, saved as a planner's three files."""
    from stable_baselines3 import PPO

    env = FlattenObservation(FilterObservation(gym.make("simval/WheelchairCrowd-v0"), list(VARIANTS[variant])))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    path = tmp_path / "policy.zip"
    model.save(path)
    inner = env.unwrapped
    card = {
        "variant": variant,
        "scenario": "crowd",
        "max_agents": inner.config.max_agents,
        "top_k": inner.config.perception.top_k,
        "pred_len": inner.pipeline.pred_len,
    }
    path.with_suffix(".json").write_text(json.dumps(card))
    n = env.observation_space.shape[0]
    rng = np.random.default_rng(0)
    np.savez(path.with_suffix(".npz"), mean=rng.normal(size=n), var=rng.uniform(0.5, 2.0, n), count=10.0)
    return path, env


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_the_planner_sees_what_the_policy_saw_in_training(tmp_path, variant):
    path, env = _policy(tmp_path, variant)
    planner = AgentPlanner(path)
    obs, _ = env.reset(seed=4)
    for _ in range(5):
        obs, *_ = env.step(np.array([0.6, 0.2], np.float32))
    with np.load(path.with_suffix(".npz")) as z:
        expected = normalise(obs, z["mean"], z["var"])
    np.testing.assert_array_equal(planner.flat_observation(env.unwrapped._state()), expected)
    env.close()


def test_a_policy_drives_the_closed_loop_and_is_loaded_by_name(tmp_path):
    from simval.loop import ClosedLoop, LoopConfig
    from simval.world import load_scenario

    path, env = _policy(tmp_path, "prediction")
    env.close()
    planner = load_planner(f"agent:{path}")
    assert isinstance(planner, AgentPlanner)
    with ClosedLoop(load_scenario("crowd"), LoopConfig(sensors=False, frames=15), seed=2, planner=planner) as loop:
        result = loop.run()
    v = np.array([r.plan.v for r in result.records])
    assert len(v) == 15 and np.all((v >= -0.5) & (v <= 1.5))
    w = result.world.robot_history
    assert np.hypot(*(w[-1, 1:3] - w[0, 1:3])) > 0.0  # it moved


def test_bad_policy_files_are_refused_with_their_names(tmp_path):
    with pytest.raises(ValueError, match="policy file .*nope.zip not found"):
        load_planner(f"agent:{tmp_path / 'nope.zip'}")
    path, env = _policy(tmp_path, "no_prediction")
    env.close()
    card = json.loads(path.with_suffix(".json").read_text())
    path.with_suffix(".json").write_text(json.dumps({**card, "variant": "psychic"}))
    with pytest.raises(ValueError, match=r"policy.json: variant: 'psychic'"):
        AgentPlanner(path)
    path.with_suffix(".json").write_text(json.dumps({**card, "variant": "prediction"}))  # keys that do not fit
    with pytest.raises(ValueError, match=r"policy.npz: mean has shape"):
        AgentPlanner(path)


def test_the_shipped_policy_drives_the_loop_from_its_card():
    from simval.loop import ClosedLoop, LoopConfig
    from simval.paths import WEIGHTS_DIR
    from simval.world import load_scenario

    path = WEIGHTS_DIR / "agent" / "crowd_ppo.zip"
    planner = load_planner(f"agent:{path}")
    card = json.loads(path.with_suffix(".json").read_text())
    assert planner.card.variant == card["variant"] and card["timesteps"] > 0 and "evaluation" in card
    with ClosedLoop(load_scenario("crowd"), LoopConfig(sensors=False, frames=10), seed=1, planner=planner) as loop:
        result = loop.run()
    assert len(result.records) == 10
