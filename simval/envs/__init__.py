"""Gymnasium environments of the wheelchair. ``gymnasium.make("simval/WheelchairCrowd-v0")`` imports this package,
which registers the ids (``register_envs`` is idempotent)."""

from __future__ import annotations

import gymnasium

ENTRY_POINT = "simval.envs.wheelchair:WheelchairEnv"

# id -> keyword arguments of WheelchairEnv (EnvConfig fields)
ENV_IDS: dict[str, dict] = {
    "simval/WheelchairCrowd-v0": {"scenario": "crowd"},  # dense pedestrians on the campus plaza
    "simval/WheelchairStreet-v0": {"scenario": "street"},  # sidewalk and zebra crossing with cars and cyclists
    "simval/WheelchairPlaza-v0": {"scenario": "default"},  # the default scenario: mixed traffic across the plaza
    "simval/WheelchairCrowdSensors-v0": {"scenario": "crowd", "lidar_points": 4096, "camera": True},  # + LiDAR, camera
}


def register_envs() -> None:
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=ENTRY_POINT, kwargs=dict(kwargs))


register_envs()
