"""Helpers of the sweep tests (a module of its own: test files import it; ``conftest`` is a name several test
folders share)."""

from pathlib import Path


class Shared:
    """An executor shared by the tests of a module (spawning workers is most of a tiny sweep's time): the runner's
    ``close()`` leaves it running; the fixture closes it."""

    def __init__(self, executor):
        self.executor = executor
        self.capacity = executor.capacity
        self.in_flight = 0

    def submit(self, task, out):
        self.executor.submit(task, out)
        self.in_flight += 1

    def poll(self, timeout):
        done = self.executor.poll(timeout)
        self.in_flight -= len(done)
        return done

    def close(self):  # let abandoned tasks finish (their results are dropped), so the next sweep starts idle
        while self.in_flight:
            self.poll(0.2)


def runs_by_seed(folder: Path) -> dict[int, int]:
    """How many episodes each seed started (from the planners' log)."""
    counts: dict[int, int] = {}
    log = folder / "runs.log"
    for line in log.read_text().splitlines() if log.exists() else []:
        seed = int(line.split()[0])
        counts[seed] = counts.get(seed, 0) + 1
    return counts


def require_ray() -> None:
    """Skip a Ray test when ray is not installed, except under CI=true, where a missing ray is a failure (CI installs
    the dev extra, which includes it)."""
    import importlib.util
    import os

    import pytest

    if importlib.util.find_spec("ray") is not None:
        return
    reason = "ray is not installed (pip install 'simval[ray]'): the Ray backend is untested"
    if os.environ.get("CI") == "true":
        pytest.fail(reason, pytrace=False)
    pytest.skip(reason)


def stable(rows: list[dict]) -> list[dict]:
    """The rows without the columns that describe how and when they ran (``simval.sweep.episode.is_volatile``)."""
    from simval.sweep.episode import is_volatile

    return [{k: v for k, v in r.items() if not is_volatile(k)} for r in rows]
