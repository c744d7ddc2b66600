"""Per-frame state of a run stays compact: the records drop what no score reads, the recorder's buffers are bounded.
The memory itself is measured by ``simval bench memory``, not here."""

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from simval.loop import NO_DETECTIONS, NO_TRACKS, NO_TRUTH, TRUTH_MARGIN, ClosedLoop, LoopConfig
from simval.record import RecordConfig, Recorder
from simval.report import score_run
from simval.world import load_scenario

FRAMES = 80


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a.values(), b.values(), strict=True)
    )


def _equal(a, b) -> bool:
    """Bit for bit, NaN equal to NaN, through dicts, sequences and arrays."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    return a == b or (isinstance(a, float) and math.isnan(a) and isinstance(b, float) and math.isnan(b))


def _assert_same_scores(streamed, whole) -> None:
    """Every figure of the report (report.json's scores and metrics) and of its plots, bit for bit."""
    assert _same(streamed.flat(), whole.flat())
    assert _equal(streamed.as_dict(), whole.as_dict())
    assert _equal(streamed.pr_curves, whole.pr_curves)
    assert _equal(streamed.ade_by_horizon, whole.ade_by_horizon)


def test_compact_records_score_as_the_full_ones(tmp_path):
    """Records keep at most ``keep_frames`` sensor frames (evenly spread), plans without their candidate rollouts
    and the truth near the scored range only; the scores of the compact records equal those of the full records
    the frame callback saw."""
    scenario = load_scenario("default")
    cfg = LoopConfig(sensors=False, frames=FRAMES, stop_at_goal=False, keep_points_every=1, keep_frames=4)
    full = []
    recorder_cfg = RecordConfig(path_points=8, history_frames=5, flush_every=10)
    with ClosedLoop(scenario, cfg) as loop:
        recorder = Recorder(tmp_path / "run.rrd", loop.world, config=recorder_cfg)

        def on_frame(rec, frame):
            full.append(copy.deepcopy(rec))
            recorder(rec, frame)
            assert len(recorder.robot_path) <= recorder_cfg.path_points
            assert all(len(h) <= recorder_cfg.history_frames for h in recorder.track_paths.values())
            assert set(recorder.track_paths) == set(recorder.track_seen)
            assert all(rec.index - last <= recorder_cfg.history_frames for last in recorder.track_seen.values())

        result = loop.run(on_frame)
        recorder.close()
    assert len(result.records) == FRAMES and (tmp_path / "run.rrd").stat().st_size > 0
    assert recorder.path_stride > recorder_cfg.trail_stride  # the drawn path was thinned to stay bounded

    kept = [r.index for r in result.records if r.frame is not None]
    assert 2 <= len(kept) <= 4 and kept[0] == 0 and len(set(np.diff(kept))) == 1  # evenly spread, from the start
    assert all(f.plan.candidates.size > 0 for f in full)
    assert all(r.plan.candidates.size == 0 for r in result.records)
    assert all(r.plan.rollout.base is None for r in result.records)  # not a view that keeps the candidates alive
    # records scored and without a sensor frame let go of truth, outputs, oracle input, rollout and cost terms
    scored = result.scoring.cursor
    horizon = full[0].output.predictions.trajs.shape[2] * full[0].output.predictions.dt
    assert scored >= FRAMES - 1 - round(horizon / scenario.frame_period) - 1  # all but the last horizon's worth
    for r, f in zip(result.records, full, strict=True):
        gone = r.index < scored and r.frame is None
        assert len(f.output.predictions) > 0 and len(r.output.predictions) == (0 if gone else len(f.output.predictions))
        assert np.array_equal(r.plan.rollout, np.zeros((0, 3)) if gone else f.plan.rollout)
        assert len(r.oracle) == (0 if gone else len(f.oracle))
        assert r.plan.costs == ({} if gone else f.plan.costs) and r.plan.feasible == f.plan.feasible
        if gone:  # shared empty values, nothing per record
            assert r.truth is NO_TRUTH and r.oracle is NO_DETECTIONS and r.output.detections is NO_DETECTIONS
            assert r.output.tracks is NO_TRACKS and r.output.times == f.output.times
    far = [np.hypot(*f.truth.boxes[:, :2].T) > cfg.oracle_range + TRUTH_MARGIN for f in full]
    assert any(m.any() for m in far)  # the scenario has agents beyond the scored range: dropped from the records
    for r, f, m in zip(result.records, full, far, strict=True):
        if r.index < scored and r.frame is None:
            continue
        assert len(r.truth) == len(f.truth) - m.sum()
        np.testing.assert_array_equal(r.truth.track_ids, f.truth.track_ids[~m])
        np.testing.assert_array_equal(r.truth.boxes_world, f.truth.boxes_world[~m])
        np.testing.assert_array_equal(r.truth.ego_pose, f.truth.ego_pose)

    # streamed scores + compact records score as the full records all at once
    compact, whole = score_run(result), score_run(replace(result, records=full, scoring=None))
    assert compact.prediction["samples"] > 0
    _assert_same_scores(compact, whole)


def test_streamed_scores_equal_the_full_records_with_noisy_detections():
    """The noisy oracle (misses, box noise, scores, false positives) makes detection AP, CLEAR MOT, HOTA and the id
    switches non-trivial; what the loop scores as it runs, plus the records left at the end, gives every figure of
    scoring the full records all at once, and each accumulator gives its metric's full result."""
    from perception.pipeline import PerceptionMode, PipelineConfig
    from simval.metrics.detection import DetectionSet, RangeFilter, evaluate_detection
    from simval.metrics.tracking import clear_mot, hota
    from simval.report.detection_scoring import scored_truth
    from simval.report.scores import _scoring, score_tracks

    scenario = load_scenario("crowd")
    perception = PipelineConfig(mode=PerceptionMode.NOISY_ORACLE)
    cfg = LoopConfig(perception=perception, sensors=False, frames=FRAMES, stop_at_goal=False, keep_frames=2)
    full = []
    with ClosedLoop(scenario, cfg) as loop:
        result = loop.run(lambda rec, frame: full.append(copy.deepcopy(rec)))
    assert result.scoring.cursor > FRAMES // 2  # most records were scored as the loop ran and let go
    assert sum(r.truth is NO_TRUTH for r in result.records) > FRAMES // 2
    streamed, whole = score_run(result), score_run(replace(result, records=full, scoring=None))
    _assert_same_scores(streamed, whole)
    d, t = whole.detection, whole.tracking
    assert 0 < d["mAP"] < 100 and 0 < d["centre_mAP"] < 100  # misses and false positives
    assert t["false_positives"] > 0 and t["misses"] > 0 and 0 < t["HOTA"] < 100

    # each accumulator against its metric over the whole run
    scoring = _scoring(result)
    truths = [scored_truth(f.truth, False) for f in full]
    ref = evaluate_detection(
        DetectionSet.from_frames(truths, [f.output.detections for f in full]),
        range_filter=RangeFilter(max_distance=cfg.oracle_range),
    )
    got = scoring.detection.result()
    assert _equal(got.as_dict(), ref.as_dict())
    for name, modes in ref.iou.items():
        for mode, levels in modes.items():
            for level, curve in levels.items():
                assert _equal(vars(got.iou[name][mode][level]), vars(curve))
        assert _equal([vars(a) for a in got.centre[name]], [vars(a) for a in ref.centre[name]])
    mot_in, hota_in, frame_of, states = scoring.tracking.frames()
    ref_scores, ref_mot = score_tracks([f.truth for f in full], [f.output.tracks for f in full], cfg.oracle_range, None)
    assert clear_mot(mot_in) == ref_mot and ref_mot.num_switches > 0
    assert _equal(vars(hota(hota_in)), vars(whole_hota(full, cfg.oracle_range)))
    assert len(states) == FRAMES


def whole_hota(full, max_range):
    """HOTA of the full records from the whole run's boxes (``frames_from_boxes``)."""
    from simval.loop import seen_truth
    from simval.metrics.tracking import frames_from_boxes, hota

    keeps = [seen_truth(f.truth, max_range, None) for f in full]
    gt_frame = np.concatenate([np.full(int(k.sum()), i) for i, k in enumerate(keeps)])
    gt_ids = np.concatenate([f.truth.track_ids[k] for f, k in zip(full, keeps, strict=True)])
    gt_boxes = np.concatenate([f.truth.boxes_world[k] for f, k in zip(full, keeps, strict=True)])
    tracks = [f.output.tracks for f in full]
    hyp_frame = np.concatenate([np.full(len(tr), i) for i, tr in enumerate(tracks)])
    _, hota_in = frames_from_boxes(
        gt_frame,
        gt_ids,
        gt_boxes,
        hyp_frame,
        np.concatenate([tr.track_ids for tr in tracks]),
        np.concatenate([tr.boxes for tr in tracks]),
        min_iou=0.25,
        mode="3d",
    )
    return hota(hota_in)


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) / 1024.0 for line in fh if line.startswith("VmRSS:"))


def test_release_free_memory_returns_freed_heap_pages(tmp_path):
    """Freed mid-sized buffers between kept ones stay resident in glibc's heap until ``release_free_memory`` (what
    the loop calls every ``trim_every`` frames) hands their pages back: here ~90 of 100 MB."""
    import platform

    from simval.loop import _malloc_trim, release_free_memory

    release_free_memory()
    if _malloc_trim() is None:  # another C library: the trim is a no-op (CI runs on glibc)
        assert platform.libc_ver()[0] != "glibc"
        return
    blocks = [np.ones(8192, dtype=np.float64) for _ in range(1600)]  # 64 kB each: heap, not mmap
    kept = blocks[::10]
    before = _rss_mb()
    del blocks
    freed = _rss_mb()
    release_free_memory()
    after = _rss_mb()
    assert len(kept) == 160
    assert freed > before - 20  # freeing alone leaves the pages resident
    assert after < freed - 60
    with pytest.raises(ValueError, match="trim_every"):
        LoopConfig(trim_every=-1)
