"""The report of a sweep: ``report.md`` with rate tables (Wilson 95 % intervals) per scenario family, perception
mode and planner, metric distributions (``distributions.png``), rates with their intervals (``rates.png``) and the
worst episodes with links to their recordings."""

from __future__ import annotations

import math
from pathlib import Path

from simval.sweep.aggregate import GROUP_KEYS, OUTCOMES, groups, rates
from simval.sweep.stats import statistic

RATE_OUTCOMES = ("success", "collision", "timeout", "error")
DISTRIBUTIONS = (  # (column, label, unit)
    ("nav.time_to_goal", "time to goal", "s"),
    ("nav.path_length", "path length", "m"),
    ("nav.min_separation", "minimum separation", "m"),
    ("nav.discomfort_time", "discomfort time", "s"),
    ("lat.perception_ms", "perception latency (median per episode)", "ms"),
    ("lat.plan_ms", "planner latency (median per episode)", "ms"),
)
WORST = 10


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f}"


def rate_table(rows: list[dict], keys: tuple[str, ...]) -> list[str]:
    head = " | ".join(keys)
    lines = [f"| {head} | n | " + " | ".join(f"{o} % [95 % CI]" for o in RATE_OUTCOMES) + " |"]
    lines.append("|" + "---|" * (len(keys) + 1 + len(RATE_OUTCOMES)))
    for key, sel in groups(rows, keys).items():
        r = rates(sel)
        cells = []
        for o in RATE_OUTCOMES:
            lo, hi = r.interval(o)
            cells.append(f"{_pct(r.rate(o))} [{_pct(lo)}, {_pct(hi)}]")
        lines.append("| " + " | ".join(str(k) for k in key) + f" | {r.n} | " + " | ".join(cells) + " |")
    return lines


def severity(row: dict) -> tuple:
    """Sort key, worst first: errors, collisions, timeouts, then the smallest separation and most discomfort."""
    rank = {"error": 0, "collision": 1, "timeout": 2, "success": 3}[row["outcome"]]
    sep = row.get("nav.min_separation")
    return (rank, sep if sep is not None else math.inf, -(row.get("nav.discomfort_time") or 0.0))


def worst_table(rows: list[dict], n: int = WORST) -> list[str]:
    lines = [
        "| scenario | seed | mode | planner | outcome | min separation (m) | distance left (m) | recording |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=severity)[:n]:
        sep, left = r.get("nav.min_separation"), r.get("distance_to_goal_m")
        rec = f"[{r['recording']}]({r['recording']})" if r.get("recording") else (r.get("error") or "-")
        lines.append(
            f"| {r['scenario']} | {r['seed']} | {r['mode']} | {r['planner']} | {r['outcome']} | "
            f"{'n/a' if sep is None else f'{sep:.2f}'} | {'n/a' if left is None else f'{left:.2f}'} | {rec} |"
        )
    return lines


def distribution_table(rows: list[dict]) -> list[str]:
    lines = ["| metric | episodes | median | p5 | p95 | min | max |", "|---|---|---|---|---|---|---|"]
    ok = [r for r in rows if r["status"] == "ok"]
    for col, label, unit in DISTRIBUTIONS:
        v = [r.get(col) for r in ok]
        n = sum(x is not None for x in v)
        stats = [statistic(v, s) for s in ("median", "p5", "p95", "min", "max")]
        lines.append(
            f"| {label} ({unit}) | {n} | "
            + " | ".join("n/a" if not math.isfinite(s) else f"{s:.3g}" for s in stats)
            + " |"
        )
    return lines


def plot_rates(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = groups(rows, GROUP_KEYS)
    labels = [" / ".join(str(x) for x in (k[0], k[1], k[2].rsplit(":", 1)[-1])) for k in g]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(g) + 3), 4.0))
    width = 0.8 / len(RATE_OUTCOMES)
    for j, o in enumerate(RATE_OUTCOMES):
        vals, err_lo, err_hi = [], [], []
        for sel in g.values():
            r = rates(sel)
            p, (lo, hi) = r.rate(o), r.interval(o)
            vals.append(p)
            err_lo.append(max(p - lo, 0.0))
            err_hi.append(max(hi - p, 0.0))
        xs = [i + (j - 1.5) * width for i in range(len(g))]
        ax.bar(xs, vals, width, yerr=[err_lo, err_hi], capsize=2, label=o)
    ax.set_xticks(range(len(g)), labels, rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("rate (Wilson 95 % interval)")
    ax.legend(fontsize=8, ncols=4)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_distributions(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    g = groups(ok, GROUP_KEYS)
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (col, label, unit) in zip(axes.ravel(), DISTRIBUTIONS, strict=True):
        data, names = [], []
        for k, sel in g.items():
            v = [r[col] for r in sel if r.get(col) is not None]
            if v:
                data.append(v)
                names.append(f"{k[0]}\n{k[1]}")
        if data:
            ax.boxplot(data)
            ax.set_xticks(range(1, len(names) + 1), names, fontsize=7)
        ax.set_title(f"{label} ({unit})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(out: Path, rows: list[dict], spec, gates_failed: list[str]) -> Path:
    """report.md, rates.png and distributions.png in ``out``; returns the Markdown's path."""
    out = Path(out)
    r = rates(rows)
    lines = [
        f"# Sweep {spec.name}",
        "",
        f"{spec.description}" if spec.description else "",
        "",
        f"{len(rows)} of {spec.num_tasks} tasks: {', '.join(f'{r.counts[o]} {o}' for o in OUTCOMES)}. "
        f"Spec `{spec.source}`; table `results.parquet` / `results.json`. Rates are over all tasks (errors "
        "included), with Wilson 95 % intervals.",
        "",
    ]
    if spec.gates:
        lines += ["## Gates", ""]
        failed = set(gates_failed)
        for g in spec.gates:
            msg = next((m for m in failed if g.text in m), None)
            lines.append(f"- {'FAILED' if msg else 'passed'}: `{g.text}`" + (f" ({msg})" if msg else ""))
        lines.append("")
    if rows:
        plot_rates(rows, out / "rates.png")
        plot_distributions(rows, out / "distributions.png")
        lines += ["## Rates by scenario family, perception mode and planner", ""]
        lines += rate_table(rows, GROUP_KEYS) + [""]
        for key in GROUP_KEYS:
            lines += [f"### By {key}", ""] + rate_table(rows, (key,)) + [""]
        lines += ["![rates](rates.png)", "", "## Metric distributions", ""]
        lines += distribution_table(rows) + ["", "![distributions](distributions.png)", ""]
        lines += ["## Worst episodes", ""] + worst_table(rows) + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
