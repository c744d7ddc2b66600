"""The driver of a sweep: expand the spec, skip finished tasks, feed an executor, retry, write the table.

Retries: a task that raises or whose worker dies is run again, up to ``spec.retries`` more times; after the last
attempt its row records it as failed with the error (never dropped). Each finished task's row is saved as it
arrives (``SweepStore``), so stopping the driver at any point loses at most the tasks in flight.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from simval.sweep.aggregate import check_sweep_gates
from simval.sweep.episode import failed_row
from simval.sweep.executor import Executor
from simval.sweep.spec import SweepSpec
from simval.sweep.store import SweepStore
from simval.sweep.tasks import Task


@dataclass(frozen=True)
class SweepResult:
    rows: list[dict]  # the table, in the spec's order
    ran: int  # tasks run now (the others were finished before)
    skipped: int  # finished before this run
    failed: int  # rows with status "failed"
    gates_failed: list[str]
    wall_s: float
    complete: bool  # every task of the spec has a row
    table_files: tuple[Path, ...] = ()


def run_sweep(
    spec: SweepSpec,
    out: Path,
    executor: Callable[[], Executor],
    progress: bool = True,
    stop_after: int | None = None,
    on_outcome: Callable[[Task, object], None] | None = None,
) -> SweepResult:
    """Run the unfinished tasks of ``spec`` into ``out``. ``executor``: builds the backend (only when there is work).
    ``stop_after``: stop once that many tasks have finished in this run, abandoning the ones in flight (what an
    interruption does; for the tests and for trying a spec). ``on_outcome(task, outcome)`` sees every attempt."""
    store = SweepStore(out)
    tasks = spec.tasks()
    store.prepare(spec.record_json(len(tasks)))
    todo = deque(t for t in tasks if store.finished(t) is None)
    skipped = len(tasks) - len(todo)
    ran = 0
    t0 = time.perf_counter()
    if todo:
        ran = _drive(spec, store, todo, executor, len(tasks), skipped, progress, stop_after, on_outcome)
    rows = store.table(tasks)
    files = store.write_table(rows)
    complete = len(rows) == len(tasks)
    gates = check_sweep_gates(spec.gates, rows) if complete else []
    return SweepResult(
        rows=rows,
        ran=ran,
        skipped=skipped,
        failed=sum(r["status"] == "failed" for r in rows),
        gates_failed=gates,
        wall_s=time.perf_counter() - t0,
        complete=complete,
        table_files=files,
    )


def _drive(spec, store, todo, make_executor, total, skipped, progress, stop_after, on_outcome) -> int:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    by_id = {t.task_id: t for t in todo}
    attempts = dict.fromkeys(by_id, 0)
    finished = failures = 0
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    executor = make_executor()
    in_flight = 0
    try:
        with Progress(*columns, disable=not progress) as bar:
            bar_task = bar.add_task(f"sweep {spec.name}", total=total, completed=skipped)
            while todo or in_flight:
                while todo and in_flight < executor.capacity:
                    task = todo.popleft()
                    attempts[task.task_id] += 1
                    executor.submit(task.to_json(), str(store.out))
                    in_flight += 1
                for o in executor.poll(timeout=0.2):
                    in_flight -= 1
                    task = by_id.get(o.task_id)
                    if task is None:  # not a task of this run (an executor shared across runs)
                        continue
                    if on_outcome is not None:
                        on_outcome(task, o)
                    if o.ok:
                        store.save({**o.row, "attempts": attempts[task.task_id]})
                    elif attempts[task.task_id] <= spec.retries:
                        todo.appendleft(task)  # again, first
                        continue
                    else:
                        store.save(failed_row(task, o.error, attempts[task.task_id]))
                        failures += 1
                    finished += 1
                    bar.update(
                        bar_task,
                        advance=1,
                        description=f"sweep {spec.name}" + (f" ({failures} failed)" if failures else ""),
                    )
                    if stop_after is not None and finished >= stop_after:
                        return finished
    finally:
        executor.close()
    return finished
