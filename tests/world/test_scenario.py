"""Scenario files: the shipped ones load, and bad ones fail with an error naming the file, the field and the value."""

from __future__ import annotations

import math

import pytest

from perception.core.classes import ObjectClass
from simval.paths import SCENARIOS_DIR
from simval.world import Behaviour, load_scenario

GOOD = """
map = "campus"
duration = 12.0
seed = 3

[robot]
start = [0.0, 0.0, 0.5]
goal = [5.0, 1.0]

[[agents]]
class = "pedestrian"
behaviour = "walk"
count = 4
spawn = { center = [0.0, 5.0], size = [10.0, 4.0] }

[[agents]]
class = "car"
behaviour = "parked"
positions = [[-12.0, -21.5, 0.0], [3.0, -21.5]]
"""


def write(tmp_path, text: str):
    path = tmp_path / "case.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml")))
def test_shipped_scenarios_load(name):
    s = load_scenario(name)
    assert s.map_path.is_file()
    assert s.num_agents > 0
    assert s.num_frames == round(s.duration * s.sensor_rate)


def test_default_scenario_matches_its_description():
    s = load_scenario(SCENARIOS_DIR / "default.toml")
    assert s.map == "campus"
    assert 20 <= s.num_agents <= 30
    assert 30.0 <= s.duration <= 60.0
    assert s.sensor_rate == 10.0
    assert {g.cls for g in s.agents} == set(ObjectClass)


def test_good_file_maps_onto_the_dataclasses(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert (s.duration, s.seed, s.robot.start, s.robot.goal) == (12.0, 3, (0.0, 0.0, 0.5), (5.0, 1.0))
    walk, parked = s.agents
    assert walk.behaviour is Behaviour.WALK and walk.count == 4 and walk.goal == walk.spawn  # goal defaults to spawn
    assert parked.count == 2 and parked.positions[0] == (-12.0, -21.5, 0.0) and math.isnan(parked.positions[1][2])


@pytest.mark.parametrize(
    ("old", "new", "field", "value"),
    [
        ("seed = 3", "seed = 3\nspeed_limit = 4", "speed_limit", "4"),  # unknown key
        ("duration = 12.0", 'duration = "long"', "duration", "'long'"),  # wrong type
        ("duration = 12.0", "duration = -1.0", "duration", "-1.0"),  # impossible value
        ('map = "campus"', 'map = "moon"', "map", "'moon'"),
        ("seed = 3", "seed = 3\nphysics_dt = 0.03", "physics_dt", "0.03"),  # frame period not a multiple
        ("count = 4", "count = -2", "agents[0].count", "-2"),
        ("count = 4", "count = 4.5", "agents[0].count", "4.5"),
        ('class = "pedestrian"', 'class = "horse"', "agents[0].class", "'horse'"),
        ('behaviour = "walk"', 'behaviour = "path"', "agents[0].behaviour", "'path'"),  # not for pedestrians
        ("count = 4", "count = 4\nspeed = [2.0, 1.0]", "agents[0].speed", "[2.0, 1.0]"),
        ("count = 4", "count = 4\nspeed = [1.0, 9.0]", "agents[0].speed", "[1.0, 9.0]"),
        ("size = [10.0, 4.0]", "size = [10.0, 0.0]", "agents[0].spawn.size", "[10.0, 0.0]"),
        ("center = [0.0, 5.0]", "centre = [0.0, 5.0]", "agents[0].spawn.centre", "[0.0, 5.0]"),
        ("goal = [5.0, 1.0]", "goal = [5.0]", "robot.goal", "[5.0]"),
        (
            "positions = [[-12.0, -21.5, 0.0], [3.0, -21.5]]",
            "positions = [[-12.0, -21.5, 0.0], [3.0]]",
            "agents[1].positions[1]",
            "[3.0]",
        ),
    ],
)
def test_bad_values_name_file_field_and_value(tmp_path, old, new, field, value):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ValueError) as err:
        load_scenario(path)
    message = str(err.value)
    assert str(path) in message and field in message and value in message, message


def test_group_level_errors(tmp_path):
    cases = {
        'class = "cyclist"\nbehaviour = "path"\ncount = 2\npath = [[0.0, 0.0]]': "agents[2].path",
        'class = "pedestrian"\nbehaviour = "stand"\ncount = 3': "agents[2].spawn",
        'class = "car"\nbehaviour = "parked"\ncount = 3\npositions = [[0.0, 0.0]]': "agents[2].count",
        'class = "pedestrian"\nbehaviour = "stand"\npositions = [[0.0, 0.0]]\ngroup_size = 2': "agents[2].group_size",
    }
    for table, field in cases.items():
        path = write(tmp_path, GOOD + "\n[[agents]]\n" + table + "\n")
        with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")) as err:
            load_scenario(path)
        assert str(path) in str(err.value)


def test_not_toml_and_missing_file(tmp_path):
    path = write(tmp_path, "map = campus\n")
    with pytest.raises(ValueError, match="not valid TOML") as err:
        load_scenario(path)
    assert str(path) in str(err.value)
    with pytest.raises(FileNotFoundError, match="nowhere.toml"):
        load_scenario(tmp_path / "nowhere.toml")


def test_binary_non_utf8_and_directory_scenarios_are_named(tmp_path):
    cases = {
        "bin.toml": (bytes(range(256)), "a binary file"),
        "latin.toml": ('map = "caf\xe9"\n'.encode("latin-1"), r"not UTF-8 text \(byte 0xe9 at offset 10\)"),
    }
    for name, (data, msg) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ValueError, match=msg) as err:
            load_scenario(tmp_path / name)
        assert str(tmp_path / name) in str(err.value)
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ValueError, match=r"dir\.toml: is a directory, not a scenario file"):
        load_scenario(tmp_path / "dir.toml")


def test_run_refuses_bad_output_folders_before_the_run(tmp_path, capsys):
    from simval.cli import main

    (tmp_path / "afile").write_text("x")
    assert main(["run", "--no-sensors", "--frames", "2", "--out", str(tmp_path / "afile")]) == 2
    assert "afile: is a file, not a folder" in capsys.readouterr().err
    # a folder that cannot be created even by root (sysfs refuses new entries): the run is refused before it starts
    assert main(["run", "--no-sensors", "--frames", "2", "--out", "/sys/simval-cannot-write/o"]) == 2
    assert "cannot write there" in capsys.readouterr().err
