"""The perception pipeline of one frame: detector -> tracker -> predictor, with per-stage timing.

Modes (``PerceptionMode``):
- ``full``: the detector runs on the frame (UniMT or any ``Frame -> Detections`` callable);
- ``oracle``: the caller's truth boxes (as ``Detections``, ego frame) go into the tracker and predictor unchanged;
- ``noisy-oracle``: the truth boxes with seeded position / size / yaw noise, misses and false positives.

The pipeline never sees ground truth types from a simulator: the oracle modes take the truth already converted to
``Detections`` by the caller. Track histories (world xy) are kept here, per frame of the predictor's window, and
resampled to its step ``dt`` before each prediction (``resample``; a frame where a track was not reported is NaN).
Tracks with fewer observed positions than the predictor needs (new tracks) get a constant-velocity prediction from
the tracker's velocity, so every reported track has a future.

Any object with ``cfg`` (obs_len, pred_len, dt, min_obs) and ``predict(histories, labels, track_ids, robot_history,
top_k) -> Predictions`` is a predictor (``perception.prediction.predictor.Predictor`` for RTMCT;
``ConstantVelocityPredictor`` when no weights are shipped). ``build_pipeline(config, rtmct_weights, unimt_weights)``
assembles one from weight files and returns notes saying what ran (the CV baseline, untrained UniMT weights).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from perception.core.boxes import wrap_angle
from perception.core.classes import NUM_CLASSES, ObjectClass
from perception.core.types import Detections, Frame, Predictions, Tracks


class PerceptionMode(Enum):
    FULL = "full"  # detector on the sensor frame
    ORACLE = "oracle"  # truth boxes as detections
    NOISY_ORACLE = "noisy-oracle"  # truth boxes with noise, misses and false positives

    @classmethod
    def parse(cls, value: str | PerceptionMode) -> PerceptionMode:
        if isinstance(value, PerceptionMode):
            return value
        try:
            return cls(value)
        except ValueError:
            raise ValueError(
                f"unknown perception mode {value!r}; expected one of {', '.join(m.value for m in cls)}"
            ) from None


# (l, w, h) m of false-positive boxes per class
TYPICAL_SIZE: dict[ObjectClass, tuple[float, float, float]] = {
    ObjectClass.PEDESTRIAN: (0.6, 0.6, 1.7),
    ObjectClass.CAR: (4.4, 1.8, 1.5),
    ObjectClass.CYCLIST: (1.8, 0.6, 1.7),
}


@dataclass(frozen=True)
class OracleNoise:
    """Corruption of truth boxes in the ``noisy-oracle`` mode."""

    position_sigma: float = 0.15  # m, std of the centre error in x, y and z
    size_sigma: float = 0.05  # relative std of l, w, h (multiplicative, clipped to +-3 sigma)
    yaw_sigma: float = 0.05  # rad, std of the heading error
    miss_prob: float = 0.1  # probability that a truth box is not detected
    false_positives: float = 0.5  # mean number of false positives per frame (Poisson)
    fp_range: tuple[float, float, float, float] = (0.0, 15.0, -10.0, 10.0)  # x min/max, y min/max (m, ego frame)
    score_range: tuple[float, float] = (0.5, 1.0)  # uniform scores of true detections
    fp_score_range: tuple[float, float] = (0.3, 0.7)  # uniform scores of false positives

    def __post_init__(self):
        for name in ("position_sigma", "size_sigma", "yaw_sigma", "false_positives"):
            if getattr(self, name) < 0:
                raise ValueError(f"OracleNoise.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.miss_prob <= 1.0:
            raise ValueError(f"OracleNoise.miss_prob must be in [0, 1], got {self.miss_prob}")
        for name in ("score_range", "fp_score_range"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(f"OracleNoise.{name} must satisfy 0 <= lo <= hi <= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class PipelineConfig:
    mode: PerceptionMode = PerceptionMode.ORACLE
    noise: OracleNoise = field(default_factory=OracleNoise)
    seed: int = 0  # noisy-oracle: frame i draws from Generator([seed, i])
    top_k: int = 5  # predicted modes per agent
    history_seconds: float = 3.0  # s of track history kept per track
    predict_classes: tuple[ObjectClass, ...] = (ObjectClass.PEDESTRIAN, ObjectClass.CAR, ObjectClass.CYCLIST)
    model_agents: int | None = None  # the predictor model runs on this many tracks nearest the ego (None: all);
    # the others get the tracker's constant velocity (the model's cost grows with the number of agents)


@dataclass(slots=True)
class StageTimes:
    """Wall time of each stage of one frame, ms."""

    detect: float = 0.0
    track: float = 0.0
    predict: float = 0.0

    @property
    def total(self) -> float:
        return self.detect + self.track + self.predict

    def as_dict(self) -> dict[str, float]:
        return {"detect": self.detect, "track": self.track, "predict": self.predict, "total": self.total}


@dataclass(slots=True)
class PipelineOutput:
    detections: Detections
    tracks: Tracks  # world frame
    predictions: Predictions  # world xy, one entry per track (same order as tracks)
    times: StageTimes


def perturb_detections(
    dets: Detections, noise: OracleNoise, rng: np.random.Generator, ego_height: float = 0.0
) -> Detections:
    """Truth boxes (ego frame) -> noisy detections: misses, box noise, scores, false positives (appended).

    ``ego_height`` (m): height of the ego frame above the ground, for the z of false-positive boxes.
    """
    n = len(dets)
    keep = rng.random(n) >= noise.miss_prob
    boxes = np.asarray(dets.boxes, dtype=np.float64)[keep].copy()
    labels = np.asarray(dets.labels, dtype=np.int64)[keep]
    m = len(boxes)
    boxes[:, :3] += rng.normal(0.0, noise.position_sigma, size=(m, 3))
    scale = np.clip(rng.normal(0.0, noise.size_sigma, size=(m, 3)), -3 * noise.size_sigma, 3 * noise.size_sigma)
    boxes[:, 3:6] *= np.maximum(1.0 + scale, 0.05)
    boxes[:, 6] = wrap_angle(boxes[:, 6] + rng.normal(0.0, noise.yaw_sigma, size=m))
    scores = rng.uniform(*noise.score_range, size=m)

    n_fp = int(rng.poisson(noise.false_positives))
    x0, x1, y0, y1 = noise.fp_range
    fp_labels = rng.integers(0, NUM_CLASSES, size=n_fp)
    sizes = np.array([TYPICAL_SIZE[ObjectClass(int(c))] for c in fp_labels]).reshape(n_fp, 3)
    fp = np.zeros((n_fp, 7))
    fp[:, 0] = rng.uniform(x0, x1, size=n_fp)
    fp[:, 1] = rng.uniform(y0, y1, size=n_fp)
    fp[:, 2] = sizes[:, 2] / 2.0 - ego_height
    fp[:, 3:6] = sizes
    fp[:, 6] = rng.uniform(-np.pi, np.pi, size=n_fp)
    fp_scores = rng.uniform(*noise.fp_score_range, size=n_fp)
    return Detections(
        boxes=np.concatenate([boxes, fp]),
        scores=np.concatenate([scores, fp_scores]),
        labels=np.concatenate([labels, fp_labels]).astype(np.int64),
    )


@dataclass(frozen=True)
class HorizonConfig:
    """The horizon of a predictor, as the pipeline needs it (``RTMCTConfig`` has the same fields)."""

    obs_len: int = 8  # observed frames, the current one included
    pred_len: int = 12  # predicted frames
    dt: float = 0.1  # s between frames
    min_obs: int = 2  # observed frames a history needs


class ConstantVelocityPredictor:
    """Constant velocity from a least-squares fit to the last ``fit_frames`` observed positions; ``num_modes`` modes
    fan the heading by ``+-spread`` rad (scores from a normal density over the offset, the straight mode first)."""

    def __init__(
        self,
        obs_len: int = 8,
        pred_len: int = 12,
        dt: float = 0.1,
        num_modes: int = 1,
        spread: float = 0.3,
        fit_frames: int = 4,
    ):
        self.cfg = HorizonConfig(obs_len, pred_len, dt)
        self.obs_len, self.pred_len, self.dt = obs_len, pred_len, dt
        self.num_modes, self.spread, self.fit_frames = num_modes, spread, fit_frames

    def predict(self, histories, labels, track_ids=None, robot_history=None, top_k: int | None = None) -> Predictions:
        hist = np.asarray(histories, dtype=np.float64).reshape(-1, self.obs_len, 2)  # (M, T, 2), NaN = unobserved
        M = len(hist)
        k = top_k or self.num_modes
        t = np.arange(self.obs_len, dtype=np.float64) * self.dt  # (T,)
        valid = np.isfinite(hist).all(-1)  # (M, T)
        rank = np.cumsum(valid[:, ::-1], axis=1)[:, ::-1]  # valid positions from here to the end
        w = (valid & (rank <= self.fit_frames)).astype(np.float64)  # the last fit_frames valid positions
        n = w.sum(1, keepdims=True)  # (M, 1)
        p = np.nan_to_num(hist)
        t_mean = (w * t).sum(1, keepdims=True) / np.maximum(n, 1)
        p_mean = (w[..., None] * p).sum(1) / np.maximum(n, 1)  # (M, 2)
        dt_ = (t - t_mean) * w  # (M, T)
        denom = (dt_ * (t - t_mean)).sum(1)  # (M,)
        vel = (dt_[..., None] * (p - p_mean[:, None])).sum(1) / np.where(denom > 0, denom, 1.0)[:, None]
        vel[(n[:, 0] < 2) | (denom <= 0)] = 0.0
        offsets = np.concatenate(
            [
                [0.0],
                np.repeat(np.linspace(self.spread / max(k // 2, 1), self.spread, k // 2), 2)
                * np.tile([1.0, -1.0], k // 2),
            ]
        )[:k]
        c, s = np.cos(offsets), np.sin(offsets)
        vk = np.stack([c * vel[:, None, 0] - s * vel[:, None, 1], s * vel[:, None, 0] + c * vel[:, None, 1]], -1)
        steps = (np.arange(1, self.pred_len + 1) * self.dt)[None, None, :, None]
        trajs = hist[:, -1][:, None, None] + steps * vk[:, :, None]  # (M, k, T, 2)
        w = np.exp(-0.5 * (offsets / max(self.spread, 1e-6)) ** 2)
        scores = np.broadcast_to(w / w.sum(), (M, k)).copy()
        ids = np.arange(M) if track_ids is None else np.asarray(track_ids, dtype=np.int64)
        return Predictions(
            track_ids=ids, labels=np.asarray(labels, dtype=np.int64), trajs=trajs, scores=scores, dt=self.dt
        )


class Pipeline:
    """detector -> tracker -> predictor on a stream of frames. Call ``reset()`` between sequences."""

    def __init__(
        self,
        config: PipelineConfig | None = None,
        tracker=None,
        predictor=None,
        detector: Callable[[Frame], Detections] | None = None,
    ):
        from perception.tracking import Tracker

        self.config = cfg = config or PipelineConfig()
        if cfg.mode is PerceptionMode.FULL and detector is None:
            raise ValueError("perception mode 'full' needs a detector (Frame -> Detections); none was given")
        self.detector = detector
        self.tracker = tracker if tracker is not None else Tracker()
        self.predictor = predictor if predictor is not None else ConstantVelocityPredictor(num_modes=cfg.top_k)
        h = self.predictor.cfg  # RTMCTConfig or HorizonConfig
        self.obs_len, self.pred_len, self.dt, self.min_obs = int(h.obs_len), int(h.pred_len), float(h.dt), h.min_obs
        self.reset()

    def reset(self) -> None:
        self.tracker.reset()
        self.frame_times: list[float] = []  # s, frames in the history window, oldest first
        self.frame_tracks: list[dict[int, tuple[float, float]]] = []  # per frame: track id -> world (x, y)
        self.robot_xy: list[tuple[float, float]] = []  # per frame: the ego position (world xy)
        self.frame_count = 0

    def step(self, frame: Frame, oracle: Detections | None = None) -> PipelineOutput:
        """One frame. ``oracle``: truth boxes (ego frame) for the oracle modes (required there, ignored in full)."""
        cfg = self.config
        times = StageTimes()
        t0 = time.perf_counter()
        if cfg.mode is PerceptionMode.FULL:
            dets = self.detector(frame)
        else:
            if oracle is None:
                raise ValueError(f"perception mode {cfg.mode.value!r} needs the truth boxes as Detections (oracle=)")
            if cfg.mode is PerceptionMode.NOISY_ORACLE:
                rng = np.random.default_rng([cfg.seed, self.frame_count])
                dets = perturb_detections(oracle, cfg.noise, rng, ego_height=float(frame.ego_pose[2, 3]))
            else:
                dets = oracle
        t1 = time.perf_counter()
        tracks = self.tracker.update(dets, frame.ego_pose, frame.timestamp)
        t2 = time.perf_counter()
        self._remember(tracks, frame)
        preds = self._predict(tracks, frame.timestamp)
        t3 = time.perf_counter()
        times.detect, times.track, times.predict = (t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3
        self.frame_count += 1
        return PipelineOutput(dets, tracks, preds, times)

    def _remember(self, tracks: Tracks, frame: Frame) -> None:
        t = float(frame.timestamp)
        self.frame_times.append(t)
        self.frame_tracks.append(dict(zip(tracks.track_ids.tolist(), tracks.boxes[:, :2].tolist(), strict=True)))
        self.robot_xy.append((float(frame.ego_pose[0, 3]), float(frame.ego_pose[1, 3])))
        # keep what the predictor's window needs (one frame before it for interpolation), at most history_seconds
        window = min(self.config.history_seconds, self.obs_len * self.dt)
        while len(self.frame_times) > 2 and self.frame_times[1] < t - window - 1e-6:
            self.frame_times.pop(0)
            self.frame_tracks.pop(0)
            self.robot_xy.pop(0)

    def history_matrix(self, track_ids) -> np.ndarray:
        """(M, F, 2) world xy of the tracks at the frames of the window; NaN where a track was not reported."""
        out = np.full((len(track_ids), len(self.frame_times), 2), np.nan)
        ids = [int(i) for i in track_ids]
        for f, tracks in enumerate(self.frame_tracks):
            for m, tid in enumerate(ids):
                xy = tracks.get(tid)
                if xy is not None:
                    out[m, f] = xy
        return out

    def want_times(self, now: float) -> np.ndarray:
        """(obs_len,) s: the predictor's observation times, oldest first, the last one ``now``."""
        return now - (self.obs_len - 1 - np.arange(self.obs_len)) * self.dt

    def _predict(self, tracks: Tracks, now: float) -> Predictions:
        M, K, T = len(tracks), self.config.top_k, self.pred_len
        trajs = np.zeros((M, K, T, 2))
        scores = np.zeros((M, K))
        if M == 0:
            return Predictions(tracks.track_ids.copy(), tracks.labels.copy(), trajs, scores, self.dt)
        times = np.asarray(self.frame_times)
        want = self.want_times(now)
        hist = resample(times, self.history_matrix(tracks.track_ids), want)  # (M, obs_len, 2)
        observed = np.isfinite(hist).all(-1).sum(-1)
        model_ok = (observed >= self.min_obs) & np.isin(tracks.labels, [int(c) for c in self.config.predict_classes])
        if self.config.model_agents is not None and M > self.config.model_agents:
            ego = np.asarray(self.robot_xy[-1])
            rank = np.argsort(np.argsort(np.hypot(*(tracks.boxes[:, :2] - ego).T), kind="stable"), kind="stable")
            model_ok &= rank < self.config.model_agents
        idx = np.nonzero(model_ok)[0]
        if len(idx):
            robot = resample(times, np.asarray(self.robot_xy)[None], want)[0]
            robot = robot[np.isfinite(robot).all(-1)]
            p = self.predictor.predict(
                hist[idx],
                tracks.labels[idx],
                tracks.track_ids[idx],
                robot_history=robot if len(robot) else None,
                top_k=K,
            )
            trajs[idx], scores[idx] = p.trajs, p.scores
        rest = np.nonzero(~model_ok)[0]
        if len(rest):  # too new for the model (or a class it does not predict): the tracker's velocity, one mode
            steps = (np.arange(1, T + 1) * self.dt)[None, :, None]
            trajs[rest, 0] = tracks.boxes[rest, None, :2] + steps * tracks.velocities[rest, None, :2]
            trajs[rest, 1:] = trajs[rest, :1]
            scores[rest, 0] = 1.0
        return Predictions(tracks.track_ids.copy(), tracks.labels.copy(), trajs, scores, self.dt)


def resample(times: np.ndarray, positions: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Positions at other times. times (F,) increasing, positions (M, F, 2) with NaN = not observed, want (T,) ->
    (M, T, 2): the sample at an exact time, else linear interpolation between the two frames around it (NaN if
    either is NaN or the time is outside the frames)."""
    M, F = positions.shape[:2]
    out = np.full((M, len(want), 2), np.nan)
    if F == 0:
        return out
    j = np.searchsorted(times, want - 1e-6)  # (T,) first frame at or after each wanted time
    exact = (j < F) & (np.abs(times[np.minimum(j, F - 1)] - want) < 1e-6)
    between = ~exact & (j > 0) & (j < F)
    if exact.any():
        out[:, exact] = positions[:, j[exact]]
    if between.any():
        jb = j[between]
        a = ((want[between] - times[jb - 1]) / (times[jb] - times[jb - 1]))[None, :, None]
        out[:, between] = positions[:, jb - 1] * (1 - a) + positions[:, jb] * a
    return out


def resample_reference(times, positions, want) -> np.ndarray:
    """Loop version of ``resample``."""
    M, F = positions.shape[:2]
    out = np.full((M, len(want), 2), np.nan)
    for m in range(M):
        for i, w in enumerate(want):
            for f in range(F):
                if abs(times[f] - w) < 1e-6:
                    out[m, i] = positions[m, f]
                    break
                if f > 0 and times[f - 1] < w < times[f]:
                    a = (w - times[f - 1]) / (times[f] - times[f - 1])
                    out[m, i] = positions[m, f - 1] * (1 - a) + positions[m, f] * a
                    break
    return out


def load_predictor(path: Path, top_k: int = 5, device: str = "cpu", classes=tuple(ObjectClass), dt: float = 0.1):
    """The shipped RTMCT, or a constant-velocity predictor when no weights are shipped. Returns (predictor, note).

    Weights must predict every class the tracker emits (``classes``) at the pipeline's frame period ``dt``: a
    pedestrian-only ETH/UCY model in the simulator's pipeline is refused, naming the file and what is missing."""
    if path.is_file():
        from perception.prediction.predictor import Predictor

        predictor = Predictor.from_file(path, top_k=top_k, device=device)
        cfg = predictor.cfg
        missing = [ObjectClass(c).name for c in classes if int(c) not in {int(k) for k in cfg.classes}]
        if missing:
            raise ValueError(
                f"{path}: RTMCT config {cfg.name!r} does not predict {', '.join(missing)} "
                f"(its classes: {', '.join(ObjectClass(int(c)).name for c in cfg.classes)})"
            )
        if abs(cfg.dt - dt) > 1e-9:
            raise ValueError(f"{path}: RTMCT config {cfg.name!r} steps {cfg.dt} s; the pipeline runs at {dt} s")
        return predictor, f"predictor: RTMCT weights {path}"
    return (
        ConstantVelocityPredictor(num_modes=top_k),
        f"predictor: no RTMCT weights at {path}; using the constant-velocity baseline ({top_k} heading modes)",
    )


def load_detector(path: Path, seed: int = 0, device: str = "cpu"):
    """UniMT (``wheelchair_cpu`` config) with the shipped weights, or with untrained weights when none are shipped.
    Returns (detector, note); the note says loudly when the weights are untrained."""
    from perception.detection.checkpoint import read_weights
    from perception.detection.config import wheelchair_cpu
    from perception.detection.detector import Detector

    det = Detector(wheelchair_cpu(), seed=seed, device=device)
    if not path.is_file():
        return det, (
            f"detector: UNTRAINED UniMT weights (none shipped at {path}); detection scores are meaningless "
            "until a trained model is shipped"
        )
    _, state, meta = read_weights(path, det.cfg)  # refuses weights of another config or class set
    det.model.load_state_dict(state)
    det.model.to(device)
    mAP = meta.get("test", {}).get("bev_map")
    figure = f", held-out BEV mAP_R40 {mAP:.1f}" if isinstance(mAP, float) else ""
    return det, f"detector: UniMT weights {path} ({det.cfg.name}, step {meta.get('step', '?')}{figure})"


def build_pipeline(
    config: PipelineConfig, rtmct_weights: Path, unimt_weights: Path, device: str = "cpu"
) -> tuple[Pipeline, list[str]]:
    """Pipeline on ``device`` from weight files. Mode ``full`` builds UniMT; without its weights it runs with
    untrained (random) weights, and says so in the notes (as it says when the CV baseline replaces RTMCT)."""
    from perception.tracking import Tracker

    predictor, note = load_predictor(rtmct_weights, top_k=config.top_k, device=device)
    notes = [f"perception mode: {config.mode.value}", note]
    detector = None
    if config.mode is PerceptionMode.FULL:
        detector, det_note = load_detector(unimt_weights, device=device)
        notes.append(det_note)
    return Pipeline(config, tracker=Tracker(device=device), predictor=predictor, detector=detector), notes
