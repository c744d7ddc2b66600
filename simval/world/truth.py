"""Ground truth read from the agent state: boxes, velocities, and the history sampled at every sensor frame.

Each box is the one ``Physics.measure_boxes`` measured from the proxy's own geoms, carried by the agent's root pose.
The sensor rig fills ``num_points``, ``visible`` and ``occlusion``; here they are zeros.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from perception.core.boxes import transform_boxes, wrap_angle
from perception.core.classes import ObjectClass
from perception.core.types import Truth
from simval.world.agents import AgentState
from simval.world.physics import BoxGeometry
from simval.world.scenario import Behaviour
from simval.world.scene import agent_prefix


class _Rows:
    """Rows of a fixed shape appended to one array whose capacity doubles: a sample costs its values, not an array
    object of its own (a 10,000-frame run keeps 10,000 of them: ``simval bench memory``)."""

    def __init__(self, shape: tuple[int, ...]):
        self._data = np.empty((16, *shape))
        self._n = 0

    def append(self, row) -> None:
        if self._n == len(self._data):
            grown = np.empty((2 * len(self._data), *self._data.shape[1:]))
            grown[: self._n] = self._data
            self._data = grown
        self._data[self._n] = row
        self._n += 1

    def view(self, lo: int = 0, hi: int | None = None) -> np.ndarray:
        """Rows ``lo:hi`` (a view: valid until the next append)."""
        return self._data[: self._n][lo:hi]


@dataclass(frozen=True)
class AgentInfo:
    track_id: int
    cls: ObjectClass
    size: tuple[float, float, float]  # m (l, w, h) of the ground-truth box
    body: str  # name of the mocap root body, "agent_{track_id}/root"
    behaviour: Behaviour


def agent_infos(state: AgentState, boxes: BoxGeometry) -> list[AgentInfo]:
    """What stays fixed about every agent, in track-id order."""
    return [
        AgentInfo(
            int(tid),
            ObjectClass(int(c)),
            tuple(float(v) for v in boxes.size[a]),
            agent_prefix(int(tid)) + "root",
            state.behaviour[a],
        )
        for a, (tid, c) in enumerate(zip(state.track_id, state.cls, strict=True))
    ]


class GroundTruth:
    """Boxes and velocities of the agents now, and their history (``sample`` once per sensor frame)."""

    def __init__(self, state: AgentState, boxes: BoxGeometry):
        self.state, self.boxes = state, boxes
        self._hist_t: list[float] = []  # sample times (a list: bisected by ``futures``)
        self._hist = _Rows((len(state.track_id), 3))  # per sample, (N, 3) x, y, yaw of the box centres
        self._hist_cache: dict[int, np.ndarray] | None = None
        self._robot_hist = _Rows((4,))  # per sample, time, x, y, yaw of the base

    def boxes_world(self) -> np.ndarray:
        """(N, 7) boxes in the world frame."""
        st = self.state
        c, s = np.cos(st.yaw), np.sin(st.yaw)
        off = self.boxes.offset
        boxes = np.empty((len(st.yaw), 7))
        boxes[:, 0] = st.pos[:, 0] + c * off[:, 0] - s * off[:, 1]
        boxes[:, 1] = st.pos[:, 1] + s * off[:, 0] + c * off[:, 1]
        boxes[:, 2] = off[:, 2]
        boxes[:, 3:6] = self.boxes.size
        boxes[:, 6] = wrap_angle(st.yaw)
        return boxes

    def truth(self, ego_pose: np.ndarray, time: float) -> Truth:
        """Truth at ``time``: boxes in the ego frame of ``ego_pose`` (4, 4) world-from-ego, and in the world."""
        boxes_world = self.boxes_world()
        n = len(boxes_world)
        vel = np.zeros((n, 3))
        vel[:, :2] = self.state.vel
        return Truth(
            boxes=transform_boxes(boxes_world, np.linalg.inv(ego_pose)),
            labels=self.state.cls.astype(np.int64),
            track_ids=self.state.track_id.copy(),
            boxes_world=boxes_world,
            velocities=vel,
            num_points=np.zeros(n, dtype=np.int64),
            visible=np.zeros(n),
            occlusion=np.zeros(n, dtype=np.int64),
            ego_pose=ego_pose,
            timestamp=time,
        )

    def sample(self, time: float, robot_pose: tuple[float, float, float]) -> None:
        """Append the box centres and the robot's (x, y, yaw) at ``time`` to the history."""
        boxes = self.boxes_world()
        self._hist_t.append(time)
        self._hist.append(boxes[:, [0, 1, 6]])
        self._robot_hist.append((time, *robot_pose))
        self._hist_cache = None

    def history(self) -> dict[int, np.ndarray]:
        """Per track id, (T, 4) arrays of (time, x, y, yaw) of the box centre at every sample."""
        if self._hist_cache is None:
            t = np.asarray(self._hist_t)[:, None]  # (T, 1)
            h = self._hist.view()  # (T, N, 3)
            self._hist_cache = {
                int(tid): np.concatenate([t, h[:, a]], axis=1) for a, tid in enumerate(self.state.track_id)
            }
        return self._hist_cache

    @property
    def last_sample_time(self) -> float:
        """Time of the latest history sample (-inf before the first)."""
        return self._hist_t[-1] if self._hist_t else -np.inf

    def futures(self, ids, t0: float, steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(N, steps, 2) world xy of agents ``ids`` at ``t0 + dt * (1..steps)`` s, linearly interpolated in the
        history, and (N, steps) validity (the history reaches that time). Reads only the samples around that
        window, so a loop can ask it every frame; equals interpolating in ``history()``."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        want = t0 + dt * np.arange(1, steps + 1)
        fut = np.zeros((len(ids), steps, 2))
        valid = np.zeros((len(ids), steps), bool)
        if not len(ids) or not self._hist_t:
            return fut, valid
        lo = max(bisect.bisect_right(self._hist_t, t0 + dt) - 1, 0)  # the sample at or before the first time
        hi = min(bisect.bisect_left(self._hist_t, want[-1]) + 1, len(self._hist_t))  # ... at or after the last
        t = np.asarray(self._hist_t[lo:hi])
        h = self._hist.view(lo, hi)  # (S, N, 3)
        column = {int(tid): a for a, tid in enumerate(self.state.track_id)}
        ok = want <= self._hist_t[-1] + 1e-6
        for n, tid in enumerate(ids.tolist()):
            a = column[tid]
            fut[n, :, 0] = np.interp(want, t, h[:, a, 0])
            fut[n, :, 1] = np.interp(want, t, h[:, a, 1])
            valid[n] = ok
        return fut, valid

    def robot_history(self) -> np.ndarray:
        """(T, 4) (time, x, y, yaw) of the wheelchair base at every sample."""
        return self._robot_hist.view().copy()
