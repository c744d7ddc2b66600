"""``--fail-under metric=value`` gates for CI. A metric is "at least" (higher is better) unless it is listed in
``AT_MOST`` (collisions, errors, times, latencies): ``nav.collisions=0`` means at most 0 collisions."""

from __future__ import annotations

import math
from dataclasses import dataclass

# Metric names whose gate is an upper bound; prefixes end with '.'.
AT_MOST_PREFIXES = ("lat.",)
AT_MOST = {
    "nav.collisions",
    "nav.time_to_goal",
    "nav.path_length",
    "nav.discomfort_time",
    "nav.infeasible_plans",
    "trk.id_switches",
    "trk.false_positives",
    "trk.misses",
    "trk.MOTP",
}
AT_MOST_STEMS = ("pred.minADE", "pred.minFDE", "pred.miss_rate")


def at_most(metric: str) -> bool:
    return metric in AT_MOST or metric.startswith(AT_MOST_PREFIXES) or metric.startswith(AT_MOST_STEMS)


@dataclass(frozen=True)
class Gate:
    metric: str
    threshold: float

    @property
    def upper(self) -> bool:
        return at_most(self.metric)

    def check(self, scores: dict[str, float]) -> str | None:
        """None when the gate passes, else the message."""
        if self.metric not in scores:
            known = ", ".join(sorted(scores))
            return f"--fail-under {self.metric}: no such metric in this run; known: {known}"
        v = scores[self.metric]
        if not math.isfinite(v):
            return f"{self.metric} = {v} (not measured in this run) fails the gate {self.describe()}"
        ok = v <= self.threshold if self.upper else v >= self.threshold
        return None if ok else f"{self.metric} = {v:.4g} fails the gate {self.describe()}"

    def describe(self) -> str:
        return f"{'<=' if self.upper else '>='} {self.threshold:g}"


def parse_gate(text: str) -> Gate:
    """``det.mAP=70`` -> Gate. Raises ValueError naming the text."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"--fail-under {text!r}: expected METRIC=VALUE, e.g. det.mAP=70 or nav.collisions=0")
    try:
        threshold = float(value)
    except ValueError:
        raise ValueError(f"--fail-under {text!r}: {value!r} is not a number") from None
    if not math.isfinite(threshold):
        raise ValueError(f"--fail-under {text!r}: the threshold must be finite")
    return Gate(name, threshold)


def check_gates(gates: list[Gate], scores: dict[str, float]) -> list[str]:
    """Messages of the failed gates (empty: all pass)."""
    return [m for g in gates if (m := g.check(scores)) is not None]
