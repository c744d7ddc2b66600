"""CLEAR MOT / identity / HOTA on crafted sequences with hand-computed answers."""

import numpy as np
import pytest

from simval.metrics.tracking import (
    FrameMatchInput,
    MotSequence,
    amota_thresholds,
    clear_mot,
    evaluate_amota,
    frames_from_boxes,
    hota,
)

NAN = np.nan


def frames(spec):
    """spec: list of (gt ids, hyp ids, matrix rows)."""
    return [
        FrameMatchInput(np.array(g), np.array(h), np.array(m, dtype=float).reshape(len(g), len(h))) for g, h, m in spec
    ]


def test_perfect_tracking():
    spec = [([1, 2], [10, 20], [[0.1, NAN], [NAN, 0.2]])] * 5
    c = clear_mot(frames(spec))
    assert (c.mota, c.num_switches, c.num_misses, c.num_false_positives) == (1.0, 0, 0, 0)
    assert c.motp == pytest.approx(0.15)
    assert c.idf1 == 1.0 and c.mostly_tracked == 2 and c.num_fragmentations == 0
    h = hota(frames([([1, 2], [10, 20], [[1.0, 0.0], [0.0, 1.0]])] * 5))
    assert h.hota == pytest.approx(1.0) and h.assa == pytest.approx(1.0) and h.loca == pytest.approx(1.0)


def test_id_switch_miss_and_false_positive():
    # truth 1 for 4 frames: hyp a, a, b, b (one switch); frame 5: missed, with a false positive far away
    spec = [
        ([1], ["a"], [[0.0]]),
        ([1], ["a"], [[0.0]]),
        ([1], ["b"], [[0.0]]),
        ([1], ["b"], [[0.0]]),
        ([1], ["c"], [[NAN]]),
    ]
    c = clear_mot(frames(spec))
    assert (c.num_switches, c.num_misses, c.num_false_positives, c.num_matches) == (1, 1, 1, 3)
    assert c.mota == pytest.approx(1 - 3 / 5)
    # identity: best mapping 1 -> a (or b) gives IDTP 2 of 5 truth and 5 hypothesis occurrences
    assert (c.idtp, c.idfn, c.idfp) == (2, 3, 3)
    assert c.idf1 == pytest.approx(2 * 2 / 10)
    assert c.mostly_tracked == 1  # tracked 4 of 5 frames = 80 %


def test_previous_match_is_kept_while_valid():
    # frame 2: b would be closer, but a is still within the threshold, so the correspondence 1 -> a is kept
    spec = [([1], ["a"], [[0.1]]), ([1], ["a", "b"], [[0.4, 0.0]])]
    c = clear_mot(frames(spec))
    assert (c.num_switches, c.num_false_positives) == (0, 1)
    assert c.total_distance == pytest.approx(0.5)


def test_fragmentation_counts_interruptions_inside_the_track():
    spec = [([1], ["a"], [[0.0]]), ([1], [], []), ([1], ["a"], [[0.0]]), ([1], [], []), ([1], [], [])]
    c = clear_mot(frames(spec))
    assert c.num_fragmentations == 1  # the trailing misses are not a fragmentation
    assert c.partially_tracked == 1  # 2 of 5 frames


def test_hota_association_halves_with_a_switch():
    # one truth track over 4 frames, hyp a on the first two, b on the last two, perfect overlap
    spec = [([1], ["a"], [[1.0]])] * 2 + [([1], ["b"], [[1.0]])] * 2
    h = hota(frames(spec))
    assert h.deta == pytest.approx(1.0)
    assert h.assa == pytest.approx(0.5)  # each match: 2 / (4 + 2 - 2)
    assert h.hota == pytest.approx(np.sqrt(0.5))


def test_hota_localisation_thresholds():
    # IoU 0.5 everywhere: matched for alpha <= 0.5 (10 of 19 alphas), FN+FP above
    h = hota(frames([([1], ["a"], [[0.5]])] * 3))
    assert h.det_a[:10] == pytest.approx(np.ones(10))
    assert h.det_a[10:] == pytest.approx(np.zeros(9))
    assert h.loca == pytest.approx((10 * 0.5 + 9 * 1.0) / 19)  # LocA is 1e-10 / 1e-10 = 1 where nothing matched


def test_hota_sequences_combine_by_tp():
    a = hota(frames([([1], ["a"], [[1.0]])] * 4))
    b = hota(frames([([1], ["a"], [[1.0]])] * 2 + [([1], ["b"], [[1.0]])] * 2))
    both = a + b
    assert both.assa == pytest.approx(0.75) and both.deta == pytest.approx(1.0)


def test_hota_combined_loca_is_one_where_no_sequence_has_a_true_positive():
    """TrackEval clamps the TP-weighted LocA sum and TP at 1e-10 when combining: an alpha without any true positive
    keeps LocA 1, as in one sequence, so combining two equal sequences changes nothing."""
    one = hota(frames([([1], ["a"], [[0.5]])] * 3))  # matched for 10 of the 19 alphas only
    both = one + one
    np.testing.assert_allclose(both.loc_a, one.loc_a)
    assert both.loca == pytest.approx((10 * 0.5 + 9 * 1.0) / 19)
    nothing = hota(frames([([1], [], [])] * 2))  # no hypotheses at all: LocA 1 at every alpha
    assert (nothing + nothing).loca == pytest.approx(1.0) and (one + nothing).loca == pytest.approx(one.loca)


def test_frames_from_boxes_iou_gating():
    gt = np.array([[0, 0, 0, 4, 2, 1.5, 0.0], [10, 0, 0, 4, 2, 1.5, 0.0]])
    hyp = np.array([[0.2, 0, 0, 4, 2, 1.5, 0.0], [10, 2.5, 0, 4, 2, 1.5, 0.0]])
    dist, sim = frames_from_boxes([0, 0], [1, 2], gt, [0, 0], [7, 8], hyp, min_iou=0.5, mode="bev")
    assert len(dist) == 1
    assert dist[0].matrix[0, 0] == pytest.approx(1 - 3.8 / 4.2)
    assert np.isnan(dist[0].matrix[1, 1]) and sim[0].matrix[1, 1] == 0.0  # no overlap at all
    c = clear_mot(dist)
    assert (c.num_detections, c.num_misses, c.num_false_positives) == (1, 1, 1)


def test_amota_thresholds_rule():
    # 40 truth, 40 matched scores: one threshold per score; the first (recall 0) is dropped
    thr, rec = amota_thresholds(np.linspace(1, 0.01, 40), 40)
    assert len(thr) == 39 and rec[0] == pytest.approx(1 / 40) and thr[0] == pytest.approx(np.linspace(1, 0.01, 40)[1])


def _sequence(trk_score, trk_offset=0.0, n=10):
    box = np.array([[5.0, 0, 0, 4, 2, 1.5, 0]])
    gt = np.repeat(box, n, 0)
    trk = gt.copy()
    trk[:, 0] += trk_offset
    return MotSequence(
        num_frames=n,
        gt_frame=np.arange(n),
        gt_id=np.zeros(n, int),
        gt_boxes=gt,
        gt_ignored=np.zeros(n, bool),
        trk_frame=np.arange(n),
        trk_id=np.full(n, 3),
        trk_boxes=trk,
        trk_score=np.full(n, trk_score),
        trk_ignorable=np.zeros(n, bool),
    )


def _one_box_tracks(scores):
    """One truth object and one perfect one-box track per frame, track i scored ``scores[i]`` (distinct means)."""
    n = len(scores)
    gt = np.repeat(np.array([[5.0, 0, 0, 4, 2, 1.5, 0]]), n, 0)
    return MotSequence(
        num_frames=n,
        gt_frame=np.arange(n),
        gt_id=np.arange(n),
        gt_boxes=gt,
        gt_ignored=np.zeros(n, bool),
        trk_frame=np.arange(n),
        trk_id=np.arange(n) + 100,
        trk_boxes=gt.copy(),
        trk_score=np.asarray(scores, dtype=float),
        trk_ignorable=np.zeros(n, bool),
    )


def _join(a: MotSequence, b: MotSequence) -> MotSequence:
    """Two sequences' objects in one (b's truth moved 20 m aside, its ids offset)."""
    moved = lambda x: x + np.array([0.0, 20.0, 0, 0, 0, 0, 0])  # noqa: E731
    cat = np.concatenate
    return MotSequence(
        num_frames=max(a.num_frames, b.num_frames),
        gt_frame=cat([a.gt_frame, b.gt_frame]),
        gt_id=cat([a.gt_id, b.gt_id + 1000]),
        gt_boxes=cat([a.gt_boxes, moved(b.gt_boxes)]),
        gt_ignored=cat([a.gt_ignored, b.gt_ignored]),
        trk_frame=cat([a.trk_frame, b.trk_frame]),
        trk_id=cat([a.trk_id, b.trk_id + 1000]),
        trk_boxes=cat([a.trk_boxes, moved(b.trk_boxes)]),
        trk_score=cat([a.trk_score, b.trk_score]),
        trk_ignorable=cat([a.trk_ignorable, b.trk_ignorable]),
    )


def test_amota_perfect_and_shifted():
    r = evaluate_amota([_sequence(1.0)], iou_threshold=0.25)
    assert r.best.mota == 1.0 and r.best.fp == 0 and r.best.fn == 0 and r.best.mt == 1.0
    assert r.best.motp == pytest.approx(1.0)
    # AB3DMOT's rule with 10 truth boxes and 10 distinct track scores: one threshold per matched box, the first
    # dropped; the sum stays divided by 40, so a perfect tracker on a short sequence gets sAMOTA 9 / 40 (as
    # evaluate.py computes it)
    r = evaluate_amota([_one_box_tracks(np.linspace(1.0, 0.1, 10))], iou_threshold=0.25)
    assert len(r.curve) == 9 and r.samota == pytest.approx(9 / 40) and r.best.mota == 1.0
    far = evaluate_amota([_sequence(1.0, trk_offset=10.0)], iou_threshold=0.25)
    assert far.best.fn == 10 and far.samota == 0.0


def test_amota_constant_scores_are_one_operating_point():
    """Every written score 1.0: the score sweep has one threshold. sAMOTA is the sMOTA of that point at the recall it
    reaches, times that recall: MOTA at full recall (AB3DMOT's sweep gives min(1, MOTA / r) per recall step, ~1)."""
    n = 50
    perfect = _sequence(1.0, n=n)
    fp_track = _sequence(1.0, trk_offset=30.0, n=10)  # 10 false positives: a track on nothing
    fp_track.gt_frame, fp_track.gt_id = fp_track.gt_frame[:0], fp_track.gt_id[:0]
    fp_track.gt_boxes, fp_track.gt_ignored = fp_track.gt_boxes[:0], fp_track.gt_ignored[:0]
    seq = _join(perfect, fp_track)
    for stable in (False, True):
        r = evaluate_amota([seq], stable_means=stable)
        assert r.best.mota == pytest.approx(1 - 10 / n) and r.best.recall == 1.0 and r.best.fp == 10
        assert r.samota == pytest.approx(r.best.mota) and r.amota == pytest.approx(r.best.mota)
        assert r.amotp == pytest.approx(1.0) and len(r.curve) == 1
    # half the truth never tracked: the one point is at recall 1/2, sMOTA there 1 - 10 / 25, times 1/2
    half = _join(_sequence(1.0, n=n // 2), fp_track)
    half.gt_frame = np.r_[half.gt_frame, np.arange(n // 2, n)]
    half.gt_id = np.r_[half.gt_id, np.zeros(n // 2, int)]
    half.gt_boxes = np.r_[half.gt_boxes, np.repeat(half.gt_boxes[:1], n // 2, 0)]
    half.gt_ignored = np.r_[half.gt_ignored, np.zeros(n // 2, bool)]
    r = evaluate_amota([half])
    assert r.curve[0].recall == pytest.approx(0.5) and r.best.mota == pytest.approx(1 - 35 / 50)
    assert r.samota == pytest.approx(0.5 * (1 - 10 / 25)) and r.amota == pytest.approx(0.5 * r.best.mota)
    # a truth object without a track drops recall; ten perfect one-box tracks with equal scores still score 1
    assert evaluate_amota([_one_box_tracks(np.full(10, 3.7))]).samota == pytest.approx(1.0)


def _drifting_score(n: int) -> float:
    """A score whose n-box track mean, averaged again as the reference does every pass, falls a rounding step
    below the first mean."""
    for k in range(1, 5000):
        s = 1.0 + k / 997.0
        m1 = sum([s] * n) / float(n)
        if sum([m1] * n) / float(n) < m1:
            return s
    raise AssertionError(f"no drifting score for n = {n}")


def test_amota_reference_drift_and_stable_means():
    # one long, perfect track covering the first recall steps, and a short one of lower score: the first thresholds
    # are the long track's mean. The reference re-averages the means every pass; when that moves the mean a rounding
    # step down, the track drops out at its own threshold and takes the recall with it
    seq = _join(_sequence(_drifting_score(120), n=120), _sequence(0.5, n=10))
    ref, stable = evaluate_amota([seq]), evaluate_amota([seq], stable_means=True)
    assert len(ref.curve) == len(stable.curve) > 30 and len({c.threshold for c in stable.curve}) == 2
    assert ref.curve[0].recall == 0.0 and ref.curve[0].smota == 0.0 and ref.samota < stable.samota
    # computed once, the mean is compared with itself: kept at every threshold (recall 120 / 130 at its own)
    assert all(c.recall == pytest.approx(120 / 130 if c.threshold > 0.5 else 1.0) for c in stable.curve)
    assert stable.samota > 0.99 * len(stable.curve) / 40 and stable.best.fn == 0
    # no rounding in the sums (64 boxes of 0.75, 10 of 0.5): both rules give the same passes
    exact = _join(_sequence(0.75, n=64), _sequence(0.5, n=10))
    assert evaluate_amota([exact]).curve == evaluate_amota([exact], stable_means=True).curve


def test_amota_without_tracks_or_truth():
    s = _sequence(1.0)
    no_trk = MotSequence(
        s.num_frames,
        s.gt_frame,
        s.gt_id,
        s.gt_boxes,
        s.gt_ignored,
        *(a[:0] for a in (s.trk_frame, s.trk_id, s.trk_boxes, s.trk_score, s.trk_ignorable)),
    )
    r = evaluate_amota([no_trk])
    assert r.samota == 0.0 and r.best.fn == 10 and r.best.tp == 0 and r.curve == ()
    no_gt = MotSequence(
        s.num_frames,
        *(a[:0] for a in (s.gt_frame, s.gt_id, s.gt_boxes, s.gt_ignored)),
        s.trk_frame,
        s.trk_id,
        s.trk_boxes,
        s.trk_score,
        s.trk_ignorable,
    )
    # no truth: n/a (NaN), not MOTA -inf; the false positives are still counted
    r = evaluate_amota([no_gt])
    assert r.best.fp == 10 and r.best.num_gt == 0
    assert all(np.isnan(v) for v in (r.samota, r.amota, r.amotp, r.best.mota, r.best.motp, r.best.recall, r.best.mt))


def test_mot_sequence_checks_lengths():
    s = _sequence(1.0)
    with pytest.raises(ValueError, match="MotSequence.trk_score: length 3 != 10"):
        MotSequence(
            s.num_frames,
            s.gt_frame,
            s.gt_id,
            s.gt_boxes,
            s.gt_ignored,
            s.trk_frame,
            s.trk_id,
            s.trk_boxes,
            s.trk_score[:3],
            s.trk_ignorable,
        )


def test_track_truth_matches_and_sequence_from_frames():
    from perception.core.types import Tracks, Truth
    from simval.metrics.tracking import mot_sequence_from_frames, track_truth_matches

    box = np.array([[5.0, 0, 0.8, 4.2, 1.8, 1.5, 0.0], [5.0, 6.0, 0.8, 4.2, 1.8, 1.5, 0.0]])
    m = track_truth_matches([7, 8], box, [30, 31, 32], box[[1, 0, 0]] + [0.2, 0, 0, 0, 0, 0, 0], min_iou=0.5)
    assert m in ({31: 7, 30: 8}, {32: 7, 30: 8})
    truths = [
        Truth(
            boxes=box,
            boxes_world=box,
            labels=np.array([1, 1]),
            track_ids=np.array([7, 8]),
            num_points=np.array([50, 50]),
            visible=np.ones(2),
        )
        for _ in range(5)
    ]
    tracks = [
        Tracks(boxes=box, track_ids=np.array([1, 2]), labels=np.array([1, 1]), scores=np.ones(2)) for _ in range(5)
    ]
    seq = mot_sequence_from_frames(truths, tracks, label=1)
    r = evaluate_amota([seq], iou_threshold=0.5)
    assert r.best.mota == 1.0 and r.best.id_switches == 0 and len(seq.gt_boxes) == 10
    with pytest.raises(ValueError, match="got 5 truth frames but 4 track frames"):
        mot_sequence_from_frames(truths, tracks[:4], label=1)
