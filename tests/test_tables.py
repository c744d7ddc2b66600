"""The typed TOML reader (``simval.io.tables``): values come back typed, and every bad input is a ValueError worded
``FILE: FIELD: problem (got VALUE)``."""

from __future__ import annotations

import math
import re

import pytest

from simval.io.tables import TomlTable, read_toml


def table(data: dict, keys=None, path: str = "") -> TomlTable:
    return TomlTable("f.toml", path, data, keys)


def fails(message: str):
    return pytest.raises(ValueError, match="^" + re.escape(message))


def test_good_values_come_back_typed():
    t = table({"n": 2, "x": 1.5, "i": 3, "s": "a", "b": False, "c": "day", "v": [1, 2.5], "p": [[0, 1], [2, 3, 4]]})
    assert t.number("n") == 2.0 and isinstance(t.number("n"), float)
    assert t.number("x", lo=0.0, hi=2.0) == 1.5
    assert t.integer("i", lo=0, hi=3) == 3
    assert t.string("s") == "a" and t.boolean("b") is False and t.choice("c", None, ("day", "night")) == "day"
    assert t.vector("v", 2) == (1.0, 2.5)
    assert t.vectors("p", (2, 3)) == ((0.0, 1.0), (2.0, 3.0, 4.0))
    t.finish()


def test_defaults_fill_absent_keys():
    t = table({})
    assert t.number("x", 4) == 4.0 and t.integer("i", 7) == 7 and t.string("s", "d") == "d"
    assert t.boolean("b", True) is True and t.choice("c", "day", ("day",)) == "day"
    assert t.vector("v", 3, (0, 0, 1)) == (0.0, 0.0, 1.0) and t.vectors("p", (2,)) == ()
    assert t.sub("a") is None and t.subs("a") == [] and t.section("a").table == {}
    t.finish()


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda t: t.number("x"), "f.toml: x: missing (a number is required)"),
        (lambda t: t.integer("x"), "f.toml: x: missing (an integer is required)"),
        (lambda t: t.string("x"), "f.toml: x: missing (a string is required)"),
        (lambda t: t.boolean("x"), "f.toml: x: missing (true or false is required)"),
        (lambda t: t.choice("x", None, ("b", "a")), "f.toml: x: missing (one of a, b is required)"),
        (lambda t: t.vector("x", 2), "f.toml: x: missing (a list of 2 numbers is required)"),
    ],
)
def test_missing_required_fields(call, message):
    with fails(message):
        call(table({}))


@pytest.mark.parametrize(
    ("data", "call", "message"),
    [
        ({"x": "far"}, lambda t: t.number("x"), "f.toml: x: expected a finite number, got 'far'"),
        ({"x": True}, lambda t: t.number("x"), "f.toml: x: expected a finite number, got True"),
        ({"x": 2.5}, lambda t: t.integer("x"), "f.toml: x: expected an integer, got 2.5"),
        ({"x": True}, lambda t: t.integer("x"), "f.toml: x: expected an integer, got True"),
        ({"x": 3}, lambda t: t.string("x"), "f.toml: x: expected a string, got 3"),
        ({"x": "yes"}, lambda t: t.boolean("x", True), "f.toml: x: expected true or false, got 'yes'"),
        ({"x": "dusk"}, lambda t: t.choice("x", "day", ("night", "day")), "f.toml: x: 'dusk' is not one of day, night"),
        ({"x": 1}, lambda t: t.choice("x", "day", ("day",)), "f.toml: x: 1 is not one of day"),
    ],
)
def test_bad_types(data, call, message):
    with fails(message):
        call(table(data))


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, 10**400])
def test_non_finite_numbers(value):
    with fails("f.toml: x: expected a finite number, got"):
        table({"x": value}).number("x")
    with fails("f.toml: v: expected 2 finite numbers, got"):
        table({"v": [0.0, value]}).vector("v", 2)


@pytest.mark.parametrize(
    ("value", "kw", "message"),
    [
        (-1.0, {"lo": 0.0}, "f.toml: x: must be >= 0.0, got -1.0"),
        (0.0, {"lo": 0.0, "lo_open": True}, "f.toml: x: must be > 0.0, got 0.0"),
        (5.0, {"hi": 4.0}, "f.toml: x: must be <= 4.0, got 5.0"),
    ],
)
def test_number_ranges(value, kw, message):
    with fails(message):
        table({"x": value}).number("x", **kw)
    assert table({"x": 0.0}).number("x", lo=0.0) == 0.0  # a closed bound holds its end


def test_integer_ranges():
    with fails("f.toml: n: must be >= 1, got 0"):
        table({"n": 0}).integer("n", lo=1)
    with fails("f.toml: n: must be <= 8, got 9"):
        table({"n": 9}).integer("n", hi=8)


def test_unknown_keys_at_construction_and_at_finish():
    with fails("f.toml: speed_limit: unknown key (value 4); known keys: seed, map"):
        table({"seed": 1, "speed_limit": 4}, keys=("seed", "map"))
    t = table({"seed": 1, "sede": 2})
    t.integer("seed")
    with fails("f.toml: sede: unknown key (value 2); known keys: seed"):
        t.finish()
    t = table({"seed": 1, "raw": {"a": 1}})
    assert t.take("raw") == {"a": 1} and t.has("seed") and not t.has("nope")
    t.integer("seed")
    t.finish()  # a taken key counts as read


def test_nested_tables_name_their_path():
    doc = {"robot": {"start": [0, 0]}, "agents": [{"count": 1}, {"count": -2}], "sensors": {"lidar": 3}}
    t = table(doc)
    with fails("f.toml: robot.start: expected 3 finite numbers, got [0, 0]"):
        t.sub("robot", ("start",)).vector("start", 3)
    a0, a1 = t.subs("agents")
    assert a0.integer("count", lo=0) == 1
    with fails("f.toml: agents[1].count: must be >= 0, got -2"):
        a1.integer("count", lo=0)
    with fails("f.toml: sensors.lidar: expected a table, got 3"):
        t.section("sensors").section("lidar")
    with fails("f.toml: agents[0].colour: unknown key (value 'red')"):
        table({"agents": [{"colour": "red"}]}).subs("agents", ("count",))
    with fails("f.toml: agents: expected an array of tables ([[agents]]), got 5"):
        table({"agents": 5}).subs("agents")
    with fails("f.toml: <top level>: expected a table, got [1]"):
        table([1])
    inner = TomlTable("f.toml", "sensors", {"camera": {"x": 1}}).section("camera")
    with fails("f.toml: sensors.camera.x: unknown key"):
        inner.finish()


def test_vectors():
    t = table({"v": [1, 2, 3], "w": "ab", "p": [[0, 1], [2]], "q": [1], "r": 7})
    with fails("f.toml: v: expected 2 finite numbers, got [1, 2, 3]"):
        t.vector("v", 2)
    with fails("f.toml: w: expected 2 finite numbers, got 'ab'"):
        t.vector("w", 2)
    with fails("f.toml: p[1]: expected 2 finite numbers, got [2]"):
        t.vectors("p", (2, 3))
    with fails("f.toml: q[0]: expected 2 finite numbers, got [1]"):
        t.vectors("q", (2,))
    with fails("f.toml: r: expected a list of points, got 7"):
        t.vectors("r", (2,))
    assert t.vector("routes[0]", 2, value=[3, 4]) == (3.0, 4.0)


def test_build_rewords_a_constructor_error():
    def make(x):
        if x < 0:
            raise ValueError(f"Config.x must be >= 0, got {x}")
        return x

    t = table({}, path="sensors.lidar")
    assert t.build("x", make, 1) == 1
    with fails("f.toml: sensors.lidar.x: Config.x must be >= 0, got -1"):
        t.build("x", make, -1)


def test_read_toml_names_the_file(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('a = 1\n[b]\nc = "d"\n')
    assert read_toml(good, "spec") == {"a": 1, "b": {"c": "d"}}
    bad = tmp_path / "bad.toml"
    bad.write_text("a = \n")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(bad))}: not valid TOML"):
        read_toml(bad, "spec")
    with pytest.raises(FileNotFoundError, match=r"spec file .*nowhere\.toml not found"):
        read_toml(tmp_path / "nowhere.toml", "spec")
    with pytest.raises(ValueError, match=r"is a directory, not a spec file"):
        read_toml(tmp_path, "spec")
