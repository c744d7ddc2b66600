"""Track life cycle: birth -> confirmed after ``min_hits`` matches -> removed after more than ``max_age`` misses.

Counters live in tensors over all tracks: ``hits`` counts stage-1 matches (the birth included) and ``misses`` the
consecutive frames without any match. A stage-2 (low-score) match keeps a track alive (``misses`` back to 0) without
counting as a hit, so low-score detections alone never confirm a track. A track is reported in a frame when it was
matched, extended or born in that frame and is confirmed, or while the tracker is in its first ``min_hits`` frames
(AB3DMOT's warm-up rule, so the first frames of a sequence are not lost).
"""

from __future__ import annotations

import torch


def advance(
    hits: torch.Tensor, misses: torch.Tensor, matched: torch.Tensor, extended: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """hits, misses (T,) int; matched, extended (T,) bool -> updated (hits, misses)."""
    hits = hits + matched.to(hits.dtype)
    misses = torch.where(matched | extended, torch.zeros_like(misses), misses + 1)
    return hits, misses


def survives(misses: torch.Tensor, max_age: torch.Tensor) -> torch.Tensor:
    """(T,) bool: tracks kept after this frame (at most ``max_age`` consecutive misses)."""
    return misses <= max_age


def reported(
    hits: torch.Tensor,
    misses: torch.Tensor,
    extended: torch.Tensor,
    min_hits: torch.Tensor,
    output_extended: torch.Tensor,
    frame_count: int,
) -> torch.Tensor:
    """(T,) bool: tracks output in this frame (see the module docstring)."""
    confirmed = (hits >= min_hits) | (frame_count <= min_hits)
    return (misses == 0) & confirmed & (~extended | output_extended)
