"""Identity switches of a run, each with its cause.

``switch_events`` replays the event rules of ``simval.metrics.tracking.clear_mot`` (py-motmetrics': a truth object
keeps last frame's hypothesis while their distance stays finite, the rest is assigned by Hungarian matching, a
switch is a match to another hypothesis than the object's last one) and returns each switch instead of counting it
(its count equals ``clear_mot``'s ``num_switches``; tested). ``switch_causes`` then looks at the frames between the
object's previous match and the switch:

- ``out_of_range``: in at least one of them the agent was beyond the scored range of the LiDAR;
- ``occlusion``: otherwise, in at least one of them it was in range but no sensor saw it (fewer LiDAR points than
  the oracle needs and no camera visibility), so neither the oracle nor the scored truth had it;
- ``association``: otherwise (no gap, or a gap in which it was seen but not tracked): the tracker's own choice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simval.metrics.tracking import FrameMatchInput, _big_m_assignment

CAUSES = ("occlusion", "out_of_range", "association")
SEEN, UNSEEN, OUT_OF_RANGE = 0, 1, 2  # per-frame state of an agent for ``switch_causes``


@dataclass(frozen=True)
class SwitchEvent:
    frame: int  # index of the frame of the switch
    gt_id: int
    old_hyp: int  # the hypothesis the object was last matched to
    new_hyp: int
    last_frame: int  # index of the frame of that last match


def switch_events(frames: Sequence[FrameMatchInput]) -> list[SwitchEvent]:
    """The identity switches of one sequence (``matrix`` of each frame a distance, nan where forbidden)."""
    last_match: dict[int, tuple[int, int]] = {}  # truth id -> (hypothesis id, frame index) of its last match
    events = []
    for f, fr in enumerate(frames):
        oids, hids = np.asarray(fr.gt_ids).tolist(), np.asarray(fr.hyp_ids).tolist()
        dist = np.asarray(fr.matrix, dtype=np.float64).reshape(len(oids), len(hids)).copy()
        o_done = np.zeros(len(oids), bool)
        h_done = np.zeros(len(hids), bool)
        hid_index = {h: j for j, h in enumerate(hids)}
        for i, o in enumerate(oids):  # 1. last frame's correspondences that are still allowed
            j = hid_index.get(last_match[o][0]) if o in last_match else None
            if j is not None and not h_done[j] and np.isfinite(dist[i, j]):
                o_done[i] = h_done[j] = True
                last_match[o] = (hids[j], f)
        dist[o_done, :] = np.nan
        dist[:, h_done] = np.nan
        for i, j in zip(*_big_m_assignment(dist), strict=True):  # 2. Hungarian matching of the rest
            o, h = oids[i], hids[j]
            if o in last_match and last_match[o][0] != h:
                events.append(SwitchEvent(f, int(o), int(last_match[o][0]), int(h), last_match[o][1]))
            last_match[o] = (h, f)
    return events


def switch_causes(events: Sequence[SwitchEvent], states: Sequence[dict[int, int]]) -> list[str]:
    """One cause (``CAUSES``) per event. ``states[f]``: agent track id -> SEEN / UNSEEN / OUT_OF_RANGE in frame f
    (agents missing from the dict count as out of range)."""
    causes = []
    for ev in events:
        gap = [states[f].get(ev.gt_id, OUT_OF_RANGE) for f in range(ev.last_frame + 1, ev.frame)]
        if OUT_OF_RANGE in gap:
            causes.append("out_of_range")
        elif UNSEEN in gap:
            causes.append("occlusion")
        else:
            causes.append("association")
    return causes


def count_causes(causes: Sequence[str]) -> dict[str, int]:
    """``{cause: count}`` over ``CAUSES`` (zeros included)."""
    return {c: sum(1 for x in causes if x == c) for c in CAUSES}
