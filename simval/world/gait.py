"""The limb swing of walking pedestrians: hips and shoulders swing with a phase that advances with the distance walked.

The phase advances ``2 pi`` per stride (``GAIT_STRIDE`` at the nominal height of 1.75 m, scaled with the proxy's
height); the swing amplitude grows with speed up to ``GAIT_AMPLITUDE``. Standing pedestrians keep their limbs still.
"""

from __future__ import annotations

import numpy as np

from simval.world.agents import AgentState
from simval.world.indexing import compact

GAIT_AMPLITUDE = 0.35  # rad, largest hip swing (arms swing 0.7 of it)
GAIT_STRIDE = 1.5  # m per gait cycle at the nominal height of 1.75 m
LIMB_JOINTS = ("hip_left", "hip_right", "shoulder_left", "shoulder_right")
LIMB_PHASE_SIGN = np.array([1.0, -1.0, -0.7, 0.7])  # (4,) opposite legs, arms against legs


def stride_length(height: np.ndarray) -> np.ndarray:
    """m per gait cycle of pedestrians ``height`` m tall."""
    return GAIT_STRIDE * height / 1.75


def limb_angles(speed: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """(4 K,) joint angles (rad) in ``LIMB_JOINTS`` order of K pedestrians walking at ``speed`` m/s, gait ``phase``."""
    amp = np.minimum(GAIT_AMPLITUDE, 0.3 * speed)  # (K,) rad
    return ((amp * np.sin(phase))[:, None] * LIMB_PHASE_SIGN).ravel()


class Gait:
    """Limbs of the walkers that have them: ``qpos`` their joint addresses, ``advance(h)`` the phases."""

    def __init__(self, state: AgentState, walking: np.ndarray, limb_qpos: np.ndarray, height: np.ndarray):
        """``walking`` (N,) bool, ``limb_qpos`` (N, 4) joint addresses (-1: no limbs), ``height`` (N,) m."""
        self.state = state
        swinging = walking & (limb_qpos[:, 0] >= 0)
        self.idx = compact(np.flatnonzero(swinging))  # agents whose limbs swing
        self.count = int(swinging.sum())
        self.qpos = compact(limb_qpos[self.idx].ravel())  # (4 W,) qpos addresses
        self.stride = stride_length(height[self.idx])  # (W,) m

    def advance(self, h: float) -> None:
        """Advance the phases by ``h`` seconds of walking at the current velocities."""
        st, idx = self.state, self.idx
        speed = np.hypot(st.vel[idx, 0], st.vel[idx, 1])
        st.gait_phase[idx] += 2 * np.pi * speed / self.stride * h

    def angles(self) -> np.ndarray:
        """(4 W,) joint angles now, for ``qpos``."""
        st, idx = self.state, self.idx
        return limb_angles(np.hypot(st.vel[idx, 0], st.vel[idx, 1]), st.gait_phase[idx])
