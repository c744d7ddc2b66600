"""SimpleTrack configurations: one frozen ``ClassConfig`` per object class, gathered in a ``TrackerConfig``.

Presets:
- ``paper_diou_config``: the paper's tracker (3D DIoU, Hungarian, two stages at scores 0.5 / 0.1, max_age 4,
  min_hits 2, the released Kalman noise in (m/s)^2: ``released_simpletrack_kalman``).
- ``sim_config``: the paper's tracker with a track life that outlives occlusions, for the simulator's oracle modes
  (max_age 80, min_hits 1, centre distance < 2 m), chosen on simulated seeds by ``scripts/select_sim_tracker.py``.
- ``simpletrack_config``: the original SimpleTrack defaults (3D GIoU > -0.5, score 0.7, max_age 2, min_hits 3,
  NMS 0.25).
- ``kitti_config``: per-class settings for KITTI with PointRCNN detections, chosen by cross-validation
  (``simval.bench.tracking_kitti_cv``).
- ``ab3dmot_kitti_config``: AB3DMOT's published per-class KITTI / PointRCNN settings in this tracker, for comparison.

The released filters (SimpleTrack, the paper's GPU version, AB3DMOT) hold velocities in metres per frame; ours are in
m/s, so their velocity variances are converted with ``per_frame_velocity_var`` (x 100 at 10 Hz).

Affinities are "higher is better"; a detection-track pair may match only when its affinity is strictly above the
class's threshold (centre distance enters as its negative, so ``match_threshold=-2.0`` means "closer than 2 m").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import Enum

from perception.core.classes import CLASS_NAMES, NUM_CLASSES, ObjectClass


class Affinity(Enum):
    """Detection-track similarity of the association step."""

    IOU_BEV = "iou_bev"  # rotated IoU in x-y, in [0, 1]
    IOU_3D = "iou_3d"  # rotated 3D IoU, in [0, 1]
    GIOU_BEV = "giou_bev"  # generalised IoU in x-y, in [-1, 1]
    GIOU_3D = "giou_3d"  # SimpleTrack's 3D GIoU (enclosing volume = BEV hull x enclosing height), in [-1, 1]
    DIOU_3D = "diou_3d"  # 3D IoU - d^2 / c^2, centre distance in x, y, z, in [-1, 1]
    CENTRE_DISTANCE = "centre_distance"  # minus the 3D centre distance, metres


class Matching(Enum):
    """How the detection x track affinity matrix becomes matches."""

    HUNGARIAN = "hungarian"  # maximum total margin over the threshold (scipy linear_sum_assignment)
    GREEDY = "greedy"  # best pair first, SimpleTrack's greedy matcher


class EgoMotion(Enum):
    """Frame the track states live in."""

    WORLD = "world"  # detections moved to the world frame with the ego pose; states, headings, velocities there
    POSITIONS = "positions"  # AB3DMOT: states in the current sensor frame; at each frame only the tracks' positions
    # are moved by the ego motion since the previous frame (headings and velocities are not rotated)


FRAME_PERIOD = 0.1  # s: the 10 Hz LiDAR frames the released per-frame filters ran at (KITTI, the wheelchair)


def per_frame_velocity_var(var: float, dt: float = FRAME_PERIOD) -> float:
    """A velocity variance in per-frame units ((m/frame)^2) -> the same variance in (m/s)^2.

    The released filters (SimpleTrack, the paper's GPU version, AB3DMOT) move the centre by ``v`` per prediction, so
    their velocity is in m/frame; ours moves it by ``v * dt`` with ``v`` in m/s, i.e. ``v_s = v_frame / dt``, and a
    variance is multiplied by ``(1 / dt)^2`` (100 at dt = 0.1 s: 1 (m/frame)^2 = 100 (m/s)^2). With that, and the
    process noise added once per prediction in both, our filter at frame period ``dt`` is the released one exactly.
    Positions, sizes and the yaw need no conversion.
    """
    if not dt > 0:
        raise ValueError(f"dt: the frame period must be > 0 s, got {dt}")
    rate = 1.0 / dt  # frames per second (computed first: 1 / 0.1 is exactly 10, so 1e4 -> 1e6 and 0.01 -> 1 exactly)
    return var * rate * rate


@dataclass(frozen=True)
class KalmanConfig:
    """Constant-velocity Kalman filter on [x, y, z, l, w, h, yaw, vx, vy, vz] (velocities in m/s)."""

    init_var: float = 10.0  # initial variance of the measured components (m^2, rad^2)
    init_vel_var: float = 10_000.0  # initial variance of the velocities ((m/s)^2): unknown at birth
    process_var: float = 1.0  # process noise of the measured components per prediction step
    process_vel_var: float = 1.0  # process noise of the velocities per prediction step ((m/s)^2)
    measurement_var: float = 1.0  # measurement noise of every measured component
    bottom_anchor: bool = False  # filter the centre of the box's bottom face (z - h / 2) instead of its centre, as
    # AB3DMOT does with KITTI camera boxes (their location is the bottom centre): the filtered centre height then
    # depends on the filtered h, and position and size gains differ, so the two choices give different boxes


@dataclass(frozen=True)
class ClassConfig:
    """Tracking settings of one object class."""

    affinity: Affinity = Affinity.DIOU_3D
    match_threshold: float = -0.2  # stage 1: a pair matches only if affinity > this
    matching: Matching = Matching.HUNGARIAN
    threshold_after_matching: bool = False  # AB3DMOT / SimpleTrack's rule: match on the raw affinities of every
    # same-class pair and drop matches at or below the threshold afterwards (False: only pairs above the threshold
    # take part; see ``association``). The same for greedy matching; it changes Hungarian matches
    score_threshold: float = 0.5  # stage 1 detections (that can also start tracks) have score >= this
    second_stage_score: float | None = 0.1  # stage 2 detections have second_stage_score <= score < score_threshold;
    # None switches the second stage off
    second_stage_threshold: float = -0.2  # stage 2: affinity a low-score detection needs to extend a track
    second_stage_update: bool = False  # stage 2 corrects the filter with the low-score box (False: with its own
    # prediction, as the paper's released code)
    max_age: int = 4  # a track survives this many consecutive frames without a match; removed at the next miss
    min_hits: int = 2  # matches (the birth included) before a track is confirmed and reported
    score_decay: float = 0.01  # a track's score is multiplied by this at every frame without a stage-1 match
    nms_threshold: float | None = None  # BEV IoU of same-class NMS before tracking; None switches NMS off
    output_extended: bool = True  # report confirmed tracks kept alive by a stage-2 detection (at their prediction)
    output_coasted: int = 0  # also report a confirmed track for up to this many consecutive frames without any
    # match, at its prediction and its decayed score; 0: only tracks matched, extended or born this frame.
    # AB3DMOT reports every track it keeps (output_coasted >= max_age, score_decay 1.0)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)

    def __post_init__(self) -> None:
        if self.affinity in (Affinity.IOU_BEV, Affinity.IOU_3D) and self.match_threshold < 0:
            raise ValueError(f"match_threshold: an IoU affinity needs a threshold >= 0, got {self.match_threshold}")
        if self.max_age < 0:
            raise ValueError(f"max_age: must be >= 0 frames, got {self.max_age}")
        if self.output_coasted < 0:
            raise ValueError(f"output_coasted: must be >= 0 frames, got {self.output_coasted}")
        if self.min_hits < 1:
            raise ValueError(f"min_hits: must be >= 1, got {self.min_hits}")
        if self.second_stage_score is not None:
            if self.second_stage_score > self.score_threshold:
                raise ValueError(
                    f"second_stage_score {self.second_stage_score} must not exceed "
                    f"score_threshold {self.score_threshold}"
                )
            if self.affinity in (Affinity.IOU_BEV, Affinity.IOU_3D) and self.second_stage_threshold < 0:
                raise ValueError(
                    f"second_stage_threshold: an IoU affinity needs a threshold >= 0, got {self.second_stage_threshold}"
                )
        if self.nms_threshold is not None and not 0.0 < self.nms_threshold <= 1.0:
            raise ValueError(f"nms_threshold: must be in (0, 1] or None, got {self.nms_threshold}")


@dataclass(frozen=True)
class TrackerConfig:
    """Per-class settings, indexed by ``ObjectClass`` (Pedestrian, Car, Cyclist)."""

    classes: tuple[ClassConfig, ...] = (ClassConfig(), ClassConfig(), ClassConfig())
    name: str = "custom"
    ego_motion: EgoMotion = EgoMotion.WORLD

    def __post_init__(self) -> None:
        if len(self.classes) != NUM_CLASSES:
            raise ValueError(f"classes: need one ClassConfig per class {CLASS_NAMES}, got {len(self.classes)}")

    def for_class(self, label: int) -> ClassConfig:
        return self.classes[int(label)]

    def with_class(self, label: ObjectClass, cfg: ClassConfig) -> TrackerConfig:
        classes = list(self.classes)
        classes[int(label)] = cfg
        return replace(self, classes=tuple(classes))


def released_simpletrack_kalman() -> KalmanConfig:
    """The Kalman noise of the paper's released SimpleTrack, in our units.

    Released (per-frame units, velocities in m/frame): P0 identity with the velocity block x 1000, then all x 10
    (10 for the measured components, 1e4 (m/frame)^2 for the velocities); Q identity (1 (m/frame)^2 for the
    velocities); R identity. In (m/s)^2 at 10 Hz: initial velocity variance 1e6, process velocity variance 100.
    """
    return KalmanConfig(
        init_var=10.0,
        init_vel_var=per_frame_velocity_var(10.0 * 1000.0),
        process_var=1.0,
        process_vel_var=per_frame_velocity_var(1.0),
        measurement_var=1.0,
    )


def paper_diou_config() -> TrackerConfig:
    """The paper's tracker (released code's DIoU configuration and Kalman noise), one setting for every class."""
    cfg = ClassConfig(kalman=released_simpletrack_kalman())
    return TrackerConfig(classes=(cfg,) * NUM_CLASSES, name="paper-diou")


def sim_config() -> TrackerConfig:
    """The paper's tracker with a track life for the simulator's oracle modes, one setting for every class.

    The oracle is a perfect detector of what the sensors see, so an agent hidden behind a pillar or a group has no
    box until it is seen again; with ``max_age`` 4 (0.4 s) its track dies and it comes back under a new id. Changes
    against ``paper_diou_config``: a track survives 80 frames (8 s) without a match (it is not reported meanwhile:
    ``output_coasted`` stays 0), is reported from its first detection (``min_hits`` 1: oracle boxes are true), and
    matches on centre distance below 2 m (a DIoU gate of -0.2 is about 1.1 m for pedestrians, short of where a
    coasted track's constant-velocity prediction and the reappearing agent can be apart). Chosen by
    ``scripts/select_sim_tracker.py`` among max_age 4 / 20 / 80 / 160 / 320, min_hits 1 / 2 and the two gates, by
    IDF1 on the oracle streams of seeds 1-3 of the ``corridor`` and ``crowd`` scenarios (longer lives tie with 80);
    its held-out figures (seeds 11-13) are in docs/tracking.md.
    """
    base = paper_diou_config()
    cls = tuple(
        replace(
            c,
            max_age=80,
            min_hits=1,
            affinity=Affinity.CENTRE_DISTANCE,
            match_threshold=-2.0,
            second_stage_threshold=-2.0,
        )
        for c in base.classes
    )
    return TrackerConfig(classes=cls, name="sim")


def simpletrack_config() -> TrackerConfig:
    """The original SimpleTrack defaults (its Waymo vehicle configuration), for every class."""
    cfg = ClassConfig(
        affinity=Affinity.GIOU_3D,
        match_threshold=-0.5,
        matching=Matching.HUNGARIAN,
        score_threshold=0.7,
        second_stage_score=0.1,
        second_stage_threshold=-0.5,
        max_age=2,
        min_hits=3,
        nms_threshold=0.25,
    )
    return TrackerConfig(classes=(cfg,) * NUM_CLASSES, name="simpletrack")


def kitti_config() -> TrackerConfig:
    """Per-class settings for KITTI with PointRCNN detections (scores as probabilities, sigmoid of the logits).

    Chosen by ``simval bench tracking-kitti --cv`` among small changes of AB3DMOT's settings, by sAMOTA (per-track
    means computed once, see ``simval.metrics.tracking.evaluate_amota``) on the ten KITTI tracking training sequences
    plus all eleven val sequences (the choice a user running on other data would make; the val figure of the choice
    procedure is its 4-fold cross-validation over val sequences, see ``simval.bench.tracking_kitti_cv`` and
    docs/tracking.md). Changes against ``ab3dmot_kitti_config``: cars use SimpleTrack's two stages (detections of
    score >= 0.5 start, confirm and update tracks, the others only extend tracks left unmatched) and are reported
    from their first detection (min_hits 1); pedestrians are kept one frame longer (max_age 4, i.e. AB3DMOT's 5);
    pedestrians and cyclists, while coasting, are reported with their score halved per missed frame. Tracked in the
    world frame (AB3DMOT moves only positions with the ego motion).
    """
    ab = ab3dmot_kitti_config()
    car_ab = ab.for_class(ObjectClass.CAR)
    two_stage = {"score_threshold": 0.5, "second_stage_score": 0.0, "second_stage_threshold": car_ab.match_threshold}
    car = replace(car_ab, min_hits=1, **two_stage)
    ped = replace(ab.for_class(ObjectClass.PEDESTRIAN), max_age=4, output_coasted=4, score_decay=0.5)
    cyc = replace(ab.for_class(ObjectClass.CYCLIST), score_decay=0.5)
    by_class = {ObjectClass.PEDESTRIAN: ped, ObjectClass.CAR: car, ObjectClass.CYCLIST: cyc}
    return TrackerConfig(classes=tuple(by_class[c] for c in ObjectClass), name="kitti")


def ab3dmot_kitti_config() -> TrackerConfig:
    """AB3DMOT's own per-class settings for KITTI with PointRCNN detections, expressed in this tracker.

    AB3DMOT (its ``get_param`` for KITTI / pointrcnn): Car 3D GIoU > -0.2, Hungarian, min_hits 3, max_age 2;
    Pedestrian 3D GIoU > -0.4, greedy, min_hits 1, max_age 4; Cyclist centre distance < 2 m, Hungarian, min_hits 3,
    max_age 4. Every detection is used (no score threshold, one stage), a track keeps the score of its last
    detection and is reported while it is kept. AB3DMOT removes a track once ``time_since_update >= max_age``, so
    its max_age N is ``max_age = N - 1`` here, with ``output_coasted = max_age``. Its implementation's rules too:
    assignment on the raw affinities then the threshold, its Kalman noise on the bottom-face centre, positions-only
    ego compensation. Given camera-frame boxes and AB3DMOT's ego-motion estimate, this preset reproduces AB3DMOT's
    KITTI val output box for box (``simval bench tracking-kitti --config ab3dmot --ab3dmot-ego``). These settings
    were chosen by AB3DMOT's authors; they are a baseline, and the start of ``kitti_config``'s search.
    """
    # AB3DMOT's filter: P0 10 (velocities 10 x 1000 (m/frame)^2: 1e6 (m/s)^2 at 10 Hz), Q 1 (velocities 0.01
    # (m/frame)^2: 1 (m/s)^2), R 1, on the bottom-face centre of KITTI's camera boxes
    kalman = KalmanConfig(
        init_vel_var=per_frame_velocity_var(10.0 * 1000.0),
        process_vel_var=per_frame_velocity_var(0.01),
        bottom_anchor=True,
    )
    common = {
        "score_threshold": 0.0,
        "second_stage_score": None,
        "score_decay": 1.0,
        "threshold_after_matching": True,
        "kalman": kalman,
    }
    car = ClassConfig(
        affinity=Affinity.GIOU_3D,
        match_threshold=-0.2,
        matching=Matching.HUNGARIAN,
        min_hits=3,
        max_age=1,
        output_coasted=1,
        **common,
    )
    ped = ClassConfig(
        affinity=Affinity.GIOU_3D,
        match_threshold=-0.4,
        matching=Matching.GREEDY,
        min_hits=1,
        max_age=3,
        output_coasted=3,
        **common,
    )
    cyc = ClassConfig(
        affinity=Affinity.CENTRE_DISTANCE,
        match_threshold=-2.0,
        matching=Matching.HUNGARIAN,
        min_hits=3,
        max_age=3,
        output_coasted=3,
        **common,
    )
    by_class = {ObjectClass.PEDESTRIAN: ped, ObjectClass.CAR: car, ObjectClass.CYCLIST: cyc}
    classes = tuple(by_class[c] for c in ObjectClass)
    return TrackerConfig(classes=classes, name="ab3dmot-kitti", ego_motion=EgoMotion.POSITIONS)
