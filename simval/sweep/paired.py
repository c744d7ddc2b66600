"""Two planners of one sweep on the same episodes: paired differences with confidence intervals.

``simval sweep compare`` asks whether a later sweep got worse than an earlier one (independent samples). Two planners
of the same sweep ran the same (scenario, seed, mode) episodes, so their outcomes pair up: this module gives, per
scenario family and over all, B minus A of the success and collision rates (exact McNemar test on the discordant
pairs, two-sided, and a paired bootstrap 95 % interval) and of the mean discomfort time and median minimum separation
(paired bootstrap 95 % intervals). Used by ``scripts/compare_planners.py``.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest

BOOTSTRAP = 2000  # resamples of the pairs
PAIR_KEYS = ("family", "scenario", "seed", "mode")


@dataclass(frozen=True)
class PairedDifference:
    family: str  # a family, or "all"
    what: str  # "success", "collision", "nav.discomfort_time (mean)", "nav.min_separation (median)"
    n: int  # pairs
    a: float  # planner A's value
    b: float  # planner B's value
    diff: float  # b - a
    ci95: tuple[float, float]  # paired bootstrap interval of b - a
    p_value: float  # McNemar (rates) or nan


def pairs(rows: list[dict], a: str, b: str) -> dict[str, list[tuple[dict, dict]]]:
    """(row of A, row of B) per family for every episode both planners finished."""
    by = defaultdict(dict)
    for r in rows:
        if r.get("status") == "ok" and r["planner"] in (a, b):
            by[tuple(r[k] for k in PAIR_KEYS)][r["planner"]] = r
    out: dict[str, list] = defaultdict(list)
    for key, d in by.items():
        if a in d and b in d:
            out[key[0]].append((d[a], d[b]))
    return dict(out)


def _bootstrap(values_a: np.ndarray, values_b: np.ndarray, stat, rng: np.random.Generator) -> tuple[float, float]:
    n = len(values_a)
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))
    diffs = np.array([stat(values_b[i]) - stat(values_a[i]) for i in idx])
    diffs = diffs[np.isfinite(diffs)]
    if not len(diffs):
        return (math.nan, math.nan)
    return (float(np.percentile(diffs, 2.5)), float(np.percentile(diffs, 97.5)))


def _mcnemar(x_a: np.ndarray, x_b: np.ndarray) -> float:
    only_a, only_b = int(np.sum(x_a & ~x_b)), int(np.sum(~x_a & x_b))
    if only_a + only_b == 0:
        return 1.0
    return float(binomtest(only_b, only_a + only_b, 0.5).pvalue)


def paired_differences(rows: list[dict], a: str, b: str, seed: int = 0) -> list[PairedDifference]:
    """B - A per family and over all families (the seed fixes the bootstrap)."""
    by_family = pairs(rows, a, b)
    if not by_family:
        raise ValueError(f"paired: no episode was finished by both {a!r} and {b!r}")
    groups = {**by_family, "all": [p for v in by_family.values() for p in v]}
    rng = np.random.default_rng(seed)
    out = []
    for family, ps in groups.items():
        ra, rb = [p[0] for p in ps], [p[1] for p in ps]
        for outcome in ("success", "collision"):
            xa = np.array([r["outcome"] == outcome for r in ra])
            xb = np.array([r["outcome"] == outcome for r in rb])
            ci = _bootstrap(xa.astype(float), xb.astype(float), np.mean, rng)
            out.append(
                PairedDifference(
                    family, outcome, len(ps), xa.mean(), xb.mean(), xb.mean() - xa.mean(), ci, _mcnemar(xa, xb)
                )
            )
        for col, name, stat in (("nav.discomfort_time", "mean", np.mean), ("nav.min_separation", "median", np.median)):
            va = np.array([r.get(col) if r.get(col) is not None else math.nan for r in ra], dtype=float)
            vb = np.array([r.get(col) if r.get(col) is not None else math.nan for r in rb], dtype=float)
            ok = np.isfinite(va) & np.isfinite(vb)
            va, vb = va[ok], vb[ok]
            if not len(va):
                continue
            ci = _bootstrap(va, vb, stat, rng)
            sa, sb = float(stat(va)), float(stat(vb))
            out.append(PairedDifference(family, f"{col} ({name})", len(va), sa, sb, sb - sa, ci, math.nan))
    return out
