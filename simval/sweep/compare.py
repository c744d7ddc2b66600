"""``simval sweep compare A B``: what got worse from sweep A to sweep B, for CI regression checks.

For every group (scenario family, perception mode, planner) present in both: the success, collision, timeout and
error rates (one-sided Fisher exact test, "worse" meaning fewer successes or more of the others) and the
distributions of the navigation metrics (one-sided Mann-Whitney U). A finding is significant when its p-value is
below ``alpha``; only changes for the worse are reported as findings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from simval.sweep.aggregate import GROUP_KEYS, groups, rates
from simval.sweep.stats import rate_worse_p, shift_worse_p, statistic
from simval.sweep.store import read_table

RATE_CHECKS = (("success", False), ("collision", True), ("timeout", True), ("error", True))  # (outcome, higher worse)
METRIC_CHECKS = (  # (column, higher is worse)
    ("nav.min_separation", False),
    ("nav.time_to_goal", True),
    ("nav.discomfort_time", True),
    ("nav.path_length", True),
)


@dataclass(frozen=True)
class Finding:
    group: tuple  # (family, mode, planner)
    what: str  # "success rate", "nav.min_separation median", ...
    a: float
    b: float
    p_value: float
    significant: bool
    n_a: int
    n_b: int


def compare(a_dir: Path, b_dir: Path, alpha: float = 0.05) -> list[Finding]:
    """Findings where B is worse than A (significant or not), by group."""
    if not 0 < alpha < 1:
        raise ValueError(f"--alpha: must be in (0, 1), got {alpha}")
    ga, gb = groups(read_table(a_dir), GROUP_KEYS), groups(read_table(b_dir), GROUP_KEYS)
    common = [k for k in ga if k in gb]
    if not common:
        raise ValueError(f"compare: {a_dir} and {b_dir} share no (family, mode, planner) group")
    out = []
    for key in common:
        ra, rb = rates(ga[key]), rates(gb[key])
        for outcome, higher_worse in RATE_CHECKS:
            pa, pb = ra.rate(outcome), rb.rate(outcome)
            if (pb > pa) if higher_worse else (pb < pa):
                p = rate_worse_p(ra.counts[outcome], ra.n, rb.counts[outcome], rb.n, higher_worse)
                out.append(Finding(key, f"{outcome} rate", pa, pb, p, p < alpha, ra.n, rb.n))
        for col, higher_worse in METRIC_CHECKS:
            va = [r.get(col) for r in ga[key] if r["status"] == "ok"]
            vb = [r.get(col) for r in gb[key] if r["status"] == "ok"]
            ma, mb = statistic(va, "median"), statistic(vb, "median")
            if not (math.isfinite(ma) and math.isfinite(mb)):
                continue
            if (mb > ma) if higher_worse else (mb < ma):
                p = shift_worse_p(va, vb, higher_worse)
                sig = math.isfinite(p) and p < alpha
                out.append(Finding(key, f"{col} median", ma, mb, p, sig, len(va), len(vb)))
    return out


def print_comparison(findings: list[Finding], a: Path, b: Path, alpha: float) -> None:
    from simval.bench.common import print_table

    rows = [
        (
            " / ".join(str(x) for x in f.group),
            f.what,
            f.a,
            f.b,
            f.p_value,
            "WORSE" if f.significant else "",
        )
        for f in findings
    ]
    print_table(f"sweep compare: {a} -> {b} (worse only; alpha {alpha})", ("group", "what", "A", "B", "p", ""), rows)
    sig = [f for f in findings if f.significant]
    print(f"{len(sig)} significant regression(s)" if sig else "no significant regression")
