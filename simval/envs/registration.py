"""The gymnasium ids of the wheelchair environments, registered by ``import simval``.

``import simval`` must stay light (``simval --help`` loads it; gymnasium alone would add ~0.12 s of CPU to every
command), so ``register_on_import`` registers at once when gymnasium is already imported and otherwise right after
gymnasium's own import completes (a one-shot finder on ``sys.meta_path`` that removes itself). Either order of
``import simval`` and ``import gymnasium`` therefore gives the ids. The environment class (mujoco, torch) loads only
when an id is made. ``register_envs`` is idempotent.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from dataclasses import dataclass, field

ENTRY_POINT = "simval.envs.wheelchair:WheelchairEnv"


@dataclass(frozen=True)
class EnvEntry:
    kwargs: dict = field(default_factory=dict)  # EnvConfig fields
    max_episode_steps: int = 400  # steps of 0.1 s: the scenario's duration (a test checks they agree)


# id -> what it runs
ENV_SPECS: dict[str, EnvEntry] = {
    # dense pedestrians on the campus plaza (crowd.toml, 45 s)
    "simval/WheelchairCrowd-v0": EnvEntry({"scenario": "crowd"}, 450),
    # sidewalk and zebra crossing with cars and cyclists (street.toml, 40 s)
    "simval/WheelchairStreet-v0": EnvEntry({"scenario": "street"}, 400),
    # the default scenario: mixed traffic across the plaza (default.toml, 40 s)
    "simval/WheelchairPlaza-v0": EnvEntry({"scenario": "default"}, 400),
    # the crowd with the LiDAR points and the camera image in the observation
    "simval/WheelchairCrowdSensors-v0": EnvEntry({"scenario": "crowd", "lidar_points": 4096, "camera": True}, 450),
}
ENV_IDS: dict[str, dict] = {env_id: spec.kwargs for env_id, spec in ENV_SPECS.items()}


def register_envs() -> None:
    import gymnasium

    for env_id, spec in ENV_SPECS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=ENTRY_POINT,
                kwargs=dict(spec.kwargs),
                max_episode_steps=spec.max_episode_steps,
            )


class _RegisterAfterImport(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds ``gymnasium`` with the other finders, loads it with their loader, then registers the ids."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        self.loader = spec.loader
        spec.loader = self
        return spec

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module) -> None:
        module.__loader__ = module.__spec__.loader = self.loader  # nothing keeps this hook afterwards
        self.loader.exec_module(module)
        register_envs()


def register_on_import() -> None:
    """Register the ids now if gymnasium is loaded, else as soon as it is."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _RegisterAfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())
