"""Scores of one closed-loop run: detection, tracking, prediction, navigation and latency, from a ``LoopResult``.

What is scored: the truth the sensors could see (``LoopConfig.oracle_min_points`` LiDAR points or camera visibility)
within ``oracle_range`` of the LiDAR, the same set the oracle modes are given.

- detection: KITTI AP_R40 (3D, moderate difficulty) per class and their mean ``det.mAP`` (%), and the centre-distance
  mAP (%), from ``simval.metrics.detection``;
- tracking: CLEAR MOT / IDF1 (3D IoU >= 0.25, as AB3DMOT) and HOTA of the world-frame tracks,
  ``simval.metrics.tracking``, with the id switches split by cause (occlusion, out of range, association:
  ``simval.report.switches``);
- prediction: minADE_K / minFDE_K / miss rate of the tracks matched to a truth agent in their frame (centre distance
  <= ``match_distance``) against that agent's true future, by horizon, ``simval.metrics.prediction``;
- navigation: success, collisions (the simulator's contact onsets), time to goal, path length, minimum separation and
  discomfort time, ``simval.metrics.navigation``; ``min_separation`` is the signed clearance between the robot's
  footprint and the agents' truth boxes (``simval.report.clearance``: negative = the boxes overlap by that depth),
  ``discomfort_time`` uses discs (the planner's robot radius, agents sqrt(l w) / 2) as CrowdNav;
- latency: per-stage median and 90th percentile (ms) of the pipeline, the planner and the sensors.

``flat()`` gives the names used by ``--fail-under`` (``det.mAP``, ``nav.collisions``, ...).

Detection, tracking and prediction are scored from what the loop scored as it ran (``LoopResult.scoring``,
``simval.report.run_scoring``) with the records it had not yet scored; a result without it is scored from its
records all at once, the reference the streamed figures equal bit for bit (``tests/loop/test_memory.py``).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from perception.core.classes import CLASS_NAMES
from perception.core.types import Tracks, Truth
from simval.loop import LoopResult, seen_truth
from simval.metrics.detection import DetectionSet, RangeFilter, evaluate_detection
from simval.metrics.navigation import NavigationConfig, Stall, is_deadlock, navigation_metrics, stalls
from simval.metrics.tracking import FrameMatchInput, MotCounts, clear_mot, frames_from_boxes, hota
from simval.report import switches
from simval.report.clearance import footprint_clearances
from simval.report.detection_scoring import scored_truth
from simval.report.prediction_scoring import PredictionScoring
from simval.report.run_scoring import TRACK_MIN_IOU, RunScoring


@dataclass
class RunScores:
    detection: dict = field(default_factory=dict)
    tracking: dict = field(default_factory=dict)
    prediction: dict = field(default_factory=dict)
    navigation: dict = field(default_factory=dict)
    latency: dict = field(default_factory=dict)
    pr_curves: dict = field(default_factory=dict)  # class -> (recall (41,), precision (41,)) of the 3D moderate AP
    ade_by_horizon: dict = field(default_factory=dict)  # K -> (seconds (T,), minADE (T,))

    def flat(self) -> dict[str, float]:
        """Every scalar score by its gate name."""
        out = {}
        for group, d in (
            ("det", self.detection),
            ("trk", self.tracking),
            ("pred", self.prediction),
            ("nav", self.navigation),
            ("lat", self.latency),
        ):
            for k, v in d.items():
                if isinstance(v, int | float | bool | np.integer | np.floating):
                    out[f"{group}.{k}"] = float(v)
        return out

    def as_dict(self) -> dict:
        return {
            "detection": self.detection,
            "tracking": self.tracking,
            "prediction": self.prediction,
            "navigation": self.navigation,
            "latency": self.latency,
        }


def _pct(x: float) -> float:
    return float(100.0 * x) if np.isfinite(x) else float("nan")


def _scoring(result: LoopResult) -> RunScoring:
    """What the loop scored as it ran (``LoopResult.scoring``), copied, with the records it had not yet scored (the
    last horizon's worth, or every record of a loop run without streaming) added."""
    cfg = result.config
    min_pts = cfg.oracle_min_points if cfg.sensors else None
    scoring = copy.deepcopy(result.scoring) if result.scoring is not None else None
    if scoring is None:
        scoring = RunScoring(cfg.oracle_range, cfg.sensors)
    for r in result.records[scoring.cursor :]:
        scoring.add(r, seen_truth(r.truth, cfg.oracle_range, min_pts), result.world.ground_truth)
    return scoring


def detection_scores(result: LoopResult, scores: RunScores, scoring: RunScoring | None = None) -> None:
    """The run's detection scores: from ``scoring`` (the loop's, completed by ``_scoring``) when given, else from
    the records' truth and detections all at once (the reference the streamed scores are tested against)."""
    cfg = result.config
    if scoring is not None:
        res, frames = scoring.detection.result(), scoring.detection.frames
    else:
        truths = [scored_truth(r.truth, cfg.sensors) for r in result.records]
        dets = [r.output.detections for r in result.records]
        res = evaluate_detection(
            DetectionSet.from_frames(truths, dets), range_filter=RangeFilter(max_distance=cfg.oracle_range)
        )
        frames = len(truths)
    aps = {}
    for name in CLASS_NAMES:
        curve = res.iou[name]["3d"]["moderate"]
        if curve.num_gt > 0:
            aps[name] = _pct(curve.ap40)
            scores.pr_curves[name] = (np.linspace(0, 1, len(curve.precision)), curve.precision)
    scores.detection = {f"AP.{k}": v for k, v in aps.items()}
    scores.detection["mAP"] = float(np.mean(list(aps.values()))) if aps else float("nan")
    scores.detection["centre_mAP"] = _pct(res.centre_map)
    scores.detection["frames"] = frames


def agent_states(truth: Truth, max_range: float, min_points: int | None) -> dict[int, int]:
    """Track id -> ``switches.SEEN`` / ``UNSEEN`` (in range, no sensor saw it) / ``OUT_OF_RANGE`` of one frame."""
    in_range = np.hypot(truth.boxes[:, 0], truth.boxes[:, 1]) <= max_range
    seen = seen_truth(truth, max_range, min_points)
    state = np.where(seen, switches.SEEN, np.where(in_range, switches.UNSEEN, switches.OUT_OF_RANGE))
    return dict(zip(truth.track_ids.tolist(), state.tolist(), strict=True))


def score_tracks(
    truths: Sequence[Truth], tracks: Sequence[Tracks], max_range: float, min_points: int | None
) -> tuple[dict, MotCounts]:
    """Tracking scores of one sequence of world-frame tracks against the truth the sensors saw (``seen_truth``):
    (the ``RunScores.tracking`` dict, the CLEAR MOT counts), from the whole sequence's boxes at once. The id
    switches are also split by cause (``simval.report.switches``): ``id_switches_occlusion``,
    ``id_switches_out_of_range``, ``id_switches_association``."""
    keeps = [seen_truth(t, max_range, min_points) for t in truths]
    gt_frame = np.concatenate([np.full(int(k.sum()), i) for i, k in enumerate(keeps)] or [np.zeros(0)])
    gt_ids = np.concatenate([t.track_ids[k] for t, k in zip(truths, keeps, strict=True)] or [np.zeros(0)])
    gt_boxes = np.concatenate([t.boxes_world[k] for t, k in zip(truths, keeps, strict=True)] or [np.zeros((0, 7))])
    hyp_frame = np.concatenate([np.full(len(tr), i) for i, tr in enumerate(tracks)] or [np.zeros(0)])
    hyp_ids = np.concatenate([tr.track_ids for tr in tracks] or [np.zeros(0)])
    hyp_boxes = np.concatenate([tr.boxes for tr in tracks] or [np.zeros((0, 7))])
    mot_in, hota_in = frames_from_boxes(
        gt_frame, gt_ids, gt_boxes, hyp_frame, hyp_ids, hyp_boxes, min_iou=TRACK_MIN_IOU, mode="3d"
    )
    # the frames of mot_in are those with truth or tracks; their indices in the sequence
    frame_of = np.union1d(gt_frame, hyp_frame).astype(np.int64)
    return track_scores(mot_in, hota_in, frame_of, [agent_states(t, max_range, min_points) for t in truths])


def track_scores(
    mot_in: Sequence[FrameMatchInput],
    hota_in: Sequence[FrameMatchInput],
    frame_of: np.ndarray,
    states: Sequence[dict[int, int]],
) -> tuple[dict, MotCounts]:
    """``score_tracks`` from the per-frame inputs (``frames_from_boxes``' or ``TrackingScoring.frames()``):
    ``frame_of`` the sequence's frame index of each, ``states`` the agents' states of every frame."""
    mot = clear_mot(mot_in)
    h = hota(hota_in)
    events = [
        replace(e, frame=int(frame_of[e.frame]), last_frame=int(frame_of[e.last_frame]))
        for e in switches.switch_events(mot_in)
    ]
    causes = switches.count_causes(switches.switch_causes(events, states))
    out = {
        "MOTA": _pct(mot.mota),
        "MOTP": float(mot.motp),
        "IDF1": _pct(mot.idf1),
        "HOTA": _pct(h.hota),
        "DetA": _pct(h.deta),
        "AssA": _pct(h.assa),
        "id_switches": int(mot.num_switches),
        **{f"id_switches_{c}": n for c, n in causes.items()},
        "false_positives": int(mot.num_false_positives),
        "misses": int(mot.num_misses),
        "mostly_tracked": int(mot.mostly_tracked),
        "truth_objects": int(mot.num_unique_objects),
    }
    return out, mot


def tracking_scores(result: LoopResult, scores: RunScores, scoring: RunScoring | None = None) -> None:
    """The run's tracking scores: from ``scoring`` when given, else from the records all at once (the reference)."""
    if scoring is not None:
        scores.tracking, _ = track_scores(*scoring.tracking.frames())
        return
    cfg = result.config
    min_pts = cfg.oracle_min_points if cfg.sensors else None
    recs = result.records
    scores.tracking, _ = score_tracks(
        [r.truth for r in recs], [r.output.tracks for r in recs], cfg.oracle_range, min_pts
    )


def prediction_scores(result: LoopResult, scores: RunScores, scoring: RunScoring | None = None) -> None:
    """The run's prediction scores (``simval.report.prediction_scoring``): ``scoring``'s, else the records'."""
    if scoring is not None:
        prediction = scoring.prediction
    else:
        cfg = result.config
        min_pts = cfg.oracle_min_points if cfg.sensors else None
        prediction = PredictionScoring()
        for r in result.records:
            prediction.add(r, seen_truth(r.truth, cfg.oracle_range, min_pts), result.world.ground_truth)
    scores.prediction, by_horizon = prediction.summary()
    scores.ade_by_horizon.update(by_horizon)


def navigation_scores(result: LoopResult, scores: RunScores) -> None:
    world = result.world
    robot = world.robot_history  # (F, 4) t x y yaw at every sensor frame
    hist = world.history
    ids = [a.track_id for a in world.agents]
    agents = np.stack([hist[i][:, 1:3] for i in ids], axis=1) if ids else np.zeros((len(robot), 0, 2))
    radii = np.array([0.5 * np.sqrt(a.size[0] * a.size[1]) for a in world.agents])
    flags = np.zeros(len(robot), bool)
    for c in world.collisions:
        flags[min(int(np.searchsorted(robot[:, 0], c.time - 1e-9)), len(robot) - 1)] = True
    pc = result.config.planner
    cfg = NavigationConfig(
        goal_radius=pc.goal_tolerance, robot_radius=pc.robot_radius, discomfort_distance=pc.discomfort_distance
    )
    nav = navigation_metrics(
        robot[:, 0],
        robot[:, 1:3],
        agents,
        np.asarray(result.scenario.robot.goal),
        cfg,
        agent_radii=radii,
        collisions=flags,
    )
    clearance = footprint_clearances(
        robot, (world.wheelchair.length, world.wheelchair.width), [hist[i] for i in ids], [a.size for a in world.agents]
    )  # (F, A) m, the footprint against the truth boxes
    present = np.isfinite(clearance)
    scores.navigation = {
        "success": float(nav.success),
        "reached_goal": float(nav.reached_goal),
        "collisions": int(len(world.collisions)),
        "time_to_goal": nav.time_to_goal,
        "path_length": nav.path_length,
        "min_separation": float(clearance[present].min()) if present.any() else float("inf"),
        "discomfort_time": nav.discomfort_time,
        "duration": nav.duration,
        "infeasible_plans": int(sum(not r.plan.feasible for r in result.records)),
    }
    scores.navigation.update(stall_scores(result, nav.reached_goal, clearance))


STALL_RADIUS = 0.3  # m: a stall is a stretch within this radius of one place
STALL_TIME = 5.0  # s: the shortest stretch that counts as a stall
DEADLOCK_TIME = 10.0  # s: a missed goal whose last stall lasted this long to the end is a deadlock
AHEAD = 2.5  # m of footprint clearance within which an agent in front of the robot is named as the blocker


def stall_scores(result: LoopResult, reached_goal: bool, clearance: np.ndarray) -> dict:
    """Stalls of the robot, whichever planner drives (``simval.metrics.navigation.stalls``): their count and total
    time, the recovery manoeuvres the planner reported (``Plan.mode`` onsets of rotate / reverse), and whether the
    episode ended in deadlock, with the reason (``deadlock_reason``, a string: kept in report.json, not a gate)."""
    robot = result.world.robot_history
    found = stalls(robot[:, 0], robot[:, 1:3], STALL_RADIUS, STALL_TIME)
    modes = [getattr(r.plan, "mode", "track") for r in result.records]
    onsets = sum(m in ("rotate", "reverse") and (i == 0 or modes[i - 1] != m) for i, m in enumerate(modes))
    last = found[-1] if found else None
    dead = is_deadlock(last, float(robot[-1, 0]), reached_goal, DEADLOCK_TIME)
    out = {
        "stalls": len(found),
        "stalled_time": float(sum(s.duration for s in found)),
        "recoveries": int(onsets),
        "deadlock": float(dead),
    }
    if dead:
        out["deadlock_reason"] = deadlock_reason(result, last, clearance)
    return out


def deadlock_reason(result: LoopResult, stall: Stall, clearance: np.ndarray) -> str:
    """Why the robot stood still: the nearest agent ahead of it when the stall began (class, id, clearance, whether
    it stood), else the planner's feasibility over the stall."""
    world = result.world
    robot = world.robot_history
    k = int(np.searchsorted(robot[:, 0], stall.start - 1e-9))
    x, y, yaw = robot[k, 1:4]
    hist = world.history
    best = None
    for a, info in enumerate(world.agents):
        h = hist[info.track_id]
        dx, dy = h[k, 1] - x, h[k, 2] - y
        gap = clearance[k, a]
        if not np.isfinite(gap) or gap > AHEAD or dx * np.cos(yaw) + dy * np.sin(yaw) <= 0:
            continue
        if best is None or gap < best[0]:
            j = min(k + 10, len(h) - 1)
            speed = float(np.hypot(*(h[j, 1:3] - h[k, 1:3])) / max(h[j, 0] - h[k, 0], 1e-9)) if j > k else 0.0
            best = (float(gap), info, speed)
    span = f"from t = {stall.start:.1f} s to the end ({stall.duration:.1f} s) at ({x:.1f}, {y:.1f})"
    recs = [r for r in result.records if stall.start - 1e-9 <= r.time]
    infeasible = sum(not r.plan.feasible for r in recs)
    plans = f"{infeasible} of its {len(recs)} plans found no feasible motion"
    if best is None:
        return f"deadlock {span}: no agent within {AHEAD} m ahead; {plans}"
    gap, info, speed = best
    what = "standing" if speed < 0.3 else f"moving at {speed:.1f} m/s"
    return f"deadlock {span}: {CLASS_NAMES[int(info.cls)]} {info.track_id} {gap:.1f} m ahead, {what}; {plans}"


def latency_scores(result: LoopResult, scores: RunScores) -> None:
    recs = result.records
    series = {
        "detect": [r.output.times.detect for r in recs],
        "track": [r.output.times.track for r in recs],
        "predict": [r.output.times.predict for r in recs],
        "perception": [r.output.times.total for r in recs],
        "plan": [r.plan_ms for r in recs],
        "sensors": [r.sensor_ms for r in recs],
    }
    out = {}
    for name, v in series.items():
        out[f"{name}_ms"] = float(np.median(v)) if v else float("nan")
        out[f"{name}_p90_ms"] = float(np.percentile(v, 90)) if v else float("nan")
    out["loop_fps"] = len(recs) / result.wall_s if result.wall_s > 0 else float("nan")
    scores.latency = out


def score_run(result: LoopResult) -> RunScores:
    """Every score of a run. What the loop scored as it ran (``LoopResult.scoring``) is completed with the records
    it had not yet scored; a result without it (``scoring=None``) is scored from its records all at once, the
    reference the streamed scores equal bit for bit."""
    if not result.records:
        raise ValueError("score_run: the run has no frames")
    scoring = _scoring(result) if result.scoring is not None else None
    s = RunScores()
    detection_scores(result, s, scoring)
    tracking_scores(result, s, scoring)
    prediction_scores(result, s, scoring)
    navigation_scores(result, s)
    latency_scores(result, s)
    return s
