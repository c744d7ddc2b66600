"""Checks of numbers read from files."""

from __future__ import annotations

import math


def is_finite_number(v) -> bool:
    """A number (not a bool) finite as a float; an integer beyond the float range (``10**400``) is not."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False
