"""Sweep specs: TOML files (``scenes/sweeps/NAME.toml``) mapped onto ``SweepSpec``, with errors that name the file,
the field and the value. Example::

    name = "smoke"
    seeds = { start = 1, count = 3 }            # or a list: [1, 2, 5]
    modes = ["oracle", "noisy-oracle"]           # perception modes (default ["oracle"])
    planners = ["simval.planner:SamplingPlanner"]  # module:Class or file.py:Class (relative to this file)
    frames = 150                                 # optional frame limit (default: each scenario's duration)
    sensors = false                              # LiDAR + camera; 'full' needs them (default false: fast oracle)
    record = "failed"                            # failed | all | none: which episodes keep a rerun recording
    retries = 1                                  # extra attempts of a task that raises or whose worker dies
    gates = ["success >= 0.95", "collision_rate <= 0.01", { check = "success >= 0.9", family = "street" }]

    [[scenarios]]
    file = "crowd"                               # name in scenes/scenarios/ or a path (relative to this file)
    family = "crowd"                             # report group (default: the scenario's name)

    [[templates]]
    base = "crowd"                               # scenario the parameters modify
    density = [0.5, 1.0, 1.5]                    # x the pedestrian counts of groups spawned in a region
    speed_scale = { start = 0.8, stop = 1.2, num = 3 }  # x every group's speed range (capped at the class's max)
    lighting = ["day", "night"]                  # camera lighting preset (with sensors)
    map = ["campus"]                             # another map for the same agents

A template expands to every combination of its parameters; each combination is a scenario named
``base[density=1.5,speed_scale=0.8]`` in the template's family. Every expanded scenario is parsed (and so checked)
when the spec is read. Tasks are (scenario, seed, mode, planner) in that nesting order.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass
from pathlib import Path

from simval.io.tables import TomlTable, read_toml
from simval.paths import SCENES_DIR
from simval.sweep.aggregate import SweepGate, parse_sweep_gate
from simval.sweep.tasks import RECORD_POLICIES, Task

SWEEPS_DIR = SCENES_DIR / "sweeps"
SCENARIOS_DIR = SCENES_DIR / "scenarios"
SPEC_KEYS = (
    "name",
    "description",
    "seeds",
    "modes",
    "planners",
    "frames",
    "sensors",
    "camera_every",
    "record",
    "retries",
    "gates",
    "scenarios",
    "templates",
)
SCENARIO_KEYS = ("file", "family")
TEMPLATE_KEYS = ("base", "family", "density", "speed_scale", "lighting", "map")
GATE_KEYS = ("check", "family", "mode", "planner", "scenario")
MAX_TASKS = 1_000_000


@dataclass(frozen=True)
class SweepScenario:
    family: str
    name: str
    document: dict  # the scenario TOML document, as the worker parses it
    source: str  # the file it came from


@dataclass(frozen=True)
class SweepSpec:
    name: str
    source: str  # the spec file
    scenarios: tuple[SweepScenario, ...]
    seeds: tuple[int, ...]
    modes: tuple[str, ...] = ("oracle",)
    planners: tuple[str, ...] = ("simval.planner:SamplingPlanner",)
    gates: tuple[SweepGate, ...] = ()
    frames: int | None = None
    sensors: bool = False
    camera_every: int = 10
    record: str = "failed"
    retries: int = 1
    description: str = ""
    text: str = ""  # the spec file's text, kept in the output folder

    def tasks(self) -> list[Task]:
        combos = itertools.product(self.scenarios, self.seeds, self.modes, self.planners)
        return [
            Task(
                index=i,
                family=sc.family,
                scenario_name=sc.name,
                scenario=sc.document,
                seed=seed,
                mode=mode,
                planner=planner,
                frames=self.frames,
                sensors=self.sensors,
                camera_every=self.camera_every,
                record=self.record,
            )
            for i, (sc, seed, mode, planner) in enumerate(combos)
        ]

    @property
    def num_tasks(self) -> int:
        return len(self.scenarios) * len(self.seeds) * len(self.modes) * len(self.planners)

    def record_json(self, tasks: int) -> dict:
        return {"name": self.name, "source": self.source, "tasks": tasks, "spec": self.text}


# ---------------------------------------------------------------------------------------------------------------------
# reading


def _strings(t: TomlTable, key: str, default: tuple[str, ...]) -> tuple[str, ...]:
    value = t.take(key)
    if value is None:
        return default
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise t.error(key, f"expected a non-empty list of strings (got {value!r})")
    if len(set(value)) != len(value):
        raise t.error(key, f"lists a value twice (got {value!r})")
    return tuple(value)


def _seeds(t: TomlTable) -> tuple[int, ...]:
    value = t.take("seeds")
    if value is None:
        raise t.error("seeds", "missing: a list of seeds or { start = S, count = N }")
    if isinstance(value, dict):
        st = TomlTable(t.file, "seeds", value, ("start", "count"))
        start, count = st.integer("start", 0, lo=0), st.integer("count", lo=1, hi=MAX_TASKS)
        st.finish()
        return tuple(range(start, start + count))
    ok = isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    if not ok or min(value) < 0:
        raise t.error("seeds", f"expected a non-empty list of integers >= 0 or {{ start, count }} (got {value!r})")
    if len(set(value)) != len(value):
        raise t.error("seeds", f"lists a seed twice (got {value!r})")
    return tuple(value)


def _scenario_path(t: TomlTable, key: str, name: str, base_dir: Path) -> Path:
    p = Path(name)
    candidates = [base_dir / p, SCENARIOS_DIR / f"{p.name}.toml"] if not p.suffix else [base_dir / p, p]
    for c in candidates:
        if c.is_file():
            return c
    raise t.error(key, f"scenario {name!r} not found (a name in scenes/scenarios/ or a .toml path; got {name!r})")


def _check_scenario(t: TomlTable, key: str, doc: dict, source: str, name: str) -> None:
    from simval.world.scenario import parse_scenario

    try:
        parse_scenario(copy.deepcopy(doc), source=source, name=name)
    except ValueError as exc:
        raise t.error(key, f"gives an invalid scenario: {exc}") from None


def _scenario_entry(t: TomlTable, base_dir: Path) -> SweepScenario:
    file = t.string("file")
    path = _scenario_path(t, "file", file, base_dir)
    doc = read_toml(path, "scenario")
    name = doc.get("name", path.stem) if isinstance(doc.get("name"), str) else path.stem
    family = t.string("family", name)
    t.finish()
    _check_scenario(t, "file", doc, str(path), name)
    return SweepScenario(family, name, doc, str(path))


def _values(t: TomlTable, key: str, kind: type) -> tuple | None:
    """A parameter's values: a list, or ``{ start, stop, num }`` (evenly spaced, both ends included)."""
    value = t.take(key)
    if value is None:
        return None
    if kind is float and isinstance(value, dict):
        r = TomlTable(t.file, f"{t.path}.{key}", value, ("start", "stop", "num"))
        start, stop, num = r.number("start"), r.number("stop"), r.integer("num", lo=1, hi=1000)
        r.finish()
        if num == 1:
            return (start,)
        return tuple(round(start + (stop - start) * i / (num - 1), 10) for i in range(num))
    if not isinstance(value, list) or not value:
        raise t.error(key, f"expected a non-empty list of values (got {value!r})")
    if kind is float:
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in value):
            raise t.error(key, f"expected positive numbers (got {value!r})")
        return tuple(float(v) for v in value)
    if not all(isinstance(v, str) for v in value):
        raise t.error(key, f"expected a list of strings (got {value!r})")
    return tuple(value)


def apply_parameters(doc: dict, params: dict) -> dict:
    """A copy of the scenario document with a template's parameters applied (see the module docstring)."""
    from perception.core.classes import class_from_name
    from simval.world.scenario import DEFAULT_SPEED, MAX_SPEED

    out = copy.deepcopy(doc)
    agents = out.get("agents", [])
    if "density" in params:
        for g in agents:
            if g.get("class") == "pedestrian" and "count" in g and not g.get("positions"):
                g["count"] = int(round(g["count"] * params["density"]))
    if "speed_scale" in params:
        s = params["speed_scale"]
        for g in agents:
            cls = class_from_name(g.get("class", "pedestrian"))
            lo, hi = g.get("speed", DEFAULT_SPEED[cls])
            top = MAX_SPEED[cls]
            g["speed"] = [min(lo * s, top), min(hi * s, top)]
    if "lighting" in params:
        out.setdefault("sensors", {}).setdefault("camera", {})["lighting"] = params["lighting"]
    if "map" in params:
        out["map"] = params["map"]
    return out


def _template_entries(t: TomlTable, base_dir: Path) -> list[SweepScenario]:
    base = t.string("base")
    path = _scenario_path(t, "base", base, base_dir)
    doc = read_toml(path, "scenario")
    base_name = doc.get("name") if isinstance(doc.get("name"), str) else path.stem
    family = t.string("family", base_name)
    axes = {}
    for key, kind in (("density", float), ("speed_scale", float), ("lighting", str), ("map", str)):
        values = _values(t, key, kind)
        if values is not None:
            axes[key] = values
    t.finish()
    if not axes:
        raise t.error("base", f"a template needs at least one parameter: {', '.join(TEMPLATE_KEYS[2:])} (got none)")
    out = []
    for combo in itertools.product(*axes.values()):
        params = dict(zip(axes, combo, strict=True))
        label = ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
        name = f"{base_name}[{label}]"
        d = apply_parameters(doc, params)
        d["name"] = name
        _check_scenario(t, next(iter(params)), d, f"{path} with {label}", name)
        out.append(SweepScenario(family, name, d, str(path)))
    return out


def _planner(t: TomlTable, spec: str, base_dir: Path) -> str:
    from simval.planner.load import planner_class

    where, sep, cls = spec.rpartition(":")
    if sep and (where.endswith(".py") or "/" in where):
        p = Path(where)
        spec = f"{(p if p.is_absolute() else base_dir / p).resolve()}:{cls}"
    try:
        planner_class(spec)
    except ValueError as exc:
        raise t.error("planners", str(exc)) from None
    return spec


def _gates(t: TomlTable) -> tuple[SweepGate, ...]:
    value = t.take("gates")
    if value is None:
        return ()
    if not isinstance(value, list):
        raise t.error("gates", f"expected a list of gates like 'success >= 0.95' (got {value!r})")
    out = []
    for i, item in enumerate(value):
        key = f"gates[{i}]"
        where: tuple[tuple[str, str], ...] = ()
        if isinstance(item, dict):
            g = TomlTable(t.file, key, item, GATE_KEYS)
            text = g.string("check")
            where = tuple((k, g.string(k)) for k in GATE_KEYS[1:] if g.has(k))
            g.finish()
        elif isinstance(item, str):
            text = item
        else:
            raise t.error(key, f"expected a string or {{ check = ..., family = ... }} (got {item!r})")
        try:
            out.append(parse_sweep_gate(text, where))
        except ValueError as exc:
            raise t.error(key, str(exc)) from None
    return tuple(out)


def parse_spec(data: dict, source: str, text: str = "", base_dir: Path | None = None) -> SweepSpec:
    from perception.pipeline import PerceptionMode

    base_dir = Path(source).parent if base_dir is None else base_dir
    t = TomlTable(source, "", data, SPEC_KEYS)
    name = t.string("name", Path(source).stem)
    description = t.string("description", "")
    seeds = _seeds(t)
    modes = _strings(t, "modes", ("oracle",))
    for m in modes:
        try:
            PerceptionMode.parse(m)
        except ValueError as exc:
            raise t.error("modes", f"{exc} (got {m!r})") from None
    sensors = t.boolean("sensors", False)
    if "full" in modes and not sensors:
        raise t.error("modes", "perception mode 'full' needs sensors = true (got sensors = false)")
    planners = tuple(_planner(t, p, base_dir) for p in _strings(t, "planners", ("simval.planner:SamplingPlanner",)))
    frames = t.integer("frames", 0, lo=0)
    camera_every = t.integer("camera_every", 10, lo=0)
    record = t.choice("record", "failed", RECORD_POLICIES)
    retries = t.integer("retries", 1, lo=0, hi=10)
    gates = _gates(t)
    scenarios = [_scenario_entry(s, base_dir) for s in t.subs("scenarios", SCENARIO_KEYS)]
    for tt in t.subs("templates", TEMPLATE_KEYS):
        scenarios += _template_entries(tt, base_dir)
    t.finish()
    if not scenarios:
        raise t.error("scenarios", "a sweep needs [[scenarios]] or [[templates]] (got none)")
    names = [s.name for s in scenarios]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise t.error("scenarios", f"scenario {dup!r} appears twice (give it another file or template values)")
    spec = SweepSpec(
        name=name,
        source=source,
        scenarios=tuple(scenarios),
        seeds=seeds,
        modes=modes,
        planners=planners,
        gates=gates,
        frames=frames or None,
        sensors=sensors,
        camera_every=camera_every,
        record=record,
        retries=retries,
        description=description,
        text=text,
    )
    if spec.num_tasks > MAX_TASKS:
        raise t.error("seeds", f"the spec expands to {spec.num_tasks} tasks, more than {MAX_TASKS}")
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read a sweep spec; a bare name (``nightly``) is looked up in ``scenes/sweeps/``."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = SWEEPS_DIR / f"{p.name}.toml"
    data = read_toml(p, "sweep spec")
    return parse_spec(data, str(p), text=p.read_text(encoding="utf-8"))
