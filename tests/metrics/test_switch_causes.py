"""Identity switches with their causes (``simval.report.switches``) against ``clear_mot``'s switch count."""

from __future__ import annotations

import numpy as np
import pytest

from perception.core.types import Tracks, Truth
from simval.metrics.tracking import FrameMatchInput, clear_mot
from simval.report.gates import at_most
from simval.report.scores import score_tracks
from simval.report.switches import OUT_OF_RANGE, SEEN, UNSEEN, switch_causes, switch_events


def random_frames(rng: np.random.Generator, n: int = 60) -> list[FrameMatchInput]:
    frames = []
    for _ in range(n):
        gt = rng.choice(8, size=rng.integers(0, 6), replace=False)
        hyp = rng.choice(np.arange(100, 112), size=rng.integers(0, 7), replace=False)
        d = rng.random((len(gt), len(hyp)))
        d[rng.random(d.shape) < 0.6] = np.nan
        frames.append(FrameMatchInput(gt, hyp, d))
    return frames


@pytest.mark.parametrize("seed", range(8))
def test_switch_events_count_is_clear_mots(seed):
    frames = random_frames(np.random.default_rng(seed))
    assert len(switch_events(frames)) == clear_mot(frames).num_switches


def test_causes_of_a_hand_built_sequence():
    def frame(pairs):  # [(truth id, hyp id)] matched at distance 0.1
        gt = np.array([g for g, _ in pairs])
        hyp = np.array([h for _, h in pairs])
        d = np.full((len(pairs), len(pairs)), np.nan)
        np.fill_diagonal(d, 0.1)
        return FrameMatchInput(gt, hyp, d)

    # truth 1: hyp 10, hidden in frames 2-3, then hyp 11 (occlusion); truth 2: hyp 20, then 21 at once (association);
    # truth 3: hyp 30, out of range in frame 2, then hyp 31 (out of range)
    frames = [
        frame([(1, 10), (2, 20), (3, 30)]),
        frame([(1, 10), (2, 20), (3, 30)]),
        frame([(2, 21)]),
        frame([(2, 21)]),
        frame([(1, 11), (2, 21), (3, 31)]),
    ]
    states = [{1: SEEN, 2: SEEN, 3: SEEN}] * 2 + [{1: UNSEEN, 2: SEEN, 3: OUT_OF_RANGE}] * 2 + [{1: SEEN, 2: SEEN}]
    events = switch_events(frames)
    causes = dict(zip([e.gt_id for e in events], switch_causes(events, states), strict=True))
    assert causes == {1: "occlusion", 2: "association", 3: "out_of_range"}
    assert [(e.frame, e.last_frame) for e in sorted(events, key=lambda e: e.gt_id)] == [(4, 1), (2, 1), (4, 1)]


def test_score_tracks_splits_the_switches_by_cause():
    """A walker seen in frames 0-4 and 10-14, in range but without LiDAR points in 5-9; the tracker loses it."""
    truths, tracks = [], []
    for i in range(15):
        box = np.array([[3.0 + 0.12 * i, 1.0, 0.0, 0.6, 0.6, 1.7, 0.0]])
        hidden = 5 <= i < 10
        truths.append(
            Truth(
                boxes=box,
                labels=np.zeros(1, np.int64),
                track_ids=np.array([4]),
                boxes_world=box,
                num_points=np.array([0 if hidden else 50]),
                timestamp=0.1 * i,
            )
        )
        tid = [] if hidden else [100 if i < 5 else 101]
        tracks.append(Tracks(box[: len(tid)], np.array(tid, np.int64), np.zeros(len(tid), np.int64), np.ones(len(tid))))
    scores, mot = score_tracks(truths, tracks, max_range=20.0, min_points=1)
    assert mot.num_switches == scores["id_switches"] == 1
    assert (scores["id_switches_occlusion"], scores["id_switches_out_of_range"]) == (1, 0)
    assert scores["id_switches_association"] == 0 and scores["misses"] == 0
    for cause in ("occlusion", "out_of_range", "association"):
        assert at_most(f"trk.id_switches_{cause}")
