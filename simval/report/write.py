"""The report of a run: ``report.json`` (every score, the run's set-up and notes), ``report.md`` (tables and the
figures) and the PNG figures, in one folder."""

from __future__ import annotations

import dataclasses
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


def separation_definition(result: LoopResult) -> str:
    """What ``nav.min_separation`` measures (below the navigation table)."""
    wc = result.world.wheelchair
    return (
        f"min_separation: clearance between the robot's footprint ({wc.length:g} x {wc.width:g} m) and the agents' "
        "truth boxes, negative where they overlap (by that depth). The boxes enclose the bodies, so the bodies were "
        "at least this far apart; collisions counts the simulator's contacts of the bodies themselves."
    )


def switch_definition(scores: RunScores) -> str:
    """How the id switches split by cause (below the tracking table)."""
    t = scores.tracking
    if "id_switches" not in t:
        return ""
    n = {c: t.get(f"id_switches_{c}", 0) for c in ("occlusion", "out_of_range", "association")}
    return (
        f"id_switches = {t['id_switches']}: {n['occlusion']} after an occlusion (the agent was in range but no sensor "
        f"saw it in a frame since its last match), {n['out_of_range']} after it left the scored range, "
        f"{n['association']} by association (no such gap: the tracker gave the agent another track)."
    )


def separation_caveats(scores: RunScores) -> list[str]:
    """A note when ``nav.min_separation`` is negative beside zero collisions, else none."""
    nav = scores.navigation
    sep = nav.get("min_separation", math.inf)
    if not (math.isfinite(sep) and sep < 0 and nav.get("collisions", 0) == 0):
        return []
    return [
        f"nav.min_separation = {sep:.3f} m with no collision: an agent's box overlapped the robot's footprint by "
        f"{-sep:.3f} m where the shapes inside them (limbs, wheels, casters) did not touch"
    ]


def deadlock_notes(scores: RunScores) -> list[str]:
    """The reason of a deadlock (``nav.deadlock``), else none."""
    reason = scores.navigation.get("deadlock_reason")
    return [reason] if reason else []


def fired_events(result: LoopResult) -> list:
    """The scenario's scripted events that fired during the run (``simval.world.events.FiredEvent``), in order."""
    return list(getattr(result.world, "fired_events", ()))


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
            "events": [dataclasses.asdict(e) for e in fired_events(result)],
            "notes": result.notes + separation_caveats(scores) + deadlock_notes(scores),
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
    lines += _table("Navigation", {k: v for k, v in scores.navigation.items() if not isinstance(v, str)})
    lines += [separation_definition(result), ""]
    lines += [f"**Note:** {n}.\n" for n in separation_caveats(scores)]
    lines += [f"**Deadlock:** {n}.\n" for n in deadlock_notes(scores)]
    if fired_events(result):
        lines += ["### Scripted events", "", "| time [s] | event | action | agents |", "|---|---|---|---|"]
        lines += [
            f"| {e.time:.2f} | {e.name} | {e.action} | {', '.join(map(str, e.track_ids))} |"
            for e in fired_events(result)
        ]
        lines += [""]
    lines += _table("Detection (AP_R40 3D moderate, %)", scores.detection)
    lines += _table("Tracking (3D IoU 0.25)", scores.tracking)
    lines += [switch_definition(scores), ""]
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
