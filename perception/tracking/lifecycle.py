"""Track life cycle: birth -> confirmed after ``min_hits`` matches -> removed after more than ``max_age`` misses.

Counters are small integer arrays over all tracks (host memory; the filter state is on the tracker's device):
``hits`` counts stage-1 matches (the birth included) and ``misses`` the consecutive frames without any match. A
stage-2 (low-score) match keeps a track alive (``misses`` back to 0) without counting as a hit, so low-score
detections alone never confirm a track. A track is reported in a frame when it is confirmed, or while the tracker is
in its first ``min_hits`` frames (AB3DMOT's warm-up rule, so the first frames of a sequence are not lost), and it was
matched, extended or born in that frame or has missed at most ``output_coasted`` consecutive frames (AB3DMOT reports
every track it keeps, at its prediction).
"""

from __future__ import annotations

import numpy as np


def advance(
    hits: np.ndarray, misses: np.ndarray, matched: np.ndarray, extended: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """hits, misses (T,) int; matched, extended (T,) bool -> updated (hits, misses)."""
    return hits + matched, np.where(matched | extended, 0, misses + 1)


def survives(misses: np.ndarray, max_age: np.ndarray) -> np.ndarray:
    """(T,) bool: tracks kept after this frame (at most ``max_age`` consecutive misses)."""
    return misses <= max_age


def reported(
    hits: np.ndarray,
    misses: np.ndarray,
    extended: np.ndarray,
    min_hits: np.ndarray,
    output_extended: np.ndarray,
    output_coasted: np.ndarray,
    frame_count: int,
) -> np.ndarray:
    """(T,) bool: tracks output in this frame (see the module docstring)."""
    confirmed = (hits >= min_hits) | (frame_count <= min_hits)
    return (misses <= output_coasted) & confirmed & (~extended | output_extended)
