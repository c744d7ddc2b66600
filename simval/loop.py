"""The closed loop: world -> sensors -> perception pipeline -> planner -> robot command -> world, frame by frame.

``ClosedLoop(scenario, config).run()`` returns a ``LoopResult`` with one ``FrameRecord`` per sensor frame (truth, the
pipeline's outputs, the plan, timings) and the world (its history and collisions), ready for ``simval.report``.
The loop scores the records as it goes (``LoopResult.scoring``) and a scored record keeps only its scalars, unless it
holds one of the kept sensor frames (``let_go``); ``on_frame`` of ``run`` sees every record in full.

Sensors: the LiDAR sweeps every frame; the camera renders every ``camera_every`` frames (its image goes into the
frame, the report and the recording; the ``full`` mode needs every frame). With ``sensors=False`` nothing is rendered
or cast (oracle modes only): the truth boxes within ``oracle_range`` are the oracle's input, which is what the
gymnasium environments use to reach their speed.

The oracle modes feed the truth boxes that the sensors could see: at least ``oracle_min_points`` LiDAR points (or
camera visibility) and within ``oracle_range`` metres of the LiDAR. The oracle is a perfect detector of what the
sensors see: an occluded agent has no box until it is seen again, and keeping its identity across the gap is the
tracker's job; the oracle modes track with SimpleTrack's simulator preset (``sim_config``) for that reason.

Planner: any ``simval.planner.Planner`` (``reset(scenario, seed)`` once, then ``plan(observation)`` every frame); the
built-in ``SamplingPlanner`` with ``LoopConfig.planner`` by default. ``LoopConfig.planner`` also holds the robot's
radius and goal tolerance, which the loop and the scores use whichever planner drives.
"""

from __future__ import annotations

import ctypes
import functools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from perception.core.types import Detections, Frame, Predictions, Tracks, Truth
from perception.pipeline import PerceptionMode, Pipeline, PipelineConfig, PipelineOutput
from perception.pipeline import build_pipeline as build_from_weights
from simval.paths import WEIGHTS_DIR
from simval.planner import (
    Command,
    CostToGo,
    Observation,
    Plan,
    Planner,
    PlannerConfig,
    RobotState,
    SamplingPlanner,
    forecast_from,
)
from simval.planner.costmap import UNREACHABLE, standing_blockers
from simval.planner.sampling import rollout
from simval.report.run_scoring import RunScoring
from simval.world import Scenario, Simulation, World

RTMCT_WEIGHTS = WEIGHTS_DIR / "rtmct" / "sim.pt"  # the shipped RTMCT of the simulator set-up (8 / 12 frames, 10 Hz)
UNIMT_WEIGHTS = WEIGHTS_DIR / "unimt" / "wheelchair_cpu.pt"  # the shipped UniMT (CPU-sized wheelchair config)
CAMERA_SITE = "robot/camera"


@dataclass(frozen=True)
class LoopConfig:
    perception: PipelineConfig = field(default_factory=PipelineConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # the built-in planner; robot radius, goal tolerance
    frames: int | None = None  # sensor frames to run; None: the scenario's duration
    sensors: bool = True  # False: no LiDAR or camera (oracle modes only)
    camera_every: int = 10  # frames between camera renders; 1: every frame; 0: no camera
    oracle_range: float = 20.0  # m, truth farther from the LiDAR is not given to the oracle
    oracle_min_points: int = 1  # LiDAR points a truth box needs to be given to the oracle (with sensors)
    stop_at_goal: bool = True  # end the run when the robot reaches its goal
    costmap_resolution: float = 0.25  # m per cell of the planner's cost-to-go map
    keep_points_every: int = 10  # keep the LiDAR points of every n-th frame in the records (for the report)
    keep_frames: int = 16  # sensor frames the records keep at most (the stride doubles when more would be kept)
    trim_every: int = 100  # frames between returns of the heap's free pages to the system (``release_free_memory``)
    standing_speed: float = 0.3  # m/s, tracked agents slower than this are routed around in the cost-to-go
    local_window: float = 6.0  # m, half size of the window around the robot where they are

    def __post_init__(self):
        if self.frames is not None and self.frames < 1:
            raise ValueError(f"LoopConfig.frames must be >= 1, got {self.frames}")
        if self.camera_every < 0:
            raise ValueError(f"LoopConfig.camera_every must be >= 0, got {self.camera_every}")
        if self.keep_frames < 1:
            raise ValueError(f"LoopConfig.keep_frames must be >= 1, got {self.keep_frames}")
        if self.trim_every < 0:
            raise ValueError(f"LoopConfig.trim_every must be >= 0 (0: never), got {self.trim_every}")
        if self.perception.mode is PerceptionMode.FULL and not self.sensors:
            raise ValueError("LoopConfig: perception mode 'full' needs the sensors (sensors=True)")


@dataclass(slots=True)  # a 10,000-frame run keeps 10,000 of them: no __dict__ each
class FrameRecord:
    index: int
    time: float  # s
    robot: np.ndarray  # (5,) x, y, yaw, v, omega of the base at the frame's time (the plan's start)
    truth: Truth
    oracle: Detections  # truth boxes that the oracle modes were given (ego frame)
    output: PipelineOutput
    plan: Plan
    plan_ms: float
    sensor_ms: float
    frame: Frame | None = None  # kept for at most ``keep_frames`` frames, evenly spread (``ClosedLoop.step``)


@dataclass
class LoopResult:
    scenario: Scenario
    config: LoopConfig
    world: World
    records: list[FrameRecord]
    reached_goal: bool
    goal_time: float | None  # s
    notes: list[str]  # how the perception was assembled (weights used, fallbacks)
    wall_s: float
    scoring: RunScoring | None = None  # what the loop scored as it ran (None: the records are scored at the end)

    @property
    def frame_period(self) -> float:
        return self.scenario.frame_period


def build_pipeline(config: PipelineConfig, device: str = "cpu") -> tuple[Pipeline, list[str]]:
    """``perception.pipeline.build_pipeline`` with the weights shipped in ``weights/``. The oracle modes track with
    SimpleTrack's simulator preset (``sim_config``: a track outlives the occlusions during which the oracle, a
    perfect detector of what the sensors see, has no box for its agent); ``full`` with the paper's tracker."""
    from perception.tracking.config import sim_config
    from perception.tracking.tracker import Tracker

    pipeline, notes = build_from_weights(config, RTMCT_WEIGHTS, UNIMT_WEIGHTS, device)
    tracker = pipeline.tracker.config
    if config.mode is not PerceptionMode.FULL:
        tracker = sim_config()
        pipeline = Pipeline(config, tracker=Tracker(tracker, device=device), predictor=pipeline.predictor)
    notes.append(f"tracker: SimpleTrack preset {tracker.name!r}")
    return pipeline, notes


def seen_truth(truth: Truth, max_range: float, min_points: int | None) -> np.ndarray:
    """(N,) bool: truth within ``max_range`` m of the LiDAR and, when ``min_points`` is given, seen by a sensor (at
    least that many LiDAR points, or visible in the camera). The oracle's input and the scored truth."""
    keep = np.hypot(truth.boxes[:, 0], truth.boxes[:, 1]) <= max_range
    if min_points is not None:
        seen = truth.num_points >= min_points
        if len(truth.visible) == len(truth):
            seen |= truth.visible > 0
        keep &= seen
    return keep


def oracle_detections(truth: Truth, max_range: float, min_points: int | None) -> Detections:
    """The ``seen_truth`` boxes (ego frame) as detections with score 1."""
    keep = seen_truth(truth, max_range, min_points)
    return Detections(truth.boxes[keep].copy(), np.ones(int(keep.sum())), truth.labels[keep].astype(np.int64))


# m beyond ``oracle_range``: truth farther from the LiDAR than range + margin can neither overlap nor lie within a
# matching centre distance (4 m at most) of a box inside the range, so the stored records drop it (scores unchanged)
TRUTH_MARGIN = 10.0


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


# what the records hold in place of what they let go: one shared empty value each, not one per record
NO_CANDIDATES = _frozen(np.zeros((0, 0, 3)))
NO_ROLLOUT = _frozen(np.zeros((0, 3)))
NO_COSTS: Mapping[str, float] = MappingProxyType({})
NO_TRUTH = Truth(**{k: _frozen(v) if isinstance(v, np.ndarray) else v for k, v in vars(Truth()).items()})
NO_DETECTIONS = Detections(*(_frozen(v) for v in vars(Detections()).values()))
NO_TRACKS = Tracks(**{k: _frozen(v) if isinstance(v, np.ndarray) else v for k, v in vars(Tracks()).items()})
_NO_PREDICTIONS: dict[float, Predictions] = {}  # by time step


def no_predictions(dt: float) -> Predictions:
    """The shared empty ``Predictions`` of time step ``dt``."""
    if dt not in _NO_PREDICTIONS:
        p = Predictions(dt=dt)
        _NO_PREDICTIONS[dt] = Predictions(
            **{k: _frozen(v) if isinstance(v, np.ndarray) else v for k, v in vars(p).items()}
        )
    return _NO_PREDICTIONS[dt]


def compact_record(rec: FrameRecord, max_distance: float) -> None:
    """Shrink a record, once its frame has been seen in full, to what the scores and the report read: the truth
    within ``max_distance`` m of the LiDAR (the scored region with ``TRUTH_MARGIN``; agents missing from a frame
    count as out of range) and the plan without the candidate rollouts. Per-frame memory is then that of the
    scored boxes, tracks and predictions (``simval bench memory``)."""
    t = rec.truth
    near = np.hypot(t.boxes[:, 0], t.boxes[:, 1]) <= max_distance
    if not near.all():
        rec.truth = t.select(near)
    plan = rec.plan
    if getattr(plan, "candidates", None) is not None and plan.candidates.size:
        # the rollout is a view of the candidates: a copy of its own lets them go
        rec.plan = replace(plan, candidates=NO_CANDIDATES, rollout=np.array(plan.rollout))


def let_go(rec: FrameRecord) -> None:
    """Drop from a record without its sensor frame, once the loop has scored it (``RunScoring``), what only the
    scoring and the drawings of kept frames read: its truth, the pipeline's detections, tracks and predictions,
    the oracle's input boxes, the plan's rollout and cost terms. What is left is the record's scalars (time, robot
    state, command, feasibility, timings), which the navigation and latency scores and the drawn path read."""
    rec.truth = NO_TRUTH
    rec.oracle = NO_DETECTIONS
    out = rec.output
    rec.output = replace(
        out, detections=NO_DETECTIONS, tracks=NO_TRACKS, predictions=no_predictions(out.predictions.dt)
    )
    plan = rec.plan
    if isinstance(plan, Plan):
        rec.plan = replace(plan, costs=NO_COSTS, rollout=NO_ROLLOUT, candidates=NO_CANDIDATES)


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    try:
        return ctypes.CDLL(None).malloc_trim  # glibc
    except (OSError, AttributeError):
        return None  # another C library: nothing to call


def release_free_memory() -> None:
    """Return the C heap's free pages to the system (glibc's ``malloc_trim(0)``; a no-op elsewhere).

    A long run frees many mid-sized buffers (scored records' arrays, the recorder's sent columns, kept frames let go)
    between buffers that stay; glibc keeps the freed pages resident inside its heaps, so the RSS grew by ~25 MB over a
    run's first 3,000 frames with nothing held (``simval bench memory``). Trimming every ``LoopConfig.trim_every``
    frames releases them; it takes a few milliseconds."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


def costmap_for(world: World, goal, resolution: float, inflation: float) -> CostToGo:
    """Cost-to-go around the map's static obstacles over the region they span with the robot's start and its goal
    (+ 5 m)."""
    ob = world.static_obstacles
    xs = [world.robot.x, goal[0]]
    ys = [world.robot.y, goal[1]]
    if len(ob.boxes):
        ext = np.hypot(ob.boxes[:, 2], ob.boxes[:, 3])
        xs += [(ob.boxes[:, 0] - ext).min(), (ob.boxes[:, 0] + ext).max()]
        ys += [(ob.boxes[:, 1] - ext).min(), (ob.boxes[:, 1] + ext).max()]
    if len(ob.circles):
        xs += [(ob.circles[:, 0] - ob.circles[:, 2]).min(), (ob.circles[:, 0] + ob.circles[:, 2]).max()]
        ys += [(ob.circles[:, 1] - ob.circles[:, 2]).min(), (ob.circles[:, 1] + ob.circles[:, 2]).max()]
    bounds = (min(xs) - 5.0, max(xs) + 5.0, min(ys) - 5.0, max(ys) + 5.0)
    return CostToGo.build(ob, goal, bounds, resolution=resolution, inflation=inflation)


def check_reachable(scenario: Scenario, costmap: CostToGo, start, v_max: float) -> None:
    """Refuse a scenario whose goal cannot be reached within its ``duration`` at the robot's top speed along the
    shortest path around the map's obstacles (the cost-to-go from the start). Raises ValueError naming the file, the
    field and the value, with the least duration the path needs."""
    length = float(costmap(np.asarray(start, dtype=np.float64)[None])[0])
    if not np.isfinite(length) or length >= UNREACHABLE:
        raise ValueError(
            f"{scenario.source or scenario.name}: robot.goal: {[float(v) for v in scenario.robot.goal]} cannot be "
            f"reached from robot.start {[float(v) for v in scenario.robot.start[:2]]} around the map's obstacles"
        )
    need = length / v_max
    if scenario.duration < need:
        raise ValueError(
            f"{scenario.source or scenario.name}: duration: {scenario.duration:g} s is too short to reach the goal: "
            f"the shortest path around the obstacles is {length:.1f} m, {need:.1f} s at {v_max:g} m/s"
        )


def camera_config(scenario: Scenario):
    """The camera of the scenario's ``[sensors.camera]`` table (lighting, exposure, noise), else the default one."""
    from simval.sensors.camera import CameraConfig

    rig = scenario.sensors
    return rig.camera if rig is not None and rig.camera is not None else CameraConfig()


def as_plan(command: Command | Plan, robot: np.ndarray, config: PlannerConfig) -> Plan:
    """A planner's answer as a ``Plan`` for the records: a ``Plan`` as it is; a bare command with the rollout of that
    command over the configured horizon (what the report draws) and no cost terms."""
    if isinstance(command, Plan):
        return command
    v, omega = float(command.v), float(command.omega)
    if not (np.isfinite(v) and np.isfinite(omega)):
        raise ValueError(f"planner returned a non-finite command (v={v}, omega={omega})")
    steps = max(1, int(round(config.horizon / config.rollout_dt)))
    path = rollout(robot[:3], np.array([v]), np.array([omega]), steps, config.rollout_dt)[0]
    return Plan(v=v, omega=omega, feasible=True, costs={}, rollout=path, min_clearance=float("nan"))


class ClosedLoop:
    """One run of a scenario. Build, then ``run()`` (or ``step()`` frame by frame); ``close()`` frees the renderers."""

    def __init__(
        self,
        scenario: Scenario,
        config: LoopConfig | None = None,
        seed: int | None = None,
        pipeline: Pipeline | None = None,
        costmaps: dict | None = None,
        planner: Planner | None = None,
    ):
        """``pipeline``: reuse one (it is reset); ``costmaps``: a dict kept by the caller across runs, holding the
        cost-to-go maps by static obstacles and goal, so a map is built once; ``planner``: what drives the robot
        (reset here with the scenario and the world's seed; default ``SamplingPlanner(config.planner)``)."""
        self.scenario = scenario
        self.config = cfg = config or LoopConfig()
        rig_cfg = None
        if cfg.sensors:
            from simval.sensors.rig import SensorRigConfig

            # the scenario's [sensors] table (LiDAR model and effects, camera timing), else the default rig; the
            # loop scores no LiDAR-visible fraction, so that truth is not computed
            rig_cfg = replace(
                scenario.sensors or SensorRigConfig(),
                camera=camera_config(scenario) if cfg.camera_every == 1 else None,
                seed=scenario.seed if seed is None else int(seed),
                lidar_visibility=False,
            )
        self.sim = Simulation(scenario, seed=seed, sensors=rig_cfg)
        self.world: World = self.sim.world
        if pipeline is None:
            pipeline, self.notes = build_pipeline(cfg.perception)
        else:
            self.notes = [f"perception mode: {pipeline.config.mode.value}"]
        self.pipeline = pipeline
        pipeline.reset()
        self.planner = planner if planner is not None else SamplingPlanner(cfg.planner)
        self.planner.reset(scenario, self.world.seed)
        self.goal = np.asarray(scenario.robot.goal, dtype=np.float64)
        ob = self.world.static_obstacles  # the map's own; parked cars are tracked and routed around locally
        key = (
            ob.boxes.tobytes(),
            ob.circles.tobytes(),
            self.goal.tobytes(),
            cfg.costmap_resolution,
            cfg.planner.robot_radius,
        )
        costmaps = {} if costmaps is None else costmaps
        if key not in costmaps:
            costmaps[key] = costmap_for(self.world, self.goal, cfg.costmap_resolution, cfg.planner.robot_radius)
        self.costmap = costmaps[key]  # cost-to-go to the goal around the static obstacles
        if cfg.frames is None:
            try:
                check_reachable(scenario, self.costmap, (self.world.robot.x, self.world.robot.y), cfg.planner.v_max)
            except ValueError:
                self.sim.close()
                raise
        self.camera = None  # the camera of the periodic snapshots (the rig renders when camera_every == 1)
        if cfg.sensors and cfg.camera_every > 1:
            from simval.sensors.camera import Camera

            self.camera = Camera(self.world.model, camera_config(scenario))
        self.records: list[FrameRecord] = []
        self.keep_stride = max(cfg.keep_points_every, 0)  # records with index % stride == 0 keep their sensor frame
        self.kept: list[int] = []  # indices of the records that hold their sensor frame
        self.scoring = RunScoring(cfg.oracle_range, cfg.sensors)  # records scored once their futures are known
        self.last_frame: Frame | None = None  # the full frame of the last step (records keep only some)
        self.reached_goal = False
        self.goal_time: float | None = None

    def close(self) -> None:
        self.sim.close()
        if self.camera is not None:
            self.camera.close()

    def __enter__(self) -> ClosedLoop:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def num_frames(self) -> int:
        return self.config.frames if self.config.frames is not None else self.scenario.num_frames

    @property
    def done(self) -> bool:
        return len(self.records) >= self.num_frames or (self.reached_goal and self.config.stop_at_goal)

    def robot_state(self) -> np.ndarray:
        r = self.world.robot
        return np.array([r.x, r.y, r.yaw, r.v, r.omega])

    def sense(self) -> tuple[Frame, Truth]:
        """Advance the world one frame period and observe it."""
        cfg, world = self.config, self.world
        i = len(self.records)
        frame, truth = self.sim.step()  # without sensors: truth in the LiDAR site's frame, no points
        if self.camera is not None and i % cfg.camera_every == 0:
            from simval.sensors.camera import make_calib

            cam_pose = world.site_pose(CAMERA_SITE)
            rng = np.random.default_rng([world.seed, i, 1])
            frame.images = [self.camera.render_rgb(world.data, cam_pose, rng)]
            frame.cameras = [make_calib(self.camera.config, frame.ego_pose, cam_pose)]
        return frame, truth

    def local_costmap(self, tracks, xy) -> CostToGo:
        """The cost-to-go with the standing tracked agents near the robot as obstacles (the intrusion cost alone
        leaves the sampling planner stuck behind someone standing on its path)."""
        cfg = self.config
        blockers = standing_blockers(tracks, xy, cfg.standing_speed, cfg.local_window)
        if not len(blockers):
            return self.costmap
        pc = cfg.planner
        return self.costmap.with_blockers(blockers, xy, cfg.local_window, pc.robot_radius + pc.discomfort_distance)

    def observe(self, out: PipelineOutput) -> Observation:
        """The planner's observation of the current frame from the pipeline's outputs."""
        r, pc = self.world.robot, self.config.planner
        return Observation(
            time=float(self.world.time),
            robot=RobotState(float(r.x), float(r.y), float(r.yaw), float(r.v), float(r.omega)),
            goal=self.goal,
            tracks=out.tracks,
            predictions=out.predictions,
            forecast=forecast_from(out.tracks, out.predictions),
            cost_to_go=self.local_costmap(out.tracks, (r.x, r.y)),
            obstacles=self.world.obstacles,
            goal_tolerance=pc.goal_tolerance,
            robot_radius=pc.robot_radius,
        )

    def at_goal(self) -> bool:
        """The robot is within the goal tolerance (``LoopConfig.planner.goal_tolerance``) of its goal."""
        r = self.world.robot
        return float(np.hypot(self.goal[0] - r.x, self.goal[1] - r.y)) <= self.config.planner.goal_tolerance

    def perceive(self) -> tuple[Frame, Truth, Detections, PipelineOutput, float]:
        """Advance one frame, observe it and run the pipeline: (frame, truth, oracle input, outputs, sensor ms)."""
        cfg = self.config
        t0 = time.perf_counter()
        frame, truth = self.sense()
        t1 = time.perf_counter()
        oracle = oracle_detections(truth, cfg.oracle_range, cfg.oracle_min_points if cfg.sensors else None)
        out = self.pipeline.step(frame, oracle=oracle)
        self.last_frame = frame
        return frame, truth, oracle, out, (t1 - t0) * 1e3

    def step(self) -> FrameRecord:
        """One frame of the loop with the planner choosing the command."""
        cfg = self.config
        frame, truth, oracle, out, sensor_ms = self.perceive()
        robot = self.robot_state()  # at the frame's time, where the plan starts
        t2 = time.perf_counter()
        plan = as_plan(self.planner.plan(self.observe(out)), robot, cfg.planner)
        t3 = time.perf_counter()
        if self.at_goal():
            if not self.reached_goal:
                self.reached_goal, self.goal_time = True, float(self.world.time)
            self.world.set_robot_command(0.0, 0.0)
        else:
            self.world.set_robot_command(plan.v, plan.omega)
        i = len(self.records)
        if self.records:
            compact_record(self.records[-1], cfg.oracle_range + TRUTH_MARGIN)  # on_frame has seen it in full
        keep = self.keep_stride > 0 and i % self.keep_stride == 0
        rec = FrameRecord(
            i,
            float(frame.timestamp),
            robot,
            truth,
            oracle,
            out,
            plan,
            (t3 - t2) * 1e3,
            sensor_ms,
            frame if keep else None,
        )
        self.records.append(rec)
        if keep:
            self._keep_frame(i)
        self._score_records()
        if cfg.trim_every and (i + 1) % cfg.trim_every == 0:
            release_free_memory()
        return rec

    def _score_records(self) -> None:
        """Score every earlier record whose prediction horizon the truth history now covers (its predictions,
        detections and tracks: the same figures as scoring the run at its end), and let go of what only the
        scoring needed (``let_go``)."""
        scoring, records = self.scoring, self.records
        cfg = self.config
        gt = self.world.ground_truth
        last = gt.last_sample_time
        min_pts = cfg.oracle_min_points if cfg.sensors else None
        while scoring.cursor < len(records) - 1 and scoring.ready(records[scoring.cursor], last):
            rec = records[scoring.cursor]
            scoring.add(rec, seen_truth(rec.truth, cfg.oracle_range, min_pts), gt)
            if rec.frame is None:
                let_go(rec)

    def _keep_frame(self, i: int) -> None:
        """Record ``i`` keeps its sensor frame; beyond ``keep_frames`` kept, the stride doubles and the frames off it
        are let go, so the kept frames stay evenly spread over the run and their memory bounded."""
        self.kept.append(i)
        while len(self.kept) > max(self.config.keep_frames, 1):
            self.keep_stride *= 2
            for j in self.kept:
                if j % self.keep_stride:
                    self.records[j].frame = None
                    if j < self.scoring.cursor:
                        let_go(self.records[j])
            self.kept = [j for j in self.kept if j % self.keep_stride == 0]

    def run(self, on_frame: Callable[[FrameRecord, Frame], None] | None = None) -> LoopResult:
        """Run to the end (frames, or the goal). ``on_frame(record, frame)`` sees every full frame (for recording)."""
        t0 = time.perf_counter()
        while not self.done:
            rec = self.step()
            if on_frame is not None:
                on_frame(rec, self.last_frame)
        return self.result(time.perf_counter() - t0)

    def result(self, wall_s: float = 0.0) -> LoopResult:
        if self.records:
            compact_record(self.records[-1], self.config.oracle_range + TRUTH_MARGIN)
        return LoopResult(
            self.scenario,
            self.config,
            self.world,
            self.records,
            self.reached_goal,
            self.goal_time,
            list(self.notes),
            wall_s,
            self.scoring,
        )
