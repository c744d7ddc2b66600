"""The report of a run: ``report.json`` (every score, the run's set-up and notes), ``report.md`` (tables and the
figures) and the PNG figures, in one folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

from simval.bench.common import machine_info
from simval.loop import LoopResult
from simval.report import plots
from simval.report.scores import RunScores

FIGURES = {
    "bev": "bev_snapshots.png",
    "pr": "precision_recall.png",
    "ade": "ade_by_horizon.png",
    "latency": "latency.png",
}


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def report_payload(result: LoopResult, scores: RunScores, gates: list[str] | None = None) -> dict:
    sc = result.scenario
    return _clean(
        {
            "scenario": {
                "name": sc.name,
                "map": sc.map,
                "source": sc.source,
                "seed": result.world.seed,
                "frames": len(result.records),
                "sim_time_s": result.world.time,
                "agents": sc.num_agents,
            },
            "perception": result.config.perception.mode.value,
            "notes": result.notes,
            "scores": scores.as_dict(),
            "metrics": scores.flat(),
            "gates_failed": gates or [],
            "wall_s": result.wall_s,
            "machine": machine_info(),
        }
    )


def _fmt(v) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.3f}"
    return str(v)


def _table(title: str, d: dict) -> list[str]:
    lines = [f"### {title}", "", "| metric | value |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in d.items()]
    return lines + [""]


def write_markdown(path: Path, result: LoopResult, scores: RunScores, gates: list[str]) -> Path:
    sc = result.scenario
    lines = [
        f"# simval run: {sc.name}",
        "",
        f"Map `{sc.map}`, seed {result.world.seed}, {len(result.records)} frames ({result.world.time:.1f} s simulated, "
        f"{result.wall_s:.1f} s wall), perception `{result.config.perception.mode.value}`.",
        "",
    ]
    lines += [f"- {n}" for n in result.notes] + [""]
    if gates:
        lines += ["**Gates failed:**", ""] + [f"- {g}" for g in gates] + [""]
    lines += _table("Navigation", scores.navigation)
    lines += _table("Detection (AP_R40 3D moderate, %)", scores.detection)
    lines += _table("Tracking (3D IoU 0.25)", scores.tracking)
    lines += _table("Prediction (matched tracks, metres)", scores.prediction)
    lines += _table("Latency (ms per frame, medians and 90th percentiles)", scores.latency)
    lines += ["## Figures", ""]
    lines += [f"![{k}]({v})" for k, v in FIGURES.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_report(out: Path, result: LoopResult, scores: RunScores, gates: list[str] | None = None) -> dict[str, Path]:
    """Write report.json, report.md and the figures into ``out``; returns the paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gates = gates or []
    paths = {
        "bev": plots.plot_bev_snapshots(result, out / FIGURES["bev"]),
        "pr": plots.plot_pr_curves(scores, out / FIGURES["pr"]),
        "ade": plots.plot_ade_by_horizon(scores, out / FIGURES["ade"]),
        "latency": plots.plot_latency(scores, out / FIGURES["latency"]),
    }
    paths["json"] = out / "report.json"
    paths["json"].write_text(json.dumps(report_payload(result, scores, gates), indent=2, default=float) + "\n")
    paths["md"] = write_markdown(out / "report.md", result, scores, gates)
    return paths
