"""Tiny sweeps for the tests: a short scenario, a planner file that logs (and misbehaves on request), a spec."""

import textwrap

import pytest

SCENARIO = """
name = "tiny"
map = "campus"
duration = 1.0
[robot]
start = [-16.0, 1.0, 0.0]
goal = [-15.0, 1.0]  # 1 m: reachable within the 1 s duration at 1.2 m/s (check_reachable)
[[agents]]
class = "pedestrian"
behaviour = "stand"
positions = [[-12.0, 1.2, 0.0]]
"""

# Planners of the tests. Each logs "seed mode pid" per episode (reset) beside itself; the misbehaving ones do so on
# seed 2 only: raise once, always raise, or kill their own worker process once (SIGKILL, mid-task).
PLANNERS = """
import os
import signal
from pathlib import Path

from simval.planner import SamplingPlanner

HERE = Path(__file__).parent


class Logged(SamplingPlanner):
    def reset(self, scenario, seed):
        with (HERE / "runs.log").open("a") as f:
            f.write(f"{seed} {os.getpid()}\\n")
        self.seed = seed


def _first_time(name):
    marker = HERE / name
    if marker.exists():
        return False
    marker.write_text("x")
    return True


class RaiseOnce(Logged):
    def reset(self, scenario, seed):
        super().reset(scenario, seed)
        if seed == 2 and _first_time("raised"):
            raise RuntimeError("planner failed on purpose")


class AlwaysRaise(Logged):
    def plan(self, observation):
        if self.seed == 2:
            raise RuntimeError("planner always fails on seed 2")
        return super().plan(observation)


class KillOnce(Logged):
    def plan(self, observation):
        if self.seed == 2 and observation.time > 0.3 and _first_time("killed"):
            os.kill(os.getpid(), signal.SIGKILL)  # the worker dies in the middle of the episode
        return super().plan(observation)
"""


@pytest.fixture()
def make_spec(tmp_path):
    """make_spec(planner="Logged", seeds=(1, 2, 3), extra="") -> path of a spec in tmp_path."""
    (tmp_path / "tiny.toml").write_text(SCENARIO)
    (tmp_path / "planners.py").write_text(PLANNERS)

    def make(planner="Logged", seeds=(1, 2, 3), extra="", modes=("oracle",), name="spec"):
        spec = tmp_path / f"{name}.toml"
        spec.write_text(
            textwrap.dedent(
                f"""
                name = "{name}"
                seeds = {list(seeds)}
                modes = {list(modes)}
                planners = ["planners.py:{planner}"]
                record = "none"
                {extra}
                [[scenarios]]
                file = "tiny.toml"
                """
            )
        )
        return spec

    return make
