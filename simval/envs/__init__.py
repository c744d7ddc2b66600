"""Gymnasium environments of the wheelchair. ``import simval`` registers their ids (``simval.envs.registration``),
so ``gymnasium.make("simval/WheelchairCrowd-v0")`` works after it; ``gymnasium.make("simval.envs:simval/...")``
imports the package itself (for processes that have not imported simval, e.g. spawned vector-env workers)."""

from simval.envs.registration import ENTRY_POINT, ENV_IDS, ENV_SPECS, register_envs, register_on_import

__all__ = ["ENTRY_POINT", "ENV_IDS", "ENV_SPECS", "register_envs", "register_on_import"]
