"""Sweep specs: expansion into tasks, shipped specs, and errors that name the file, the field and the value."""

import pytest

from simval.cli import main
from simval.sweep.spec import SWEEPS_DIR, load_spec


def test_a_spec_expands_to_scenario_seed_mode_planner_tasks(make_spec):
    spec = load_spec(make_spec(seeds=(1, 2, 3), modes=("oracle", "noisy-oracle")))
    tasks = spec.tasks()
    assert len(tasks) == spec.num_tasks == 6
    assert [(t.seed, t.mode) for t in tasks[:3]] == [(1, "oracle"), (1, "noisy-oracle"), (2, "oracle")]
    assert len({t.task_id for t in tasks}) == 6
    assert tasks[0].planner.endswith("planners.py:Logged") and tasks[0].planner.startswith("/")  # absolute path
    assert tasks[0].scenario["map"] == "campus" and tasks[0].family == "tiny"
    # the id depends on what the task is, not on where it sits in the sweep
    again = load_spec(make_spec(seeds=(0, 1, 2, 3), modes=("oracle", "noisy-oracle"), name="other"))
    assert {t.task_id for t in tasks} < {t.task_id for t in again.tasks()}


def test_templates_expand_parameter_grids(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text(
        """
seeds = { start = 5, count = 2 }
[[templates]]
base = "crowd"
family = "crowd-density"
density = [0.5, 1.5]
speed_scale = { start = 0.8, stop = 1.2, num = 3 }
lighting = ["night"]
"""
    )
    spec = load_spec(path)
    assert spec.seeds == (5, 6)
    names = [s.name for s in spec.scenarios]
    assert len(names) == 6 and "crowd[density=0.5,speed_scale=0.8,lighting=night]" in names
    by_name = {s.name: s.document for s in spec.scenarios}
    doc = by_name["crowd[density=1.5,speed_scale=1.2,lighting=night]"]
    assert doc["agents"][0]["count"] == 45  # 30 walking x 1.5
    assert doc["agents"][0]["speed"] == pytest.approx([0.96, 1.8])
    assert doc["agents"][2]["count"] == 2  # cyclists keep their count
    assert doc["sensors"]["camera"]["lighting"] == "night"
    assert {s.family for s in spec.scenarios} == {"crowd-density"}


def test_shipped_specs_load_and_nightly_is_a_few_hundred_episodes():
    names = sorted(p.stem for p in SWEEPS_DIR.glob("*.toml"))
    assert {"nightly", "smoke"} <= set(names)
    for name in names:
        spec = load_spec(name)
        assert spec.num_tasks >= 1 and spec.gates, name
    nightly = load_spec("nightly")
    assert 200 <= nightly.num_tasks <= 500
    assert {s.family for s in nightly.scenarios} >= {"crowd", "street", "plaza", "corridor"}


@pytest.mark.parametrize(
    ("extra", "field", "message"),
    [
        ("seeds = [1, 1]", "seeds", "lists a seed twice"),
        ('seeds = "many"', "seeds", "expected a non-empty list of integers"),
        ('modes = ["oracel"]', "modes", "unknown perception mode 'oracel'"),
        ('modes = ["full"]', "modes", "'full' needs sensors = true"),
        ('planners = ["simval.planner:Nope"]', "planners", "has no 'Nope'"),
        ('record = "some"', "record", "'some' is not one of all, failed, none"),
        ('gates = ["success > 0.9"]', "gates[0]", "expected 'NAME >= VALUE'"),
        ('gates = ["nav.min_separation.p42 >= 0.3"]', "gates[0]", "unknown aggregate"),
        ('gates = ["nav.speed.mean >= 0.3"]', "gates[0]", "unknown metric 'nav.speed'"),
        ("retries = -1", "retries", "must be >= 0"),
        ("colour = 3", "colour", "unknown key"),
        ('[[templates]]\nbase = "crowd"\ndensity = [0.0]', "templates[0].density", "expected positive numbers"),
        ('[[templates]]\nbase = "crowd"\ndensity = [900.0]', "templates[0].density", "invalid scenario"),
        ('[[templates]]\nbase = "nowhere"\ndensity = [1.0]', "templates[0].base", "'nowhere' not found"),
        ('[[templates]]\nbase = "crowd"\nmap = ["moon"]', "templates[0].map", "unknown map 'moon'"),
    ],
)
def test_bad_specs_name_the_file_field_and_value(tmp_path, extra, field, message):
    path = tmp_path / "bad.toml"
    seeds = "" if extra.startswith("seeds") else "seeds = [1]\n"
    scenarios = "" if extra.startswith("[[templates]]") else '\n[[scenarios]]\nfile = "default"\n'
    path.write_text(seeds + extra + "\n" + scenarios)
    with pytest.raises(ValueError) as err:
        load_spec(path)
    text = str(err.value)
    assert text.startswith(f"{path}: {field}: "), text
    assert message in text


def test_a_bad_spec_exits_2_with_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('seeds = [1]\nmodes = ["oracel"]\n[[scenarios]]\nfile = "default"\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.toml: modes:" in err and "'oracel'" in err
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
