"""The executor interface of the sweeps and the local backend (spawned worker processes).

An executor runs tasks (plain ``Task.to_json()`` dicts) through ``simval.sweep.episode.execute`` somewhere and hands
back ``Outcome``s; retries, the table and the progress bar are the driver's (``simval.sweep.runner``)::

    class Executor(Protocol):
        capacity: int                                      # tasks it runs at once
        def submit(self, task: dict, out: str) -> None: ...  # at most ``capacity`` in flight; out: the sweep folder
        def poll(self, timeout: float) -> list[Outcome]: ...  # finished (or crashed) tasks since the last poll
        def close(self) -> None: ...

``LocalExecutor`` keeps one spawned process per worker, each with its own pipe, and watches the processes: a worker
that dies mid-task (killed, out of memory, a crash in native code) yields a crashed ``Outcome`` for that task only
and is replaced; the other workers go on. (A ``ProcessPoolExecutor`` would mark the whole pool broken and lose every
task in flight.) Workers are spawned, never forked: a process that forks after creating a MuJoCo Renderer hangs in
its children.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Protocol


@dataclass(frozen=True)
class Outcome:
    task_id: str
    ok: bool
    row: dict | None = None  # the table row when ok
    error: str | None = None  # the error (or how the worker died) when not
    crashed: bool = False  # the worker died running it (as opposed to the task raising)
    exec_s: float | None = None  # s the worker spent on it (for the overhead measurements)


class Executor(Protocol):
    capacity: int

    def submit(self, task: dict, out: str) -> None: ...

    def poll(self, timeout: float) -> list[Outcome]: ...

    def close(self) -> None: ...


def outcome_from(result: dict) -> Outcome:
    """An ``Outcome`` from what ``execute`` returned."""
    if result["ok"]:
        return Outcome(result["task_id"], True, row=result["row"], exec_s=result["row"].get("wall_s"))
    return Outcome(result["task_id"], False, error=result["error"])


def _worker_main(conn) -> None:
    from simval.sweep.episode import execute, prepare_worker

    prepare_worker()
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the driver is gone
            return
        if msg is None:
            return
        task, out = msg
        conn.send(execute(task, out))


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.task: dict | None = None  # the task it is running

    @property
    def task_id(self) -> str:
        from simval.sweep.tasks import Task

        return Task.from_json(self.task).task_id


class LocalExecutor:
    """``workers`` spawned processes on this machine."""

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError(f"--workers: must be >= 1, got {workers}")
        self.capacity = workers
        self._ctx = mp.get_context("spawn")
        self._workers = [_Worker(self._ctx) for _ in range(workers)]

    @property
    def pids(self) -> list[int]:
        """Process ids of the current workers (the tests kill one)."""
        return [w.proc.pid for w in self._workers]

    def submit(self, task: dict, out: str) -> None:
        idle = next((w for w in self._workers if w.task is None), None)
        if idle is None:
            raise RuntimeError("LocalExecutor.submit: every worker is busy (submit at most `capacity` tasks)")
        idle.task = task
        idle.conn.send((task, str(out)))

    def poll(self, timeout: float) -> list[Outcome]:
        busy = [w for w in self._workers if w.task is not None]
        if not busy:
            return []
        ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout))
        done = []
        for w in busy:
            dead = w.proc.sentinel in ready
            if w.conn in ready:
                try:
                    done.append(outcome_from(w.conn.recv()))
                    w.task = None
                    continue
                except (EOFError, OSError):  # the pipe closed: the process died before answering
                    dead = True
            if dead:
                w.proc.join(timeout=5)
                code = w.proc.exitcode
                done.append(
                    Outcome(w.task_id, False, error=f"worker process died (exit code {code}) mid-task", crashed=True)
                )
                self._replace(w)
        for w in self._workers:  # died right after answering: replaced before it is given another task
            if w.task is None and not w.proc.is_alive():
                self._replace(w)
        return done

    def _replace(self, dead: _Worker) -> None:
        dead.conn.close()
        i = self._workers.index(dead)
        self._workers[i] = _Worker(self._ctx)

    def close(self) -> None:
        for w in self._workers:
            try:
                if w.proc.is_alive():
                    w.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for w in self._workers:
            w.proc.join(timeout=10)
            if w.proc.is_alive():  # still busy with a task: it is abandoned (the sweep is being stopped)
                w.proc.terminate()
                w.proc.join(timeout=5)
            w.conn.close()

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
