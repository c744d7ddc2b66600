"""What ``simval run`` writes: never over an earlier run (a new timestamped folder per run, ``runs/latest`` to the
newest, an explicit non-empty ``--out`` refused unless ``--overwrite``), and a report whose ``nav.min_separation``
is the footprint clearance, explained where it is negative without a collision."""

import json
import os
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from simval.cli import main
from simval.commands.run_outputs import latest_run, new_run_dir, point_latest, run_folder_name
from simval.report.clearance import signed_clearance, signed_clearance_reference
from simval.world import WheelchairConfig

SCENARIO = """map = "campus"
duration = 2.0
name = "two people"
[robot]
start = [-16.0, 1.0, 0.0]
goal = [-12.0, 1.0]
[[agents]]
class = "pedestrian"
behaviour = "stand"
positions = [[-10.0, 1.2, 0.0], [-11.0, -2.0, 0.0]]
"""
FAST = ["--no-sensors", "--no-record"]


@pytest.fixture
def scenario(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # runs/ is relative to the working directory
    p = tmp_path / "two.toml"
    p.write_text(SCENARIO)
    return str(p)


def _frames(folder: Path) -> int:
    return json.loads((folder / "report.json").read_text())["scenario"]["frames"]


def test_folder_names_are_safe_and_never_reused(tmp_path):
    assert run_folder_name("two people/../x", when=0.0).startswith("two_people_.._x-19")
    runs = tmp_path / "runs"
    a = new_run_dir("s", runs, when=1e9)
    b = new_run_dir("s", runs, when=1e9)  # the same second
    c = new_run_dir("s", runs, when=1e9)
    assert a.name == run_folder_name("s", 1e9) and b.name == a.name + "-2" and c.name == a.name + "-3"
    assert all(p.is_dir() for p in (a, b, c))


def test_latest_is_a_link_or_else_a_text_file(tmp_path, monkeypatch):
    runs = tmp_path / "runs"
    a, b = new_run_dir("s", runs, when=1e9), new_run_dir("s", runs, when=2e9)
    latest = point_latest(a, runs)
    assert latest.is_symlink() and os.readlink(latest) == a.name  # relative: the runs folder may move
    point_latest(b, runs)
    assert latest_run(runs) == b and latest.resolve() == b.resolve()

    def refuse(*args, **kwargs):
        raise OSError("symbolic links not supported")

    monkeypatch.setattr(Path, "symlink_to", refuse)
    point_latest(a, runs)
    assert not latest.is_symlink() and latest.read_text() == a.name + "\n" and latest_run(runs) == a
    assert sorted(p.name for p in runs.iterdir()) == sorted([a.name, b.name, "latest"])  # no temporary left


def test_an_old_latest_folder_is_kept_under_another_name(tmp_path, capsys):
    runs = tmp_path / "runs"
    (runs / "latest").mkdir(parents=True)
    (runs / "latest" / "report.json").write_text("{}")
    a = new_run_dir("s", runs)
    point_latest(a, runs)
    kept = [p for p in runs.iterdir() if p.name.startswith("latest-before-")]
    assert len(kept) == 1 and (kept[0] / "report.json").read_text() == "{}"
    assert latest_run(runs) == a and str(kept[0]) in capsys.readouterr().out


def test_each_run_writes_a_new_folder_and_latest_follows(scenario, capsys):
    assert main(["run", scenario, "--frames", "2", *FAST]) == 0
    assert main(["run", scenario, "--frames", "3", *FAST]) == 0
    folders = sorted(p for p in Path("runs").iterdir() if p.name != "latest")
    assert len(folders) == 2 and all(p.name.startswith("two_people-") for p in folders)
    assert sorted(_frames(p) for p in folders) == [2, 3]  # the first run's report is still there
    newest = latest_run(Path("runs"))
    assert _frames(newest) == 3 and (Path("runs/latest/report.json")).is_file()
    assert f"runs/latest points to {newest}" in capsys.readouterr().out


def test_a_refused_run_leaves_no_folder(scenario):
    assert main(["run", scenario, "--frames", "2", *FAST, "--fail-under", "det.nothing=1"]) == 2
    assert not any(p.name.startswith("two_people-") for p in Path("runs").iterdir())


def test_an_explicit_out_that_is_not_empty_needs_overwrite(scenario, capsys):
    out = Path("mine")
    assert main(["run", scenario, "--frames", "2", "--no-sensors", "--out", str(out)]) == 0
    assert (out / "recording.rrd").is_file()
    (out / "notes.txt").write_text("mine")
    before = (out / "report.json").read_text()
    capsys.readouterr()
    assert main(["run", scenario, "--frames", "3", *FAST, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--out mine: not empty" in err and "--overwrite" in err
    assert (out / "report.json").read_text() == before  # untouched
    assert main(["run", scenario, "--frames", "3", *FAST, "--out", str(out), "--overwrite"]) == 0
    assert _frames(out) == 3 and (out / "notes.txt").read_text() == "mine"
    assert not (out / "recording.rrd").exists()  # the earlier run's recording does not sit beside the new report
    assert not Path("runs").exists()  # an explicit --out writes nothing under runs/


# ---------------------------------------------------------------------------------------------- report: min_separation
def test_signed_clearance_matches_brute_force_on_random_rectangles():
    rng = np.random.default_rng(0)
    for _ in range(12):
        a = np.r_[rng.uniform(-1, 1, 2), rng.uniform(0.1, 1.0, 2), rng.uniform(-np.pi, np.pi)]
        b = np.r_[rng.uniform(-2, 2, 2), rng.uniform(0.1, 1.0, 2), rng.uniform(-np.pi, np.pi)]
        ref = signed_clearance_reference(a, b, samples=100, directions=90)
        assert float(signed_clearance(a, b)) == pytest.approx(ref, abs=0.02)


def test_signed_clearance_of_known_pairs():
    unit = np.array([0.0, 0.0, 0.5, 0.5, 0.0])
    assert signed_clearance(unit, unit + [1.5, 0, 0, 0, 0]) == pytest.approx(0.5)  # side by side, 0.5 m apart
    assert signed_clearance(unit, unit + [1.5, 1.5, 0, 0, 0]) == pytest.approx(0.5 * np.sqrt(2))  # corner to corner
    assert signed_clearance(unit, unit + [0.9, 0, 0, 0, 0]) == pytest.approx(-0.1)  # overlapping by 0.1 m
    cross = np.array([0.0, 0.0, 2.0, 0.1, np.pi / 2])  # through the square, no corner inside it
    assert signed_clearance(unit, cross) == pytest.approx(-0.6)  # shortest way out: sideways by 0.5 + 0.1
    rects = np.stack([unit + [d, 0, 0, 0, 0] for d in (1.5, 0.9, np.nan)])
    got = signed_clearance(unit[None], rects)
    np.testing.assert_allclose(got[:2], [0.5, -0.1])
    assert np.isnan(got[2])


def test_min_separation_is_the_footprint_clearance_not_the_discs():
    from simval.loop import ClosedLoop, LoopConfig
    from simval.report import score_run
    from simval.world.scenario import parse_scenario

    sc = parse_scenario(tomllib.loads(SCENARIO), name="two")
    with ClosedLoop(sc, LoopConfig(sensors=False, frames=30)) as loop:
        result = loop.run()
    nav = score_run(result).navigation
    world = result.world
    robot = world.robot_history
    wc = world.wheelchair
    ref = min(
        signed_clearance_reference(
            [x, y, wc.length / 2, wc.width / 2, yaw],
            [*world.history[a.track_id][k, 1:3], a.size[0] / 2, a.size[1] / 2, world.history[a.track_id][k, 3]],
            samples=50,
        )
        for k, (_, x, y, yaw) in enumerate(robot)
        for a in world.agents
    )
    assert nav["min_separation"] == pytest.approx(ref, abs=0.02)
    planner = result.config.planner
    discs = min(
        np.hypot(*(world.history[a.track_id][:, 1:3] - robot[:, 1:3]).T).min()
        - planner.robot_radius
        - 0.5 * np.sqrt(a.size[0] * a.size[1])
        for a in world.agents
    )
    assert abs(nav["min_separation"] - discs) > 0.05  # a different quantity from the disc approximation


def _fake_run(min_separation: float, collisions: int):
    from simval.report.scores import RunScores

    world = SimpleNamespace(wheelchair=WheelchairConfig(), seed=0, time=1.0)
    result = SimpleNamespace(
        scenario=SimpleNamespace(name="s", map="campus"),
        world=world,
        records=[],
        wall_s=1.0,
        notes=["perception mode: oracle"],
        config=SimpleNamespace(perception=SimpleNamespace(mode=SimpleNamespace(value="oracle"))),
    )
    return result, RunScores(navigation={"min_separation": min_separation, "collisions": collisions})


@pytest.mark.parametrize(
    ("sep", "collisions", "explained"), [(-0.05, 0, True), (-0.05, 1, False), (0.3, 0, False), (np.inf, 0, False)]
)
def test_report_explains_a_negative_separation_without_a_collision(tmp_path, sep, collisions, explained):
    from simval.report.write import write_markdown

    result, scores = _fake_run(sep, collisions)
    md = write_markdown(tmp_path / "report.md", result, scores, []).read_text()
    assert "min_separation: clearance between the robot's footprint (1.1 x 0.65 m)" in md  # always defined
    assert ("with no collision: an agent's box overlapped" in md) == explained
    if explained:
        assert "by 0.050 m" in md
