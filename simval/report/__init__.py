"""Scores, CI gates, figures and the JSON / Markdown report of a closed-loop run."""

from simval.report.gates import Gate, check_gates, parse_comparison, parse_gate
from simval.report.scores import RunScores, score_run
from simval.report.write import write_report

__all__ = ["Gate", "RunScores", "check_gates", "parse_comparison", "parse_gate", "score_run", "write_report"]
