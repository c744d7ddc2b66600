"""RTMCT pre-processing, batched over all agents of a frame.

Histories are world-frame xy ``(M, T_obs, 2)``, oldest first, the last slot the current frame, NaN where an agent was
not observed. Steps (paper, Trajectory Preprocessing):

1. missing observed slots are back-filled from the next valid one (so a short history is padded with its earliest
   position);
2. neighbours: agent ``j`` of class ``cj`` is a neighbour of ``i`` of class ``ci`` when their minimum same-time distance
   is below ``max(radius[ci], radius[cj])``; the robot is one more agent of its own class; the ``max_neighbors``
   nearest are kept; their missing slots hold the sentinel ``1e9``;
3. normalisation: translate the last observed point to the origin and rotate so the earliest (padded) point lies on +x;
   :func:`to_world` is its exact inverse;
4. (in the model) the reciprocal transform of neighbour coordinates, :func:`reciprocal`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.prediction.config import RTMCTConfig


def fill_history(hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Back-fill missing slots from the next valid one. (M, T, 2) with NaN -> (filled (M, T, 2), valid (M, T)).

    The last slot must be valid for every agent (ValueError otherwise).
    """
    hist = np.asarray(hist, dtype=np.float64)
    valid = np.all(np.isfinite(hist), axis=-1)  # (M, T)
    if hist.shape[0] and not valid[:, -1].all():
        bad = int(np.argmin(valid[:, -1]))
        raise ValueError(f"history {bad}: the current (last) position is missing")
    M, T = valid.shape
    idx = np.where(valid, np.arange(T)[None, :], T)  # (M, T) own index where valid, T otherwise
    next_valid = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]  # (M, T) index of the next valid slot
    filled = np.take_along_axis(hist, next_valid[..., None].repeat(2, axis=-1), axis=1)
    return filled, valid


def min_distances(pos: np.ndarray, valid: np.ndarray, num_targets: int | None = None) -> np.ndarray:
    """(A, T, 2), (A, T) -> (M, A) minimum same-time distance of the first M = ``num_targets`` agents (default all)
    to every agent, over the slots where both are valid (inf if none).

    Time-major coordinates (contiguous (T, M, A) blocks) and ``fmin``, which skips the NaN of a missing slot: ~2.6x
    faster than the (M, A, T, 2) difference with a validity mask at 50 agents, bit for bit the same.
    """
    M = pos.shape[0] if num_targets is None else num_targets
    x = np.where(valid, pos[..., 0], np.nan).T.copy()  # (T, A), NaN where not valid
    y = np.where(valid, pos[..., 1], np.nan).T.copy()
    dx = x[:, :M, None] - x[:, None, :]  # (T, M, A)
    dy = y[:, :M, None] - y[:, None, :]
    d2 = dx * dx
    d2 += dy * dy
    closest = np.fmin.reduce(d2, axis=0) if len(d2) else np.full(d2.shape[1:], np.nan)  # (M, A), NaN: never both
    return np.sqrt(np.where(np.isnan(closest), np.inf, closest))


def select_neighbors(
    pos: np.ndarray, valid: np.ndarray, radius: np.ndarray, num_targets: int, max_neighbors: int
) -> np.ndarray:
    """Neighbour indices of the first ``num_targets`` agents among all ``A`` agents.

    pos (A, T, 2), valid (A, T), radius (A,) metres (each agent's class radius). Returns (num_targets, max_neighbors)
    int64, nearest first, -1 in empty slots.
    """
    A = pos.shape[0]
    d = min_distances(pos, valid, num_targets)  # (M, A)
    thresh = np.maximum(radius[:num_targets, None], radius[None, :])  # (M, A)
    keep = (d < thresh) & (np.arange(A)[None, :] != np.arange(num_targets)[:, None])
    d = np.where(keep, d, np.inf)
    order = np.argsort(d, axis=1, kind="stable")[:, :max_neighbors]  # (M, K')
    chosen = np.take_along_axis(keep, order, axis=1)
    out = np.full((num_targets, max_neighbors), -1, dtype=np.int64)
    out[:, : order.shape[1]] = np.where(chosen, order, -1)
    return out


def select_neighbors_loop(
    pos: np.ndarray, valid: np.ndarray, radius: np.ndarray, num_targets: int, max_neighbors: int
) -> np.ndarray:
    """Readable pairwise-loop version of :func:`select_neighbors` (used by the tests)."""
    out = np.full((num_targets, max_neighbors), -1, dtype=np.int64)
    for i in range(num_targets):
        found = []
        for j in range(pos.shape[0]):
            if j == i:
                continue
            dists = [np.linalg.norm(pos[i, t] - pos[j, t]) for t in range(pos.shape[1]) if valid[i, t] and valid[j, t]]
            if dists and min(dists) < max(radius[i], radius[j]):
                found.append((min(dists), j))
        found.sort(key=lambda x: x[0])  # stable: ties keep index order
        for k, (_, j) in enumerate(found[:max_neighbors]):
            out[i, k] = j
    return out


def normalization(filled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, T, 2) filled histories -> origin (M, 2) = last point, angle (M,) of the earliest point seen from the origin.

    A history that never moved has angle 0.
    """
    origin = filled[:, -1]
    rel = filled[:, 0] - origin
    angle = np.where(np.hypot(rel[:, 0], rel[:, 1]) > 1e-9, np.arctan2(rel[:, 1], rel[:, 0]), 0.0)
    return origin, angle


def to_local(xy: np.ndarray, origin: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """World xy (M, ..., 2) -> normalised frame: subtract origin (M, 2), rotate by -angle (M,)."""
    c, s = np.cos(angle), np.sin(angle)
    shape = (-1,) + (1,) * (xy.ndim - 2)
    d = xy - origin.reshape(shape + (2,))
    c, s = c.reshape(shape), s.reshape(shape)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def to_world(xy: np.ndarray, origin: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Exact inverse of :func:`to_local`: rotate by +angle, add origin."""
    c, s = np.cos(angle), np.sin(angle)
    shape = (-1,) + (1,) * (xy.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    x, y = xy[..., 0], xy[..., 1]
    out = np.stack([c * x - s * y, s * x + c * y], axis=-1)
    return out + origin.reshape(shape + (2,))


def reciprocal(v, eps: float = 1e-4):
    """Neighbour coordinate transform ``v -> 1/(v + eps)`` for ``v >= 0``, ``1/(v - eps)`` otherwise (numpy or torch).

    Near neighbours get large values, far ones and the sentinel 1e9 become ~0.
    """
    return 1.0 / (v + eps * ((v >= 0) * 2.0 - 1.0))


@dataclass
class AgentBatch:
    """Normalised model inputs for M target agents (and the transform back to the world)."""

    obs: np.ndarray  # (M, T_obs, 2) normalised, padded history; obs[:, -1] == 0
    cls: np.ndarray  # (M,) class slot of the config
    nbr: np.ndarray  # (M, K, T_obs, 2) normalised neighbour positions, sentinel where missing
    nbr_cls: np.ndarray  # (M, K) neighbour class slot (robot = cfg.robot_slot), 0 in empty slots
    nbr_mask: np.ndarray  # (M, K) bool, True for a real neighbour
    origin: np.ndarray  # (M, 2) world xy of the current position
    angle: np.ndarray  # (M,) rad, rotation of the normalised frame

    def __len__(self) -> int:
        return len(self.obs)


def build_agent_batch(
    cfg: RTMCTConfig,
    hist: np.ndarray,
    cls: np.ndarray,
    others: np.ndarray | None = None,
    others_cls: np.ndarray | None = None,
    compact: bool = False,
) -> AgentBatch:
    """Model inputs for every agent of one frame.

    hist (M, T_obs, 2) world xy with NaN for missing slots (last slot valid), cls (M,) class slots; ``others``
    (A', T_obs, 2) / ``others_cls`` (A',) are extra neighbour-only agents (the robot, with class ``cfg.robot_slot``,
    or agents whose current position is unknown). ``compact``: K = the largest neighbour count of the frame instead of
    ``cfg.max_neighbors`` (the cut slots are empty for every agent and masked in the model, so its output is the same).
    """
    hist = np.asarray(hist, dtype=np.float64)
    cls = np.asarray(cls, dtype=np.int64)
    M, T = hist.shape[:2]
    filled, valid = fill_history(hist)
    if others is None or len(others) == 0:
        others = np.zeros((0, T, 2))
        others_cls = np.zeros((0,), dtype=np.int64)
    others = np.asarray(others, dtype=np.float64)
    others_cls = np.asarray(others_cls, dtype=np.int64)
    all_pos = np.concatenate([hist, others], axis=0)  # (A, T, 2) raw, NaN where missing
    all_valid = np.all(np.isfinite(all_pos), axis=-1)  # (A, T)
    all_cls = np.concatenate([cls, others_cls])
    radii = np.asarray(cfg.radii + (cfg.robot_radius,))
    nbr_idx = select_neighbors(all_pos, all_valid, radii[all_cls], M, cfg.max_neighbors)  # (M, K)
    if compact:
        nbr_idx = nbr_idx[:, : int((nbr_idx >= 0).sum(axis=1).max(initial=0))]  # neighbours fill the slots first
    origin, angle = normalization(filled)
    obs = to_local(filled, origin, angle)
    obs[:, -1] = 0.0  # exactly the origin
    nbr_mask = nbr_idx >= 0
    safe = np.where(nbr_mask, nbr_idx, 0)
    nbr_world = all_pos[safe]  # (M, K, T, 2)
    nbr_valid = all_valid[safe] & nbr_mask[..., None]  # (M, K, T)
    nbr = to_local(np.nan_to_num(nbr_world), origin, angle)
    nbr = np.where(nbr_valid[..., None], nbr, cfg.sentinel)
    nbr_cls = np.where(nbr_mask, all_cls[safe], 0)
    return AgentBatch(
        obs=obs.astype(np.float32),
        cls=cls,
        nbr=nbr.astype(np.float32),
        nbr_cls=nbr_cls.astype(np.int64),
        nbr_mask=nbr_mask,
        origin=origin,
        angle=angle,
    )
