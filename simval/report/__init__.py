"""Scores, CI gates, figures and the JSON / Markdown report of a closed-loop run.

The gates are imported eagerly (light: ``simval run --help`` lists their metrics); scoring and writing pull in torch
and the metrics, so they load on first use."""

from simval.report.gates import Gate, check_gates, parse_comparison, parse_gate

_LAZY = {
    "RunScores": "simval.report.scores",
    "score_run": "simval.report.scores",
    "write_report": "simval.report.write",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'simval.report' has no attribute {name!r}")


__all__ = ["Gate", "RunScores", "check_gates", "parse_comparison", "parse_gate", "score_run", "write_report"]
