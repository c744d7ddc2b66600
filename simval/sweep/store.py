"""The sweep's output folder: one file per finished task, and the table built from them.

```
OUT/sweep.json            the spec (its text and source) and the task count of the last run
OUT/tasks/TASK_ID.json    the row of a finished task (ok, or failed after its retries), written atomically
OUT/results.parquet       the table: one row per task of the spec, in the spec's order (pyarrow)
OUT/results.json          the same rows as JSON (NaN as null)
OUT/recordings/ID.rrd     rerun recordings (by default only of the episodes that did not succeed)
OUT/report.md, *.png      the report (simval.sweep.report)
```

A task's file exists only once it is finished, so an interrupted sweep resumes by running the tasks without one;
the table is rebuilt from the files, so a resumed sweep's table equals an uninterrupted one (timings aside).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from simval.sweep.tasks import Task

TASKS_DIR = "tasks"
TABLE_PARQUET = "results.parquet"
TABLE_JSON = "results.json"
SPEC_FILE = "sweep.json"
FIRST_COLUMNS = (
    "index",
    "task_id",
    "family",
    "scenario",
    "seed",
    "mode",
    "planner",
    "status",
    "outcome",
    "error",
    "attempts",
    "frames",
    "sim_time_s",
    "distance_to_goal_m",
    "state_hash",
    "recording",
    "code_version",
    "notes",
)
LAST_COLUMNS = ("wall_s", "started_at", "finished_at", "worker")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class SweepStore:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.tasks_dir = self.out / TASKS_DIR

    def prepare(self, spec_record: dict) -> None:
        """Create the folder (checking it takes files) and record the spec."""
        if self.out.exists() and not self.out.is_dir():
            raise ValueError(f"--out {self.out}: is a file, not a folder")
        try:
            self.tasks_dir.mkdir(parents=True, exist_ok=True)
            _atomic_write(self.out / SPEC_FILE, json.dumps(spec_record, indent=2) + "\n")
        except OSError as exc:
            raise ValueError(f"--out {self.out}: cannot write there ({exc.strerror or exc})") from None

    def finished(self, task: Task) -> dict | None:
        p = self.tasks_dir / f"{task.task_id}.json"
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except (ValueError, OSError):  # a damaged row file: the task runs again
            return None

    def save(self, row: dict) -> None:
        _atomic_write(self.tasks_dir / f"{row['task_id']}.json", json.dumps({k: _clean(v) for k, v in row.items()}))

    def table(self, tasks: list[Task]) -> list[dict]:
        """The finished rows of ``tasks`` in their order (missing tasks are left out)."""
        rows = []
        for t in tasks:
            row = self.finished(t)
            if row is not None:
                rows.append({**row, "index": t.index, "family": t.family, "scenario": t.scenario_name})
        return rows

    def write_table(self, rows: list[dict]) -> tuple[Path, Path]:
        """results.parquet and results.json of ``rows``."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        columns = ordered_columns(rows)
        full = [{c: _clean(r.get(c)) for c in columns} for r in rows]
        js = self.out / TABLE_JSON
        _atomic_write(js, json.dumps({"columns": columns, "rows": full}, indent=1) + "\n")
        pa_table = pa.Table.from_pylist(full, schema=_schema(full, columns))
        pq_path = self.out / TABLE_PARQUET
        tmp = pq_path.with_name(f".{pq_path.name}.tmp{os.getpid()}")
        pq.write_table(pa_table, tmp)
        os.replace(tmp, pq_path)
        return pq_path, js


def ordered_columns(rows: list[dict]) -> list[str]:
    seen = set().union(*(r.keys() for r in rows)) if rows else set(FIRST_COLUMNS)
    metrics = sorted(seen - set(FIRST_COLUMNS) - set(LAST_COLUMNS))
    return (
        [c for c in FIRST_COLUMNS if c in seen or c in ("error", "recording")]
        + metrics
        + [c for c in LAST_COLUMNS if c in seen]
    )


def _schema(rows: list[dict], columns: list[str]):
    """Column types from the values (a metric that is null everywhere is a float column, not a null one)."""
    import pyarrow as pa

    fields = []
    for c in columns:
        values = [r[c] for r in rows if r[c] is not None]
        if c in ("index", "seed", "attempts", "frames"):
            t = pa.int64()
        elif values and all(isinstance(v, str) for v in values) or c in ("error", "recording", "notes", "worker"):
            t = pa.string()
        elif all(isinstance(v, bool) for v in values) and values:
            t = pa.bool_()
        else:
            t = pa.float64()
        fields.append(pa.field(c, t))
    return pa.schema(fields)


def read_table(out: Path) -> list[dict]:
    """The rows of a finished sweep folder (its results.json)."""
    p = Path(out) / TABLE_JSON
    if not p.is_file():
        raise FileNotFoundError(f"{p} not found: not a sweep folder (run `simval sweep SPEC --out {out}` first)")
    return json.loads(p.read_text())["rows"]
