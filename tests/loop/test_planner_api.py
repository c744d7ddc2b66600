"""The planner plug-in API: an outside planner (a file in tmp_path) drives the closed loop and `simval run`."""

import json
import textwrap

import numpy as np
import pytest

from simval.cli import main
from simval.loop import ClosedLoop, LoopConfig
from simval.planner import Command, Observation, Planner, SamplingPlanner, load_planner
from simval.world import parse_scenario

SCENARIO = {
    "map": "campus",
    "duration": 3.0,
    "robot": {"start": [-16.0, 1.0, 0.0], "goal": [-4.0, 1.0]},
    "agents": [{"class": "pedestrian", "behaviour": "stand", "positions": [[-12.0, 1.2, 0.0]]}],
}

# An outside planner: drives straight at 0.5 m/s and logs what it was given (to a file beside itself).
OUTSIDE = """
import json
from pathlib import Path

from simval.planner import Command


class Straight:
    def __init__(self):
        self.log = Path(__file__).with_suffix(".log")
        self.log.write_text("")

    def reset(self, scenario, seed):
        with self.log.open("a") as f:
            f.write(json.dumps({"reset": scenario.name, "seed": seed}) + "\\n")

    def plan(self, obs):
        row = {
            "t": obs.time,
            "x": obs.robot.x,
            "goal": obs.goal.tolist(),
            "tracks": len(obs.tracks),
            "predicted": len(obs.predictions),
            "modes": list(obs.forecast.trajs.shape),
            "togo": float(obs.cost_to_go(obs.robot.pose[:2])),
        }
        with self.log.open("a") as f:
            f.write(json.dumps(row) + "\\n")
        return Command(v=0.5, omega=0.0)
"""


@pytest.fixture()
def outside_planner(tmp_path):
    path = tmp_path / "straight.py"
    path.write_text(OUTSIDE)
    return path


def test_an_outside_planner_drives_the_loop(outside_planner):
    planner = load_planner(f"{outside_planner}:Straight")
    assert isinstance(planner, Planner)
    sc = parse_scenario(SCENARIO, name="api")
    with ClosedLoop(sc, LoopConfig(sensors=False, frames=20), seed=7, planner=planner) as loop:
        result = loop.run()
    rows = [json.loads(line) for line in outside_planner.with_suffix(".log").read_text().splitlines()]
    assert rows[0] == {"reset": "api", "seed": 7}
    steps = rows[1:]
    assert len(steps) == 20
    assert steps[0]["goal"] == [-4.0, 1.0]
    assert steps[-1]["tracks"] >= 1 and steps[-1]["predicted"] >= 1  # the standing pedestrian, tracked and predicted
    assert steps[-1]["togo"] < steps[0]["togo"]  # the cost-to-go falls as it drives towards the goal
    # it went straight at its command's speed: 0.5 m/s for ~2 s (acceleration limited at the start)
    dx = result.world.robot.x - (-16.0)
    assert 0.6 < dx < 1.0
    assert abs(result.world.robot.y - 1.0) < 0.02
    assert all(r.plan.v == 0.5 and r.plan.feasible for r in result.records)
    assert result.records[0].plan.rollout.shape == (16, 3)  # the command's rollout, for the report


def test_the_sampling_planner_is_a_planner_and_plans_from_an_observation():
    planner = load_planner("simval.planner:SamplingPlanner")
    assert isinstance(planner, SamplingPlanner) and isinstance(planner, Planner)
    sc = parse_scenario(SCENARIO, name="api")
    seen = []

    class Spy(SamplingPlanner):
        def plan(self, observation):
            assert isinstance(observation, Observation)
            p = super().plan(observation)
            seen.append(p)
            return p

    with ClosedLoop(sc, LoopConfig(sensors=False, frames=10), seed=1) as a:
        ra = a.run()
    with ClosedLoop(sc, LoopConfig(sensors=False, frames=10), seed=1, planner=Spy()) as b:
        rb = b.run()
    assert len(seen) == 10
    assert ra.world.state_hash() == rb.world.state_hash()
    np.testing.assert_array_equal([r.plan.omega for r in ra.records], [r.plan.omega for r in rb.records])


def test_simval_run_takes_a_planner_from_a_file(outside_planner, tmp_path):
    scenario = tmp_path / "api.toml"
    scenario.write_text(
        textwrap.dedent(
            """
            map = "campus"
            duration = 2.0
            [robot]
            start = [-16.0, 1.0, 0.0]
            goal = [-4.0, 1.0]
            """
        )
    )
    out = tmp_path / "out"
    argv = ["run", str(scenario), "--no-sensors", "--no-record", "--out", str(out), "--frames", "10"]
    assert main([*argv, "--planner", f"{outside_planner}:Straight"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["planner"] == f"{outside_planner}:Straight"
    assert len(outside_planner.with_suffix(".log").read_text().splitlines()) == 11  # reset + 10 plans


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nocolon", "expected module:Class"),
        ("simval.no_such_module:X", "cannot import module"),
        ("simval.planner:NoSuchPlanner", "has no 'NoSuchPlanner'"),
        ("simval.planner:PlannerConfig", "lacks reset() and plan()"),
        ("missing/file.py:X", "not found"),
    ],
)
def test_bad_planner_names_are_refused_with_the_name(spec, message):
    with pytest.raises(ValueError, match=message) as err:
        load_planner(spec)
    assert spec in str(err.value)


def test_simval_run_refuses_a_bad_planner_with_exit_2(tmp_path, capsys):
    rc = main(["run", "default", "--no-sensors", "--out", str(tmp_path), "--planner", "simval.planner:Nope"])
    assert rc == 2
    assert "has no 'Nope'" in capsys.readouterr().err


def test_a_non_finite_command_is_refused(tmp_path):
    class Bad:
        def reset(self, scenario, seed):
            pass

        def plan(self, obs):
            return Command(float("nan"), 0.0)

    sc = parse_scenario(SCENARIO, name="api")
    with ClosedLoop(sc, LoopConfig(sensors=False, frames=3), planner=Bad()) as loop:
        with pytest.raises(ValueError, match="non-finite command"):
            loop.run()
