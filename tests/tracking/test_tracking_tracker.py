import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from perception.core.boxes import pose_matrix, transform_boxes
from perception.core.types import Detections
from perception.tracking import (
    Affinity,
    ClassConfig,
    EgoMotion,
    KalmanConfig,
    Matching,
    ReferenceTracker,
    Tracker,
    TrackerConfig,
    ab3dmot_kitti_config,
    paper_diou_config,
    per_frame_velocity_var,
    released_simpletrack_kalman,
    simpletrack_config,
)
from perception.tracking.association import match_then_threshold
from perception.tracking.motion import full_covariance, kf_init, kf_predict, kf_update, noise_tables
from perception.tracking.reference import ReferenceKalman
from perception.tracking.tracker import empty_detections

SIZES = np.array([[0.8, 0.6, 1.7], [4.5, 1.8, 1.5], [1.8, 0.6, 1.7]])  # per class (l, w, h), metres
SPEED = np.array([1.4, 8.0, 4.0])  # m/s per class
DT = 0.1


def random_sequence(seed: int, frames: int = 40, agents: int = 30, moving_ego: bool = True):
    """Agents on straight lines, some crossing; births, deaths, low-score gaps, missed frames, yaw flips, clutter.

    Yields (Detections in the ego frame, ego_pose, timestamp).
    """
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 3, agents)
    start = rng.integers(0, frames // 2, agents)
    life = rng.integers(frames // 4, frames, agents)
    heading = rng.uniform(-np.pi, np.pi, agents)
    pos0 = rng.uniform(-20, 20, (agents, 2))
    # a few pairs cross: aim agent k+1 through agent k's mid-life position
    for k in range(0, 6, 2):
        mid = pos0[k] + SPEED[labels[k]] * DT * (life[k] / 2) * np.array([np.cos(heading[k]), np.sin(heading[k])])
        pos0[k + 1] = mid - SPEED[labels[k + 1]] * DT * (life[k] / 2) * np.array([1.0, 0.0])
        heading[k + 1], start[k + 1], labels[k + 1] = 0.0, start[k], labels[k]
    size = SIZES[labels] * rng.uniform(0.9, 1.1, (agents, 3))
    for f in range(frames):
        ego = pose_matrix(0.8 * f if moving_ego else 0.0, 0.1 * f if moving_ego else 0.0, 0.0, 0.02 * f * moving_ego)
        boxes, scores, labs = [], [], []
        for a in range(agents):
            age = f - start[a]
            if not 0 <= age < life[a]:
                continue
            r = rng.uniform()
            if r < 0.08:
                continue  # missed
            score = rng.uniform(0.1, 0.45) if r < 0.2 else rng.uniform(0.5, 1.0)  # low-score gap
            p = pos0[a] + SPEED[labels[a]] * DT * age * np.array([np.cos(heading[a]), np.sin(heading[a])])
            yaw = heading[a] + (np.pi if rng.uniform() < 0.1 else 0.0) + rng.normal(0, 0.05)  # front/back confusion
            box = np.array([*(p + rng.normal(0, 0.1, 2)), rng.normal(0, 0.05), *size[a], yaw])
            boxes.append(box)
            scores.append(score)
            labs.append(labels[a])
        for _ in range(rng.integers(0, 3)):  # clutter
            c = rng.integers(0, 3)
            boxes.append(np.array([*rng.uniform(-25, 25, 2), 0.0, *SIZES[c], rng.uniform(-3, 3)]))
            scores.append(rng.uniform(0.1, 0.7))
            labs.append(c)
        world = np.array(boxes).reshape(-1, 7)
        ego_boxes = transform_boxes(world, np.linalg.inv(ego)) if len(world) else world
        dets = Detections(boxes=ego_boxes, scores=np.array(scores), labels=np.array(labs, dtype=np.int64))
        yield dets, ego, f * DT


CONFIGS = {
    "paper-diou": paper_diou_config(),
    "simpletrack-giou-nms": simpletrack_config(),
    "ab3dmot-kitti": ab3dmot_kitti_config(),  # every detection, one stage, coasted tracks reported
    "mixed": TrackerConfig(
        classes=(
            ClassConfig(
                affinity=Affinity.CENTRE_DISTANCE,
                match_threshold=-1.5,
                second_stage_threshold=-1.0,
                matching=Matching.GREEDY,
                max_age=2,
                min_hits=3,
                output_coasted=2,  # AB3DMOT's rule: every kept track reported
                score_decay=1.0,
            ),
            ClassConfig(
                affinity=Affinity.IOU_BEV,
                match_threshold=0.05,
                second_stage_threshold=0.1,
                nms_threshold=0.3,
                output_extended=False,
                second_stage_update=True,
                output_coasted=1,
                score_decay=0.5,
            ),
            ClassConfig(
                affinity=Affinity.GIOU_BEV,
                match_threshold=-0.6,
                matching=Matching.GREEDY,
                second_stage_score=None,
                min_hits=1,
                max_age=0,
            ),
        ),
    ),
    # AB3DMOT's matching rule (raw affinities, threshold afterwards) and bottom-anchored filter, in the world frame
    "raw-matching": TrackerConfig(
        classes=(
            ClassConfig(
                affinity=Affinity.CENTRE_DISTANCE,
                match_threshold=-1.5,
                second_stage_threshold=-1.0,
                threshold_after_matching=True,
                kalman=KalmanConfig(init_vel_var=1e6, bottom_anchor=True),
            ),
            ClassConfig(
                affinity=Affinity.GIOU_3D,
                match_threshold=-0.3,
                second_stage_threshold=-0.2,
                matching=Matching.GREEDY,
                threshold_after_matching=True,
                nms_threshold=0.3,
                output_coasted=1,
            ),
            ClassConfig(
                affinity=Affinity.DIOU_3D,
                match_threshold=-0.4,
                threshold_after_matching=True,
                second_stage_update=True,
                kalman=KalmanConfig(bottom_anchor=True),
            ),
        ),
    ),
}


def assert_same_tracks(a, b, context):
    assert np.array_equal(a.track_ids, b.track_ids), context
    assert np.array_equal(a.labels, b.labels), context
    np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-5, rtol=0, err_msg=context)
    np.testing.assert_allclose(a.velocities, b.velocities, atol=1e-5, rtol=0, err_msg=context)
    np.testing.assert_allclose(a.scores, b.scores, atol=1e-9, rtol=1e-9, err_msg=context)


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("seed", [0, 1])
def test_batched_equals_reference_on_random_sequences(name, seed):
    torch.set_num_threads(1)
    cfg = CONFIGS[name]
    batched, ref = Tracker(cfg), ReferenceTracker(cfg)
    ids_seen, reported = set(), 0
    for f, (dets, pose, t) in enumerate(random_sequence(seed)):
        a, b = batched.update(dets, pose, t), ref.update(dets, pose, t)
        assert_same_tracks(a, b, f"{name} seed {seed} frame {f}")
        assert np.array_equal(batched.last_sources, ref.last_sources), f"{name} seed {seed} frame {f}"
        # full internal state too, not only what is reported
        assert len(batched) == len(ref.tracks)
        np.testing.assert_allclose(batched.x.numpy(), np.array([k.kf.x for k in ref.tracks]).reshape(-1, 10), atol=1e-5)
        np.testing.assert_allclose(
            batched.P.numpy(), np.array([k.kf.P for k in ref.tracks]).reshape(-1, 10, 10), rtol=1e-6, atol=1e-6
        )
        ids_seen |= set(a.track_ids.tolist())
        reported += len(a)
    assert reported > 200 and len(ids_seen) > 20  # the sequence exercised births, matches and reports


def test_float32_state_gives_the_same_ids():
    cfg = paper_diou_config()
    t64, t32 = Tracker(cfg), Tracker(cfg, dtype=torch.float32)
    for dets, pose, t in random_sequence(2, frames=25):
        a, b = t64.update(dets, pose, t), t32.update(dets, pose, t)
        assert np.array_equal(a.track_ids, b.track_ids)
        np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-3)


def test_kalman_batched_equals_per_object():
    rng = np.random.default_rng(8)
    cfg = ClassConfig()
    boxes = np.concatenate([rng.normal(0, 5, (6, 3)), rng.uniform(0.5, 4, (6, 3)), rng.uniform(-3, 3, (6, 1))], 1)
    noise = noise_tables([cfg.kalman])
    x, cov = kf_init(torch.as_tensor(boxes), noise["cov0"][[0] * 6])
    refs = [ReferenceKalman(b, cfg) for b in boxes]
    np.testing.assert_allclose(full_covariance(cov).numpy(), np.array([r.P for r in refs]))
    for step in range(10):
        dt = 0.1 * (1 + step % 3)  # uneven frame spacing
        x, cov = kf_predict(x, cov, noise["q"][[0] * 6], dt)
        for r in refs:
            r.predict(dt)
        np.testing.assert_allclose(full_covariance(cov).numpy(), np.array([r.P for r in refs]), rtol=1e-12)
        z = boxes.copy()
        z[:, :2] += 0.5 * step
        z[:, 6] += np.where(rng.uniform(size=6) < 0.3, np.pi, 0.0)  # flips
        x, cov = kf_update(x, cov, torch.as_tensor(z), noise["r"][[0] * 6])
        for k, r in enumerate(refs):
            r.update(z[k])
        np.testing.assert_allclose(x.numpy(), np.array([r.x for r in refs]), atol=1e-10)
        np.testing.assert_allclose(full_covariance(cov).numpy(), np.array([r.P for r in refs]), atol=1e-8)
    # the velocity converges towards the true 5 m/s in x and y (positions step 0.5 m per update)
    assert (x[:, 7:9].numpy() > 1.0).all()


def test_per_frame_velocity_variance_becomes_metres_per_second():
    """v [m/s] = v [m/frame] / dt, so a variance is multiplied by (1 / dt)^2: 100 at 10 Hz (not divided by it)."""
    assert per_frame_velocity_var(1.0) == 100.0  # 1 (m/frame)^2 at dt = 0.1 s
    assert per_frame_velocity_var(10.0 * 1000.0) == 1e6  # released P0 velocity block
    assert per_frame_velocity_var(0.01) == 1.0  # AB3DMOT's Q velocity block
    assert per_frame_velocity_var(1.0, dt=0.05) == pytest.approx(400.0)  # 20 Hz
    with pytest.raises(ValueError, match="dt: the frame period must be > 0 s, got 0.0"):
        per_frame_velocity_var(1.0, dt=0.0)


def test_presets_hold_the_released_kalman_noise_in_metres_per_second():
    """Released SimpleTrack (per frame): P0 10, velocities 10 x 1000; Q 1; R 1. AB3DMOT: same P0, Q velocities 0.01."""
    released = KalmanConfig(init_var=10.0, init_vel_var=1e6, process_var=1.0, process_vel_var=100.0)
    assert released_simpletrack_kalman() == released
    assert released.init_vel_var == per_frame_velocity_var(1e4)
    assert released.process_vel_var == per_frame_velocity_var(1.0)
    for c in paper_diou_config().classes:
        assert c.kalman == released
    for c in ab3dmot_kitti_config().classes:
        assert c.kalman == KalmanConfig(init_vel_var=1e6, process_vel_var=1.0, bottom_anchor=True)


@pytest.mark.parametrize(("preset", "q_vel_per_frame"), [("paper", 1.0), ("ab3dmot", 0.01)])
def test_preset_filters_equal_the_released_per_frame_filters(preset, q_vel_per_frame):
    """The released filter (velocities in m/frame, F moves the centre by v, P0 10 with velocities 1e4, Q identity
    or AB3DMOT's 0.01 for velocities, R identity) and ours at dt = 0.1 s with a preset's noise are the same filter:
    states equal up to velocity x 10 (m/frame -> m/s), covariances up to the same scaling."""
    cfg = (paper_diou_config() if preset == "paper" else ab3dmot_kitti_config()).for_class(1)
    cfg = replace(cfg, kalman=replace(cfg.kalman, bottom_anchor=False))
    box = np.array([2.0, -1.0, 0.3, 4.5, 1.8, 1.5, 0.2])
    ours = ReferenceKalman(box, cfg)
    x = np.concatenate([box, np.zeros(3)])  # the released filter, per-frame units
    P = np.diag([10.0] * 7 + [1e4] * 3)
    Q = np.diag([1.0] * 7 + [q_vel_per_frame] * 3)
    F, H = np.eye(10), np.eye(7, 10)
    F[0:3, 7:10] = np.eye(3)
    scale = np.array([1.0] * 7 + [1.0 / DT] * 3)  # per-frame state -> ours
    rng = np.random.default_rng(3)
    for step in range(12):
        x, P = F @ x, F @ P @ F.T + Q
        ours.predict(DT)
        z = box + np.array([0.6 * (step + 1), 0.1 * (step + 1), 0, 0, 0, 0, 0]) + rng.normal(0, 0.05, 7)
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.eye(7))
        x, P = x + K @ (z - H @ x), (np.eye(10) - K @ H) @ P
        ours.update(z)
        np.testing.assert_allclose(ours.x, scale * x, rtol=1e-9, atol=1e-9, err_msg=f"step {step}")
        np.testing.assert_allclose(ours.P, np.outer(scale, scale) * P, rtol=1e-9, atol=1e-9, err_msg=f"step {step}")


def one_box(x=0.0, y=0.0, yaw=0.0, score=0.9, label=1):
    return Detections(
        boxes=np.array([[x, y, 0.0, 4.5, 1.8, 1.5, yaw]]), scores=np.array([score]), labels=np.array([label])
    )


def test_yaw_flip_keeps_identity_and_a_consistent_heading():
    tracker = Tracker()
    for f in range(30):
        yaw = 0.3 + (math.pi if f % 3 == 1 else 0.0)  # every third detection points backwards
        out = tracker.update(one_box(x=1.0 * f, y=0.0, yaw=yaw), np.eye(4), f * DT)
    assert out.track_ids.tolist() == [0]
    heading = out.boxes[0, 6]
    assert min(abs(heading - 0.3), abs(abs(heading - 0.3) - math.pi)) < 0.05  # 0.3 or 0.3 + pi, not in between
    assert out.velocities[0, 0] == pytest.approx(10.0, abs=0.5)


def test_world_frame_static_object_under_ego_motion():
    tracker = Tracker()
    world_box = np.array([[10.0, 5.0, 0.0, 4.5, 1.8, 1.5, 0.4]])
    for f in range(20):
        ego = pose_matrix(1.0 * f, 0.2 * f, 0.0, 0.05 * f)
        ego_box = transform_boxes(world_box, np.linalg.inv(ego))
        out = tracker.update(Detections(ego_box, np.array([0.9]), np.array([1])), ego, f * DT)
    assert out.track_ids.tolist() == [0]
    np.testing.assert_allclose(out.boxes[0], world_box[0], atol=1e-6)
    np.testing.assert_allclose(out.velocities[0], 0.0, atol=1e-6)


def test_empty_frames_and_frames_without_tracks():
    for tracker in (Tracker(), ReferenceTracker()):
        out = tracker.update(empty_detections(), np.eye(4), 0.0)
        assert len(out) == 0 and out.boxes.shape == (0, 7) and out.velocities.shape == (0, 3)
        tracker.update(one_box(), np.eye(4), 0.1)
        out = tracker.update(one_box(x=0.5), np.eye(4), 0.2)
        assert out.track_ids.tolist() == [0]
        for k in range(5):  # max_age 4: survives 4 empty frames, gone at the 5th
            assert len(tracker.update(empty_detections(), np.eye(4), 0.3 + 0.1 * k)) == 0
        out = tracker.update(one_box(x=0.5 + 0.5 * 6), np.eye(4), 0.8)
        assert len(out) == 0  # a new birth, not yet confirmed (min_hits 2)
        out = tracker.update(one_box(x=0.5 + 0.5 * 7), np.eye(4), 0.9)
        assert out.track_ids.tolist() == [1]


def test_life_cycle_max_age_and_min_hits():
    cfg = paper_diou_config()
    tracker = Tracker(cfg)
    assert len(tracker.update(one_box(), np.eye(4), 0.0)) == 1  # warm-up frame: reported at once
    assert tracker.update(one_box(), np.eye(4), 0.1).track_ids.tolist() == [0]
    for k in range(4):  # 4 misses: still alive
        tracker.update(empty_detections(), np.eye(4), 0.2 + 0.1 * k)
    assert tracker.update(one_box(), np.eye(4), 0.6).track_ids.tolist() == [0]
    # after the warm-up, a birth needs min_hits = 2 matches before it is reported
    assert (
        len(
            tracker.update(
                Detections(
                    np.array([[0, 0, 0, 4.5, 1.8, 1.5, 0], [30, 0, 0, 4.5, 1.8, 1.5, 0]]),
                    np.array([0.9, 0.9]),
                    np.array([1, 1]),
                ),
                np.eye(4),
                0.7,
            )
        )
        == 1
    )


@pytest.mark.parametrize("tracker_cls", [Tracker, ReferenceTracker])
def test_coasted_tracks_are_reported_at_their_prediction(tracker_cls):
    cfg = paper_diou_config().with_class(1, replace(ClassConfig(), output_coasted=2, score_decay=0.5, max_age=4))
    tracker = tracker_cls(cfg)
    for f in range(3):  # a car moving at 5 m/s, confirmed
        out = tracker.update(one_box(x=0.5 * f, score=0.8), np.eye(4), f * DT)
    assert out.track_ids.tolist() == [0]
    for k in range(1, 5):  # misses 1 and 2 reported at the prediction with the decayed score; 3 and 4 kept, silent
        out = tracker.update(empty_detections(), np.eye(4), (2 + k) * DT)
        if k <= 2:
            assert out.track_ids.tolist() == [0]
            assert out.boxes[0, 0] == pytest.approx(1.0 + 0.5 * k, abs=0.05)
            assert out.scores[0] == pytest.approx(0.8 * 0.5**k)
        else:
            assert len(out) == 0
        assert len(tracker.tracks if tracker_cls is ReferenceTracker else tracker) == 1
    # an unconfirmed birth is not reported while it coasts either
    tracker.update(one_box(x=30.0), np.eye(4), 0.7)
    assert len(tracker.update(empty_detections(), np.eye(4), 0.8)) == 0


def test_low_score_detections_extend_but_never_start_tracks():
    tracker = Tracker()
    for f in range(12):
        out = tracker.update(one_box(x=20.0, score=0.3), np.eye(4), f * DT)  # low score only
        assert len(out) == 0 and len(tracker) == 0
    tracker.reset()
    tracker.update(one_box(x=0.5 * 0), np.eye(4), 0.0)
    tracker.update(one_box(x=0.5 * 1), np.eye(4), 0.1)
    for f in range(2, 12):  # 10 frames of low-score detections: far beyond max_age, the track stays
        out = tracker.update(one_box(x=0.5 * f, score=0.2), np.eye(4), f * DT)
        assert out.track_ids.tolist() == [0]
        assert out.scores[0] < 0.01  # its score decays: it was only extended
    assert 3.0 < out.boxes[0, 0] < 6.0  # carried forward by its prediction from x = 0.5 (truth 5.5)
    tracker2 = Tracker(paper_diou_config().with_class(1, replace(ClassConfig(), second_stage_score=None)))
    tracker2.update(one_box(), np.eye(4), 0.0)
    for f in range(1, 8):
        tracker2.update(one_box(score=0.2), np.eye(4), f * DT)
    assert len(tracker2) == 0  # without the second stage the track died


@pytest.mark.parametrize("tracker_cls", [Tracker, ReferenceTracker])
def test_bad_input_is_rejected_clearly(tracker_cls):
    tracker = tracker_cls()
    good = one_box()
    nan_box = one_box()
    nan_box.boxes[0, 2] = np.nan
    with pytest.raises(ValueError, match=r"detections.boxes: row 0 is not finite"):
        tracker.update(nan_box, np.eye(4), 0.0)
    with pytest.raises(ValueError, match=r"detections.boxes: expected shape \(N, 7\)"):
        tracker.update(Detections(np.zeros((2, 6)), np.zeros(2), np.zeros(2, dtype=np.int64)), np.eye(4), 0.0)
    with pytest.raises(ValueError, match="non-positive size"):
        tracker.update(
            Detections(np.array([[0, 0, 0, 0, 1, 1, 0.0]]), np.ones(1), np.ones(1, dtype=np.int64)), np.eye(4), 0.0
        )
    with pytest.raises(ValueError, match=r"detections.scores: expected shape \(1,\)"):
        tracker.update(Detections(good.boxes, np.ones(2), good.labels), np.eye(4), 0.0)
    with pytest.raises(ValueError, match="detections.scores: entry 0 is not finite"):
        tracker.update(Detections(good.boxes, np.array([np.inf]), good.labels), np.eye(4), 0.0)
    with pytest.raises(ValueError, match=r"detections.labels: entry 0 = 7"):
        tracker.update(Detections(good.boxes, good.scores, np.array([7])), np.eye(4), 0.0)
    with pytest.raises(ValueError, match="integer class ids"):
        tracker.update(Detections(good.boxes, good.scores, np.array([1.0])), np.eye(4), 0.0)
    with pytest.raises(ValueError, match=r"ego_pose: expected a \(4, 4\)"):
        tracker.update(good, np.eye(3), 0.0)
    bad_pose = np.eye(4)
    bad_pose[0, 3] = np.nan
    with pytest.raises(ValueError, match="ego_pose: not a finite"):
        tracker.update(good, bad_pose, 0.0)
    skewed = np.eye(4)
    skewed[3, 0] = 1e-3  # last row not [0, 0, 0, 1]; within allclose's tolerance it is accepted
    with pytest.raises(ValueError, match="ego_pose: not a finite homogeneous"):
        tracker.update(good, skewed, 0.0)
    skewed[3, :] = [1e-9, 0.0, 0.0, 1.0 + 5e-6]
    assert len(Tracker().update(good, skewed, 0.0)) == 1
    tracker.update(good, np.eye(4), 1.0)
    with pytest.raises(ValueError, match="timestamp: 1.0 s does not follow"):
        tracker.update(good, np.eye(4), 1.0)
    assert len(tracker.update(good, np.eye(4), 1.1)) == 1  # a rejected frame leaves the tracker usable


def test_bad_config_is_rejected_clearly():
    with pytest.raises(ValueError, match="IoU affinity needs a threshold >= 0"):
        ClassConfig(affinity=Affinity.IOU_3D, match_threshold=-0.1)
    with pytest.raises(ValueError, match="min_hits"):
        ClassConfig(min_hits=0)
    with pytest.raises(ValueError, match="output_coasted: must be >= 0 frames, got -1"):
        ClassConfig(output_coasted=-1)
    with pytest.raises(ValueError, match="second_stage_score 0.6 must not exceed"):
        ClassConfig(second_stage_score=0.6)
    with pytest.raises(ValueError, match="one ClassConfig per class"):
        TrackerConfig(classes=(ClassConfig(),))


def test_matching_on_raw_affinities_differs_from_thresholded_gains():
    """Centre distance < 2 m. Thresholded gains match d0 with t1 (the only pair of d0 that beats t0's). On raw
    affinities Hungarian minimises the total distance, pairs d0-t0 and d1-t1 (which then fails the threshold)."""
    dist = np.array([[1.5, 1.0], [10.0, 3.0]])  # (det, track) metres
    d, t = match_then_threshold(-dist, np.full(2, -2.0), Matching.HUNGARIAN)
    assert d.tolist() == [0] and t.tolist() == [0]
    d, t = match_then_threshold(-dist, np.full(2, -2.0), Matching.GREEDY)  # greedy: the same as thresholded
    assert d.tolist() == [0] and t.tolist() == [1]
    # the same situation in the trackers: tracks t0 at (0, 0), t1 at (0, 2.5); d0 at (0, 1.5), d1 at (3, 2.5)
    size = [0.8, 0.6, 1.7, 0.0]
    first = np.array([[0.0, 0.0, 0.0, *size], [0.0, 2.5, 0.0, *size]])
    second = np.array([[0.0, 1.5, 0.0, *size], [3.0, 2.5, 0.0, *size]])
    labels = np.zeros(2, dtype=np.int64)
    for raw, id_at_d0 in ((True, 0), (False, 1)):
        cfg = ClassConfig(
            affinity=Affinity.CENTRE_DISTANCE, match_threshold=-2.0, min_hits=1, threshold_after_matching=raw
        )
        config = TrackerConfig(classes=(cfg, cfg, cfg))
        for tracker in (Tracker(config), ReferenceTracker(config)):
            tracker.update(Detections(first, np.full(2, 0.9), labels), np.eye(4), 0.0)
            out = tracker.update(Detections(second, np.full(2, 0.9), labels), np.eye(4), 0.1)
            ids = dict(zip(out.boxes[:, 0].round(3).tolist(), out.track_ids.tolist(), strict=True))
            assert ids == {0.0: id_at_d0, 3.0: 2}, (raw, type(tracker).__name__)


def test_bottom_anchor_keeps_a_constant_bottom_exactly():
    """Detections with the bottom face at z = 0 and a changing height: the bottom-anchored filter keeps the bottom
    at 0 (its measurements of it never change); the centre-anchored one lets it drift while h is filtered."""
    for bottom, tol in ((True, 1e-12), (False, None)):
        cfg = ClassConfig(min_hits=1, kalman=KalmanConfig(bottom_anchor=bottom))
        config = TrackerConfig(classes=(cfg, cfg, cfg))
        for tracker in (Tracker(config), ReferenceTracker(config)):
            worst = 0.0
            for f in range(12):
                h = 1.2 if f % 2 else 1.8
                box = np.array([[1.0 * f, 0.0, h / 2, 4.5, 1.8, h, 0.0]])
                out = tracker.update(Detections(box, np.array([0.9]), np.array([1])), np.eye(4), f * DT)
                worst = max(worst, abs(out.boxes[0, 2] - out.boxes[0, 5] / 2))
            if tol is None:
                assert worst > 0.01
            else:
                assert worst < tol


def test_positions_only_ego_motion_moves_positions_not_headings():
    """AB3DMOT's ego compensation: a static object seen from a turning ego keeps its world position exactly (each
    frame's prediction lands on the detection), while the heading, not rotated with the ego, lags behind."""
    cfg = replace(ab3dmot_kitti_config().for_class(1), min_hits=1)
    config = TrackerConfig(classes=(cfg, cfg, cfg), ego_motion=EgoMotion.POSITIONS)
    world_box = np.array([[10.0, 5.0, 0.0, 4.5, 1.8, 1.5, 0.4]])
    for tracker in (Tracker(config), ReferenceTracker(config)):
        for f in range(10):
            ego = pose_matrix(1.0 * f, 0.2 * f, 0.0, 0.05 * f)
            ego_box = transform_boxes(world_box, np.linalg.inv(ego))
            out = tracker.update(Detections(ego_box, np.array([0.9]), np.array([1])), ego, f * DT)
        assert out.track_ids.tolist() == [0]
        np.testing.assert_allclose(out.boxes[0, :6], world_box[0, :6], atol=1e-9)
        np.testing.assert_allclose(out.velocities[0], 0.0, atol=1e-9)
        assert 0.001 < abs(out.boxes[0, 6] - world_box[0, 6]) < 0.05  # one frame's ego turn, partly filtered


def test_relative_motion_overrides_the_poses_and_is_checked():
    config = replace(ab3dmot_kitti_config(), ego_motion=EgoMotion.POSITIONS)
    seq = list(random_sequence(3, frames=12))
    for tracker_cls in (Tracker, ReferenceTracker):
        a, b = tracker_cls(config), tracker_cls(config)
        last = None
        for dets, pose, t in seq:
            rel = np.eye(4) if last is None else np.linalg.inv(pose) @ last
            assert_same_tracks(a.update(dets, pose, t), b.update(dets, pose, t, relative_motion=rel), f"{t}")
            last = pose
        with pytest.raises(ValueError, match=r"relative_motion: expected a \(4, 4\)"):
            a.update(seq[0][0], seq[-1][1], 5.0, relative_motion=np.eye(3))
