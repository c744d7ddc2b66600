"""A learned policy as a planner: a PPO policy trained on ``simval/WheelchairCrowd-v0`` (``scripts/train_agent.py``)
driving the robot in the closed loop through the plug-in API, ``simval run --planner agent:weights/agent/NAME.zip``.

The policy sees what the gymnasium environment gives it (``simval.envs.observations``), rebuilt here from the loop's
``Observation``: the robot and goal, the ``max_agents`` nearest tracks (position, velocity, class, mask), and, for the
``prediction`` variant, their predicted trajectories and mode scores; the keys are flattened in
``gymnasium.spaces.Dict`` order and normalised with the running mean and variance frozen at the end of training
(``NAME.npz``), exactly as in training (tested against the environment's own wrapper stack). The action maps to a
command as in the environment (``command_from_action``). ``NAME.json`` is the policy's card: variant, keys, sizes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from gymnasium import spaces

from simval.planner.api import AGENT_PREFIX, Command, Observation

# the observation keys of each variant: the same, plus the predicted futures
VARIANTS = {
    "no_prediction": ("robot", "goal", "agents", "classes", "mask"),
    "prediction": ("robot", "goal", "agents", "classes", "mask", "trajs", "scores"),
}
CLIP_OBS = 10.0  # normalised observations are clipped to +-this (as stable-baselines3's VecNormalize)
EPS = 1e-8


@dataclass(frozen=True)
class AgentCard:
    """What a shipped policy needs to rebuild its observation (``NAME.json`` beside ``NAME.zip``)."""

    variant: str  # a key of VARIANTS
    scenario: str  # the environment's scenario
    max_agents: int  # M
    top_k: int  # K modes
    pred_len: int  # T steps of 0.1 s

    @property
    def keys(self) -> tuple[str, ...]:
        return VARIANTS[self.variant]

    @classmethod
    def read(cls, path: Path) -> AgentCard:
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"agent card {path}: cannot read it ({exc})") from None
        missing = [k for k in ("variant", "scenario", "max_agents", "top_k", "pred_len") if k not in d]
        if missing:
            raise ValueError(f"agent card {path}: missing {', '.join(missing)}")
        if d["variant"] not in VARIANTS:
            raise ValueError(f"agent card {path}: variant: {d['variant']!r} is not one of {sorted(VARIANTS)}")
        return cls(d["variant"], d["scenario"], int(d["max_agents"]), int(d["top_k"]), int(d["pred_len"]))


def observation_types(card: AgentCard) -> list:
    """The environment's observation types for the card's sizes (``WheelchairEnv.obs_types`` without sensors)."""
    from simval.envs.observations import PredictionObservation, RobotObservation, TrackObservation
    from simval.world import WheelchairConfig

    wc = WheelchairConfig()
    return [
        RobotObservation(wc.max_speed, wc.max_reverse, wc.max_omega),
        PredictionObservation(card.max_agents, card.top_k, card.pred_len),
        TrackObservation(card.max_agents),
    ]


def policy_space(card: AgentCard) -> spaces.Dict:
    """The Dict space of the card's keys, as ``gymnasium.wrappers.FilterObservation`` builds it."""
    full = {k: v for o in observation_types(card) for k, v in o.space().items()}
    return spaces.Dict({k: full[k] for k in card.keys})


class AgentPlanner:
    """A trained policy (``NAME.zip`` with ``NAME.json`` and ``NAME.npz`` beside it) as a planner."""

    def __init__(self, path: str | Path):
        from stable_baselines3 import PPO

        self.path = p = Path(path)
        if not p.is_file():
            raise ValueError(f"planner {AGENT_PREFIX}{path}: policy file {p} not found")
        self.card = AgentCard.read(p.with_suffix(".json"))
        stats = p.with_suffix(".npz")
        if not stats.is_file():
            raise ValueError(f"planner {AGENT_PREFIX}{path}: observation statistics {stats} not found")
        with np.load(stats) as z:
            self.mean, self.var = z["mean"], z["var"]
        self.types = observation_types(self.card)
        self.space = policy_space(self.card)
        if self.mean.shape != (spaces.flatdim(self.space),):
            raise ValueError(
                f"{stats}: mean has shape {self.mean.shape}, the card's observation flattens to "
                f"{spaces.flatdim(self.space)} values"
            )
        self.model = PPO.load(p, device="cpu")
        from simval.world import WheelchairConfig

        self.wheelchair = WheelchairConfig()

    def reset(self, scenario, seed: int) -> None:
        """The policy is feedforward: nothing to reset."""

    def flat_observation(self, state) -> np.ndarray:
        """``simval.envs.state.EnvState`` -> the normalised flat vector the policy was trained on."""
        obs: dict[str, np.ndarray] = {}
        for o in self.types:
            obs.update(o.observe(state))
        flat = spaces.flatten(self.space, {k: obs[k] for k in self.space.spaces})
        return normalise(flat, self.mean, self.var)

    def plan(self, observation: Observation) -> Command:
        from perception.pipeline import PipelineOutput, StageTimes
        from simval.envs.actions import command_from_action
        from simval.envs.state import EnvState

        r = observation.robot
        output = PipelineOutput(None, observation.tracks, observation.predictions, StageTimes())
        state = EnvState(np.array([r.x, r.y, r.yaw, r.v, r.omega]), np.asarray(observation.goal), None, output, 0, 0)
        action, _ = self.model.predict(self.flat_observation(state), deterministic=True)
        v, omega = command_from_action(np.asarray(action, dtype=np.float64), self.wheelchair)
        return Command(v, omega)


def normalise(flat: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """(x - mean) / sqrt(var + eps), clipped to +-CLIP_OBS, float32 (stable-baselines3's ``VecNormalize``)."""
    return np.clip((flat - mean) / np.sqrt(var + EPS), -CLIP_OBS, CLIP_OBS).astype(np.float32)
