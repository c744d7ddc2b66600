"""The environments' action: a normalised (2,) vector in [-1, 1] and the wheelchair command it stands for. Below
``wheelchair`` and the planners that run trained policies (``simval.planner.agent``), which share it."""

from __future__ import annotations

import numpy as np

from simval.world import WheelchairConfig


def command_from_action(action: np.ndarray, wc: WheelchairConfig) -> tuple[float, float]:
    """Normalised (2,) action in [-1, 1] -> (v m/s, omega rad/s); speed scaled separately forward and backward."""
    a = np.clip(action, -1.0, 1.0)
    v = a[0] * (wc.max_speed if a[0] >= 0 else wc.max_reverse)
    return float(v), float(a[1] * wc.max_omega)
