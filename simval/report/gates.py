"""CI gates on the scores of ``simval run``.

Two forms: ``--fail-under METRIC=VALUE`` takes the metric's own direction (table below), and ``--gate 'METRIC>=VALUE'``
/ ``--gate 'METRIC<=VALUE'`` states the comparator. Every metric has a direction: "at least" for rates, scores and
frames per second (``lat.loop_fps``), "at most" for counts of errors, distances, times and latencies. A name that
no run produces is refused before the run starts.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

_CLASS = r"(Pedestrian|Car|Cyclist)"
# (pattern, direction, what it is); directions: True = at most (an upper bound), False = at least
METRICS: tuple[tuple[str, bool, str], ...] = (
    (rf"det\.AP\.{_CLASS}", False, "3-D AP_R40 per class, %"),
    (r"det\.(mAP|centre_mAP)", False, "detection mAP, centre-distance mAP, %"),
    (r"det\.frames", False, "frames scored"),
    (r"trk\.(MOTA|IDF1|HOTA|DetA|AssA)", False, "tracking scores, %"),
    (r"trk\.(mostly_tracked|truth_objects)", False, "counts of tracked / truth objects"),
    (
        r"trk\.(MOTP|id_switches(_occlusion|_out_of_range|_association)?|false_positives|misses)",
        True,
        "localisation error (m) and error counts (id switches also by cause)",
    ),
    (rf"pred\.(minADE|minFDE|miss_rate)\d+(\.{_CLASS})?", True, "prediction errors (m) and miss rate"),
    (r"pred\.(samples|horizon_s)", False, "prediction samples, horizon (s)"),
    (r"nav\.(success|reached_goal|min_separation)", False, "success, goal reached (0/1), min separation (m)"),
    (
        r"nav\.(collisions|time_to_goal|path_length|discomfort_time|duration|infeasible_plans|stalls|stalled_time|"
        r"recoveries|deadlock)",
        True,
        "collisions, times (s), path length (m), infeasible plans, stalls, recoveries, deadlock (0/1)",
    ),
    (r"lat\.loop_fps", False, "closed-loop frames per second"),
    (r"lat\.\w+_ms", True, "latencies (median, p90), ms"),
)
_COMPILED = tuple((re.compile(p + r"\Z"), upper) for p, upper, _ in METRICS)


def known(metric: str) -> bool:
    return any(rx.match(metric) for rx, _ in _COMPILED)


def at_most(metric: str) -> bool:
    """True when the metric's gate is an upper bound. Raises ValueError for a metric no run produces."""
    for rx, upper in _COMPILED:
        if rx.match(metric):
            return upper
    raise ValueError(f"unknown metric {metric!r}; known: {metric_help()}")


def metric_help() -> str:
    """One line per metric family with its direction (for ``--help`` and errors)."""
    return "; ".join(f"{p.replace(chr(92), '')} ({'at most' if u else 'at least'}: {w})" for p, u, w in METRICS)


@dataclass(frozen=True)
class Gate:
    metric: str
    threshold: float
    upper: bool  # True: metric <= threshold passes; False: metric >= threshold passes
    text: str = ""  # as written on the command line

    def check(self, scores: dict[str, float]) -> str | None:
        """None when the gate passes, else the message."""
        if self.metric not in scores:
            known_here = ", ".join(sorted(scores))
            return f"gate {self.describe()}: {self.metric} was not measured in this run; measured: {known_here}"
        v = scores[self.metric]
        if not math.isfinite(v):
            return f"{self.metric} = {v} (not measured in this run) fails the gate {self.describe()}"
        ok = v <= self.threshold if self.upper else v >= self.threshold
        return None if ok else f"{self.metric} = {v:.4g} fails the gate {self.describe()}"

    def describe(self) -> str:
        return f"{self.metric} {'<=' if self.upper else '>='} {self.threshold:g}"


def _threshold(text: str, value: str, flag: str) -> float:
    try:
        threshold = float(value)
    except ValueError:
        raise ValueError(f"{flag} {text!r}: {value.strip()!r} is not a number") from None
    if not math.isfinite(threshold):
        raise ValueError(f"{flag} {text!r}: the threshold must be finite")
    return threshold


def _check_known(name: str, text: str, flag: str) -> None:
    if not known(name):
        raise ValueError(f"{flag} {text!r}: unknown metric {name!r}; known: {metric_help()}")


def parse_gate(text: str) -> Gate:
    """``--fail-under``: ``det.mAP=70`` -> Gate in the metric's own direction. Raises ValueError naming the text."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name or name[-1] in "<>":
        raise ValueError(f"--fail-under {text!r}: expected METRIC=VALUE, e.g. det.mAP=70 or nav.collisions=0")
    _check_known(name, text, "--fail-under")
    return Gate(name, _threshold(text, value, "--fail-under"), at_most(name), text)


def parse_comparison(text: str) -> Gate:
    """``--gate``: ``lat.loop_fps>=10`` or ``nav.collisions<=0`` -> Gate with the stated comparator."""
    m = re.fullmatch(r"\s*([\w.]+)\s*(>=|<=)\s*(\S+)\s*", text)
    if not m:
        raise ValueError(f"--gate {text!r}: expected METRIC>=VALUE or METRIC<=VALUE, e.g. 'lat.loop_fps>=10'")
    name, op, value = m.groups()
    _check_known(name, text, "--gate")
    return Gate(name, _threshold(text, value, "--gate"), op == "<=", text)


def check_gates(gates: list[Gate], scores: dict[str, float]) -> list[str]:
    """Messages of the failed gates (empty: all pass)."""
    return [m for g in gates if (m := g.check(scores)) is not None]
