"""The predictor the pipeline calls: world-frame track histories of one frame in, ``Predictions`` out.

One forward pass predicts every agent of the frame. Histories are oldest first with the current position last; NaN marks
a frame where the track was not observed; a history longer than ``obs_len`` is cut to its last ``obs_len`` positions, a
shorter one is left-padded (and then back-filled with its earliest position by the pre-processing).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from perception.core.files import load_torch_file
from perception.core.types import Predictions
from perception.prediction.config import RTMCTConfig
from perception.prediction.model import RTMCT
from perception.prediction.preprocess import build_agent_batch, to_world


def stack_histories(histories, obs_len: int, what: str = "histories") -> np.ndarray:
    """A (M, T, 2) array or a sequence of (T_i, 2) arrays -> (M, obs_len, 2) float64, NaN-padded at the front."""
    if isinstance(histories, np.ndarray) and histories.ndim == 3:
        if histories.shape[2] != 2 or histories.shape[1] == 0:
            raise ValueError(f"{what}: expected an (M, T, 2) array with T >= 1, got shape {histories.shape}")
        h = np.asarray(histories[:, -obs_len:], dtype=np.float64)  # (M, min(T, obs_len), 2)
        out = np.full((len(h), obs_len, 2), np.nan)
        out[:, obs_len - h.shape[1] :] = h
        return out
    if isinstance(histories, Sequence) or isinstance(histories, np.ndarray):
        items = list(histories)
    else:
        raise ValueError(f"{what}: expected an (M, T, 2) array or a list of (T, 2) arrays, got {type(histories)}")
    out = np.full((len(items), obs_len, 2), np.nan)
    for i, h in enumerate(items):
        h = np.asarray(h, dtype=np.float64)
        if h.ndim != 2 or h.shape[1] != 2 or len(h) == 0:
            raise ValueError(f"{what}[{i}]: expected shape (T, 2) with T >= 1, got {h.shape}")
        h = h[-obs_len:]
        out[i, obs_len - len(h) :] = h
    return out


def load_model(path: Path, device: torch.device | str = "cpu") -> RTMCT:
    """An RTMCT from a shipped weight file or a training checkpoint (``{"config": .., "model": ..}``)."""
    path = Path(path)
    blob = load_torch_file(path, "RTMCT weights", device)
    if not isinstance(blob, dict) or "config" not in blob or "model" not in blob:
        raise ValueError(f"{path}: not an RTMCT weight file (needs 'config' and 'model')")
    try:
        model = RTMCT(RTMCTConfig.from_dict(blob["config"]))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not isinstance(blob["model"], dict) or not all(isinstance(v, torch.Tensor) for v in blob["model"].values()):
        raise ValueError(f"{path}: 'model' is not a state dict (name -> tensor)")
    state = {k: v.float() for k, v in blob["model"].items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the config stored with them ({str(exc)[:200]})") from None
    return model.to(device).eval()


class Predictor:
    def __init__(
        self,
        model: RTMCT,
        top_k: int | None = None,
        device: torch.device | str = "cpu",
        fast: bool = True,
        threads: int | None = 1,
    ):
        self.model = model.to(device).eval()
        self.cfg: RTMCTConfig = model.cfg
        self.top_k = top_k  # modes returned per agent (None: all 49), highest score first
        self.device = torch.device(device)
        # fast: RTMCT.forward_fast on the neighbour slots cut to the frame's largest count; False: the readable
        # RTMCT.forward_reference on cfg.max_neighbors slots (same predictions, kept for tests and benchmarks)
        self.fast = fast
        self._slot_of = {int(c): i for i, c in enumerate(self.cfg.classes)}  # ObjectClass value -> class slot
        # torch intra-op threads during a prediction (the process's setting is restored after it): a frame's ops are
        # too small to split, and on the 2-core machine one thread was faster than two at 10, 50 and 100 agents
        # (`simval bench predictor`: 5.3 vs 5.7 ms at 50 agents, quiet machine). None: the process's setting.
        if threads is not None and threads < 1:
            raise ValueError(f"threads must be >= 1 or None, got {threads}")
        self.threads = threads

    @classmethod
    def from_file(
        cls, path: Path, top_k: int | None = None, device: torch.device | str = "cpu", threads: int | None = 1
    ) -> Predictor:
        return cls(load_model(path, device), top_k=top_k, device=device, threads=threads)

    def predict(
        self,
        histories,
        labels,
        track_ids=None,
        robot_history: np.ndarray | None = None,
        top_k: int | None = None,
    ) -> Predictions:
        """histories: (M, T, 2) world xy (NaN = not observed) or a list of (T_i, 2); labels (M,) ``ObjectClass``
        values; track_ids (M,) (default 0..M-1); robot_history (T_r, 2) world xy of the robot, a neighbour only.

        Returns ``Predictions`` with trajs (M, K, pred_len, 2) world xy and scores (M, K) summing to 1.
        """
        cfg = self.cfg
        k = top_k or self.top_k or cfg.num_modes
        if not 1 <= k <= cfg.num_modes:
            raise ValueError(f"top_k must be in 1..{cfg.num_modes}, got {k}")
        labels = np.asarray(labels, dtype=np.int64).reshape(-1)
        hist = stack_histories(histories, cfg.obs_len)
        M = len(hist)
        if len(labels) != M:
            raise ValueError(f"labels: {len(labels)} labels for {M} histories")
        ids = np.arange(M) if track_ids is None else np.asarray(track_ids, dtype=np.int64).reshape(-1)
        if len(ids) != M:
            raise ValueError(f"track_ids: {len(ids)} ids for {M} histories")
        if M == 0:
            return Predictions(
                track_ids=ids,
                labels=labels,
                trajs=np.zeros((0, k, cfg.pred_len, 2)),
                scores=np.zeros((0, k)),
                dt=cfg.dt,
            )
        slots = np.array([self._slot_of.get(int(c), -1) for c in labels])
        if (slots < 0).any():
            cfg.class_slot(int(labels[np.argmin(slots)]))  # raises the ValueError naming the unknown class
        self._check(hist, ids)
        robot = robot_cls = None
        if robot_history is not None:
            robot = stack_histories([robot_history], cfg.obs_len, "robot_history")
            if np.isinf(robot).any():
                raise ValueError("robot_history: infinite value")
            robot_cls = np.array([cfg.robot_slot])
        b = build_agent_batch(cfg, hist, slots, robot, robot_cls, compact=self.fast)
        before = torch.get_num_threads()
        if self.threads is not None and self.threads != before:
            torch.set_num_threads(self.threads)
        try:
            trajs, scores = self._forward(b, k)
        finally:
            if torch.get_num_threads() != before:
                torch.set_num_threads(before)
        scores = scores.double().cpu().numpy()
        scores = scores / scores.sum(axis=1, keepdims=True)
        world = to_world(trajs.double().cpu().numpy(), b.origin, b.angle)
        return Predictions(track_ids=ids, labels=labels, trajs=world, scores=scores, dt=cfg.dt)

    def _forward(self, b, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The model on an ``AgentBatch``: the k best modes, highest first: trajs (M, k, T, 2), scores (M, k)."""
        cfg = self.cfg
        with torch.inference_mode():
            t = lambda a: torch.as_tensor(a, device=self.device)  # noqa: E731
            inputs = (t(b.obs), t(b.cls), t(b.nbr), t(b.nbr_cls), t(b.nbr_mask))
            if self.fast:  # the trajectory head on the k returned modes only
                trajs, scores = self.model.forward_fast(*inputs, top_k=k)
            else:
                trajs, scores = self.model.forward_reference(*inputs)
                scores, order = scores.topk(k, dim=1)  # (M, k), highest first
                trajs = torch.gather(trajs, 1, order[:, :, None, None].expand(-1, -1, cfg.pred_len, 2))
        return trajs, scores

    def _check(self, hist: np.ndarray, ids: np.ndarray) -> None:
        if np.isinf(hist).any():
            i = int(np.argwhere(np.isinf(hist))[0, 0])
            raise ValueError(f"track {ids[i]}: history has an infinite position")
        current = np.isfinite(hist[:, -1]).all(-1)
        if not current.all():
            i = int(np.argmin(current))
            raise ValueError(f"track {ids[i]}: the current (last) position is NaN")
        count = np.isfinite(hist).all(-1).sum(-1)
        if (count < self.cfg.min_obs).any():
            i = int(np.argmin(count >= self.cfg.min_obs))
            raise ValueError(
                f"track {ids[i]}: {count[i]} observed position(s), RTMCT needs at least T_min = {self.cfg.min_obs}"
            )


__all__ = ["Predictor", "load_model", "stack_histories"]
