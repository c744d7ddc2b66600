"""Aggregates of a sweep table and the gates on them.

Every task is one of four outcomes: ``success`` (goal reached, no collision), ``collision``, ``timeout`` (the scenario
ended first) or ``error`` (every attempt failed). Rates are over all tasks of a group, errors included, so a sweep
whose tasks crash cannot pass a success gate.

Gates (``gates = [...]`` in a spec, ``simval sweep --gate``): ``NAME >= VALUE`` or ``NAME <= VALUE`` where NAME is a
rate (``success``, ``collision_rate``, ``timeout_rate``, ``error_rate``) or ``METRIC.STAT``: a per-episode metric of
``simval run`` (``nav.min_separation``, ``lat.perception_ms``, ...) and a statistic over the episodes (``mean``,
``median``, ``min``, ``max``, ``p5`` ... ``p99``), e.g. ``lat.perception_ms.p95 <= 50``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

from simval.sweep.stats import STATS, statistic, wilson

OUTCOMES = ("success", "collision", "timeout", "error")
RATES = {"success": "success", "collision_rate": "collision", "timeout_rate": "timeout", "error_rate": "error"}
GROUP_KEYS = ("family", "mode", "planner")


@dataclass(frozen=True)
class Rates:
    n: int
    counts: dict[str, int]  # outcome -> tasks

    def rate(self, outcome: str) -> float:
        return self.counts.get(outcome, 0) / self.n if self.n else float("nan")

    def interval(self, outcome: str) -> tuple[float, float]:
        return wilson(self.counts.get(outcome, 0), self.n)


def rates(rows: Iterable[dict]) -> Rates:
    rows = list(rows)
    return Rates(len(rows), {o: sum(r["outcome"] == o for r in rows) for o in OUTCOMES})


def groups(rows: list[dict], keys: tuple[str, ...] = GROUP_KEYS) -> dict[tuple, list[dict]]:
    """Rows by the values of ``keys``, in the order groups first appear."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def aggregate(rows: list[dict], name: str) -> float:
    """The value of a gate's NAME over ``rows`` (raises ValueError for an unknown name)."""
    if name in RATES:
        return rates(rows).rate(RATES[name])
    metric, _, stat = name.rpartition(".")
    if not metric or stat not in STATS:
        raise ValueError(
            f"unknown aggregate {name!r}: expected one of {', '.join(RATES)} or METRIC.STAT with STAT one of "
            f"{', '.join(STATS)} (e.g. nav.min_separation.median, lat.perception_ms.p95)"
        )
    return statistic([r.get(metric) for r in rows if r["status"] == "ok"], stat)


@dataclass(frozen=True)
class SweepGate:
    name: str  # a rate or METRIC.STAT
    upper: bool  # True: value <= threshold passes
    threshold: float
    where: tuple[tuple[str, str], ...] = ()  # (column, value) filters: only these rows are gated

    @property
    def text(self) -> str:
        scope = "".join(f" [{k}={v}]" for k, v in self.where)
        return f"{self.name} {'<=' if self.upper else '>='} {self.threshold:g}{scope}"

    def check(self, rows: list[dict]) -> str | None:
        """None when it passes, else the message."""
        sel = [r for r in rows if all(str(r.get(k)) == v for k, v in self.where)]
        if not sel:
            return f"{self.text}: no episode matches"
        value = aggregate(sel, self.name)
        if not math.isfinite(value):
            return f"{self.text}: {self.name} was not measured ({value})"
        ok = value <= self.threshold if self.upper else value >= self.threshold
        return None if ok else f"{self.name} = {value:.4g} fails {self.text} ({len(sel)} episodes)"


_GATE = re.compile(r"\s*([\w.\-]+)\s*(>=|<=)\s*(\S+)\s*\Z")


def parse_sweep_gate(text: str, where: tuple[tuple[str, str], ...] = ()) -> SweepGate:
    """``success >= 0.95`` -> SweepGate. Raises ValueError (worded for the spec reader to prefix)."""
    m = _GATE.match(text)
    if not m:
        raise ValueError(f"expected 'NAME >= VALUE' or 'NAME <= VALUE', e.g. 'success >= 0.95' (got {text!r})")
    name, op, value = m.groups()
    try:
        threshold = float(value)
    except ValueError:
        raise ValueError(f"threshold {value!r} is not a number (got {text!r})") from None
    if not math.isfinite(threshold):
        raise ValueError(f"threshold must be finite (got {text!r})")
    if name not in RATES:
        _check_name(name, text)
    return SweepGate(name, op == "<=", threshold, where)


def _check_name(name: str, text: str) -> None:
    from simval.report.gates import known

    metric, _, stat = name.rpartition(".")
    if stat not in STATS or not metric:
        raise ValueError(
            f"unknown aggregate {name!r}: expected {', '.join(RATES)} or METRIC.STAT with STAT one of "
            f"{', '.join(STATS)} (got {text!r})"
        )
    if not known(metric):
        raise ValueError(f"unknown metric {metric!r}: see `simval run --help` for the metric names (got {text!r})")


def check_sweep_gates(gates: Iterable[SweepGate], rows: list[dict]) -> list[str]:
    return [m for g in gates if (m := g.check(rows)) is not None]
