"""Statistics of sweep tables: Wilson intervals of rates, and the tests ``simval sweep compare`` uses.

A campaign's rates are binomial proportions over few hundred episodes, often near 0 or 1, where the normal
approximation's interval leaves [0, 1]; Wilson's score interval does not (Wilson 1927; Brown, Cai & DasGupta 2001
recommend it for small n). Changes in a rate between two sweeps are tested with Fisher's exact test (one-sided, in
the direction of "worse"), changes in a distribution with the Mann-Whitney U test.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % (by default) Wilson score interval of a proportion with ``k`` successes in ``n`` trials."""
    if n <= 0:
        return (float("nan"), float("nan"))
    if not 0 <= k <= n:
        raise ValueError(f"wilson: need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # the bounds hold p exactly (at k = 0 or n, centre -/+ half is p only up to rounding, e.g. 1e-17 above 0)
    return (min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)))


def rate_worse_p(k_a: int, n_a: int, k_b: int, n_b: int, higher_is_worse: bool) -> float:
    """One-sided Fisher exact p-value that B's rate (``k_b / n_b``) is worse than A's."""
    from scipy.stats import fisher_exact

    if n_a == 0 or n_b == 0:
        return float("nan")
    table = [[k_b, n_b - k_b], [k_a, n_a - k_a]]
    return float(fisher_exact(table, alternative="greater" if higher_is_worse else "less")[1])


def shift_worse_p(a: Sequence[float], b: Sequence[float], higher_is_worse: bool) -> float:
    """One-sided Mann-Whitney U p-value that B's values are worse (larger when ``higher_is_worse``) than A's."""
    from scipy.stats import mannwhitneyu

    a = np.asarray([x for x in a if x is not None and np.isfinite(x)], dtype=np.float64)
    b = np.asarray([x for x in b if x is not None and np.isfinite(x)], dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    if np.array_equal(np.unique(a), np.unique(b)) and len(np.unique(a)) == 1:
        return 1.0
    return float(mannwhitneyu(b, a, alternative="greater" if higher_is_worse else "less").pvalue)


PERCENTILES = {"p5": 5, "p10": 10, "p25": 25, "p50": 50, "p75": 75, "p90": 90, "p95": 95, "p99": 99}
STATS = ("mean", "median", "min", "max", *PERCENTILES)


def statistic(values: Sequence[float], stat: str) -> float:
    """``mean``, ``median``, ``min``, ``max`` or a percentile ``pNN`` of the finite values (NaN when none)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if not len(v):
        return float("nan")
    if stat == "mean":
        return float(v.mean())
    if stat == "median":
        return float(np.median(v))
    if stat == "min":
        return float(v.min())
    if stat == "max":
        return float(v.max())
    if stat in PERCENTILES:
        return float(np.percentile(v, PERCENTILES[stat]))
    raise ValueError(f"unknown statistic {stat!r}; known: {', '.join(STATS)}")
