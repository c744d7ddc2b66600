"""SimpleTrack's simulator preset keeps an agent's identity through an occlusion; the closed loop's oracle modes
use it."""

from __future__ import annotations

import numpy as np
import pytest

from perception.core.types import Detections
from perception.pipeline import PerceptionMode, PipelineConfig
from perception.tracking import Tracker
from perception.tracking.config import paper_diou_config, sim_config
from simval.loop import build_pipeline

GAP = range(10, 25)  # frames (0.1 s) in which the walker is hidden from the sensors: 1.5 s


def walker_ids(config) -> list[int]:
    """Track ids reported for a pedestrian walking +x at 1.2 m/s, missing from the detections during ``GAP``."""
    tracker = Tracker(config)
    ids = []
    for i in range(40):
        t = 0.1 * i
        box = np.array([[2.0 + 1.2 * t, 1.0, -0.3, 0.6, 0.6, 1.7, 0.0]])
        dets = Detections(box, np.ones(1), np.zeros(1, np.int64))
        if i in GAP:
            dets = Detections()
        tracks = tracker.update(dets, np.eye(4), t)
        if i not in GAP:
            ids.append(int(tracks.track_ids[0]) if len(tracks) else -1)
    return ids


def test_sim_preset_keeps_the_identity_through_an_occlusion():
    ids = walker_ids(sim_config())
    assert len(set(ids) - {-1}) == 1, ids
    assert ids[-1] == ids[2]


def test_paper_preset_loses_it():
    ids = walker_ids(paper_diou_config())
    assert len(set(ids) - {-1}) == 2, ids


def test_sim_preset_is_the_paper_tracker_with_a_longer_life():
    paper, sim = paper_diou_config(), sim_config()
    for p, s in zip(paper.classes, sim.classes, strict=True):
        assert s.max_age > p.max_age and s.output_coasted == p.output_coasted == 0
        assert s.kalman == p.kalman and s.score_threshold == p.score_threshold


@pytest.mark.parametrize("mode", [PerceptionMode.ORACLE, PerceptionMode.NOISY_ORACLE])
def test_closed_loop_oracle_modes_use_the_sim_preset(mode):
    pipeline, notes = build_pipeline(PipelineConfig(mode=mode))
    assert pipeline.tracker.config == sim_config()
    assert any("sim" in n and "tracker" in n for n in notes), notes
