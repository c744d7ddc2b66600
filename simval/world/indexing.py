"""Index sets of agents as slices where they are contiguous."""

from __future__ import annotations

import numpy as np


def compact(idx: np.ndarray) -> np.ndarray | slice:
    """A contiguous index array as a slice (views, in-place updates), anything else unchanged."""
    if len(idx) and idx[-1] - idx[0] == len(idx) - 1:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx
