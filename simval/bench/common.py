"""Shared benchmark helpers: repeated timing with medians, table printing, JSON output and machine facts."""

from __future__ import annotations

import math
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Timing:
    median_s: float
    min_s: float
    max_s: float
    repeats: int
    cpu_median_s: float = float("nan")  # median CPU time of this process (less sensitive to other load on the machine)

    @property
    def median_ms(self) -> float:
        return self.median_s * 1e3

    @property
    def cpu_median_ms(self) -> float:
        return self.cpu_median_s * 1e3


def time_call(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> Timing:
    """Run ``fn`` ``warmup`` times untimed, then ``repeats`` times; return median/min/max wall time and median CPU
    time."""
    for _ in range(warmup):
        fn()
    samples, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return Timing(statistics.median(samples), min(samples), max(samples), repeats, statistics.median(cpu))


def time_calls_interleaved(
    fns: dict[str, Callable[[], object]], repeats: int = 5, warmup: int = 1
) -> dict[str, Timing]:
    """:func:`time_call` for several functions called in turn within each repeat, so that a change of the load on the
    machine affects all of them alike (for ratios measured in the same run)."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    wall: dict[str, list[float]] = {name: [] for name in fns}
    cpu: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    return {
        name: Timing(statistics.median(w), min(w), max(w), repeats, statistics.median(cpu[name]))
        for name, w in wall.items()
    }


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[object]], width: int | None = None) -> None:
    """Print a table with rich; floats shown with 3 significant decimals, NaN / inf as "n/a" (not measured, e.g. a
    class without truth). ``width``: console columns (default: rich's choice, 80 when not a terminal)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for col in columns:
        table.add_column(str(col), justify="right")
    for row in rows:
        table.add_row(*[_cell(v) for v in row])
    Console(width=width).print(table)


def _cell(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3f}" if math.isfinite(v) else "n/a"
    return str(v)


def write_json(path: Path | None, payload: dict) -> None:
    """Write a benchmark's results (creating parent folders) when --json was given."""
    if path is None:
        return
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    print(f"wrote {path}")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), for every figure we report."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """What the numbers were measured on, for the JSON output."""
    import os

    import torch

    return {
        "cpu_model": cpu_model(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cuda": torch.cuda.is_available(),
    }
