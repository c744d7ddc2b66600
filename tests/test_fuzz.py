"""Property-based fuzzing of the parsers and readers: whatever the input, the only exceptions are the project's clear
errors (``ValueError`` / ``FileNotFoundError``) and their message names the file (or the source / field) at fault.

Every property is bounded (``max_examples``) and derandomized, so CI runs the same examples every time.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perception.core.files import load_torch_file
from perception.core.types import CameraCalib, Frame, Truth
from perception.data import kitti_format as kf
from perception.data.native import NativeSequence
from perception.detection.checkpoint import read_weights
from perception.prediction.predictor import load_model
from simval.datasets.suites import SUITES_DIR, load_suite, parse_suite
from simval.io.native import write_sequence
from simval.paths import SCENES_DIR
from simval.sensors.config import rig_config_from_table
from simval.sweep.spec import SWEEPS_DIR, load_spec, parse_spec
from simval.world.scenario import load_scenario, parse_scenario

REPO = Path(__file__).resolve().parents[1]
SIM_WEIGHTS = REPO / "weights" / "rtmct" / "sim.pt"
CLEAR_ERRORS = (ValueError, FileNotFoundError)

FUZZ = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
FEW = settings(FUZZ, max_examples=15)


def expect_clear(fn, *names: str):
    """Run ``fn``; it may succeed, or raise ValueError / FileNotFoundError whose message contains one of ``names``.
    Any other exception propagates and fails the property."""
    try:
        return fn()
    except CLEAR_ERRORS as exc:
        msg = str(exc)
        assert any(n in msg for n in names), f"{type(exc).__name__} does not name any of {names}: {msg}"
        return None


# ---------------------------------------------------------------------------------------------------------------------
# value strategies and mutation of documents

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.integers(),  # arbitrary precision: TOML / JSON allow integers beyond float range
    st.sampled_from([0, -1, 1, 2**63, -(2**63) - 1, 10**400]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 1e308, float("nan"), float("inf"), float("-inf")]),
    st.text(max_size=8),
    st.sampled_from(["", "campus", "pedestrian", "car", "cyclist", "walk", "path", "day", "rs16", "x" * 300]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.text(min_size=1, max_size=6), inner, max_size=3),
    ),
    max_leaves=8,
)


def _paths(doc, prefix=()):
    """Every (path) into a nested dict / list document, containers included."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, prefix + (i,))
    return out


@st.composite
def mutated(draw, doc):
    """``doc`` (a parsed TOML / JSON document) with one to three mutations: a value replaced by a random one, a key or
    item deleted, an unknown key added, a list shortened or lengthened."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        path = draw(st.sampled_from(paths))
        parent = doc
        for p in path[:-1]:
            parent = parent[p]
        node = parent[path[-1]] if path else doc
        op = draw(st.sampled_from(["replace", "replace", "delete", "add", "grow"]))
        if op == "replace" and path:
            parent[path[-1]] = draw(values)
        elif op == "delete" and path:
            del parent[path[-1]]
        elif op == "add" and isinstance(node, dict):
            node[draw(st.sampled_from(["extra", "Map", "count ", "seed"]) | st.text(min_size=1, max_size=5))] = draw(
                values
            )
        elif op == "grow" and isinstance(node, list):
            node.append(draw(values) if not node or draw(st.booleans()) else copy.deepcopy(node[0]))
        elif isinstance(node, list) and node:
            node.pop()
    return doc


def toml_text(doc: dict) -> str:
    """A TOML document (top-level ``key = value`` lines, inline tables and arrays) for a dict of TOML values."""

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + "}"
        raise TypeError(type(v))

    return "".join(f"{json.dumps(k)} = {value(v)}\n" for k, v in doc.items())


@st.composite
def text_mutation(draw, text: str) -> bytes:
    """Bytes of ``text`` truncated, with a line dropped / duplicated, or a few bytes overwritten."""
    raw = text.encode()
    op = draw(st.sampled_from(["truncate", "drop_line", "dup_line", "overwrite", "insert"]))
    if op == "truncate":
        return raw[: draw(st.integers(0, len(raw)))]
    lines = raw.splitlines(keepends=True)
    if op in ("drop_line", "dup_line") and lines:
        i = draw(st.integers(0, len(lines) - 1))
        lines[i : i + 1] = [] if op == "drop_line" else [lines[i], lines[i]]
        return b"".join(lines)
    pos = draw(st.integers(0, max(len(raw) - 1, 0)))
    chunk = draw(st.binary(min_size=1, max_size=4) | st.sampled_from([b"=", b"[", b"]", b'"', b"\n", b"#", b"0"]))
    return raw[:pos] + chunk + raw[pos + (len(chunk) if op == "overwrite" else 0) :]


def _write_tmp(data: bytes, suffix: str) -> Path:
    f = tempfile.NamedTemporaryFile(suffix=suffix, delete=False)
    f.write(data)
    f.close()
    return Path(f.name)


# ---------------------------------------------------------------------------------------------------------------------
# 1. scenarios

SCENARIO_FILES = sorted((SCENES_DIR / "scenarios").glob("*.toml"))
SCENARIO_DOCS = [tomllib.loads(p.read_text()) for p in SCENARIO_FILES]
SENSORS_TABLE = {
    "seed": 0,
    "noise": True,
    "visibility": True,
    "lidar": {
        "model": "rs16",
        "rate_hz": 10.0,
        "azimuth_step_deg": 0.2,
        "min_range": 0.4,
        "max_range": 150.0,
        "slices": 10,
        "deskew": False,
        "range_sigma": 0.02,
        "angle_sigma_deg": 0.01,
        "drop_rate": 0.0,
        "weak_signal": 0.01,
    },
    "camera": {
        "enabled": True,
        "lighting": "day",
        "exposure": 1.0,
        "read_sigma": 0.0,
        "calibration_rotation_deg": [0.0, 0.0, 0.0],
        "calibration_translation_m": [0.0, 0.0, 0.0],
    },
}


def test_scenario_files_parse():
    for p in SCENARIO_FILES:
        load_scenario(p)
    rig_config_from_table(SENSORS_TABLE, "x.toml")


@FUZZ
@given(st.sampled_from(range(len(SCENARIO_DOCS))).flatmap(lambda i: mutated({**SCENARIO_DOCS[i]})))
def test_parse_scenario_mutated(doc):
    expect_clear(lambda: parse_scenario(doc, source="fuzz.toml"), "fuzz.toml")


@FUZZ
@given(mutated({**SCENARIO_DOCS[0], "sensors": SENSORS_TABLE}))
def test_parse_scenario_with_sensors_mutated(doc):
    expect_clear(lambda: parse_scenario(doc, source="fuzz.toml"), "fuzz.toml")


@FUZZ
@given(values)
def test_parse_scenario_random_values(doc):
    expect_clear(lambda: parse_scenario(doc, source="fuzz.toml"), "fuzz.toml")


@FUZZ
@given(mutated(SENSORS_TABLE))
def test_sensor_config_mutated(table):
    expect_clear(lambda: rig_config_from_table(table, "fuzz.toml"), "fuzz.toml")


def _load_scenario_bytes(data: bytes):
    path = _write_tmp(data, ".toml")
    try:
        expect_clear(lambda: load_scenario(path), str(path))
    finally:
        path.unlink()


@FUZZ
@given(st.sampled_from(range(len(SCENARIO_DOCS))).flatmap(lambda i: mutated({**SCENARIO_DOCS[i]})))
def test_load_scenario_mutated_documents(doc):
    _load_scenario_bytes(toml_text(doc).encode())


@FUZZ
@given(
    st.one_of(
        st.binary(max_size=200),
        st.text(max_size=200).map(str.encode),
        st.sampled_from([p.read_text() for p in SCENARIO_FILES]).flatmap(text_mutation),
    )
)
def test_load_scenario_random_bytes(data):
    _load_scenario_bytes(data)


def test_load_scenario_missing_and_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_scenario(tmp_path / "nope.toml")
    (tmp_path / "d.toml").mkdir()
    with pytest.raises(ValueError, match="d.toml"):
        load_scenario(tmp_path / "d.toml")


# ---------------------------------------------------------------------------------------------------------------------
# 2. suites

SUITE_FILES = [SUITES_DIR / "smoke.toml", SUITES_DIR / "street.toml", SUITES_DIR / "miscalibrated.toml"]
SUITE_DOCS = [tomllib.loads(p.read_text()) for p in SUITE_FILES]


@FUZZ
@given(st.sampled_from(range(len(SUITE_DOCS))).flatmap(lambda i: mutated(SUITE_DOCS[i])))
def test_parse_suite_mutated(doc):
    # errors of the drawn scenario name the suite (``suite fuzz sequence 0: ...``), the others the file
    expect_clear(lambda: parse_suite(doc, source="fuzz.toml", name="fuzz"), "fuzz.toml", "suite fuzz")


@FEW
@given(values)
def test_parse_suite_random_values(doc):
    expect_clear(lambda: parse_suite(doc, source="fuzz.toml", name="fuzz"), "fuzz.toml", "suite fuzz")


@FEW
@given(
    st.one_of(
        st.binary(max_size=200),
        st.sampled_from([p.read_text() for p in SUITE_FILES]).flatmap(text_mutation),
        st.sampled_from(range(len(SUITE_DOCS)))
        .flatmap(lambda i: mutated(SUITE_DOCS[i]))
        .map(lambda d: toml_text(d).encode()),
    )
)
def test_load_suite_bytes(data):
    path = _write_tmp(data, ".toml")
    try:
        expect_clear(lambda: load_suite(path), str(path), f"suite {path.stem}")
    finally:
        path.unlink()


def test_load_suite_unknown_name():
    with pytest.raises(ValueError, match="unknown suite"):
        load_suite("no_such_suite")


# ---------------------------------------------------------------------------------------------------------------------
# 3. KITTI text files

OBJECT_LINE = "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59"
TRACKING_LINE = "0 2 Pedestrian 0 1 -2.52 1106.14 166.57 1204.05 323.68 1.71 0.40 0.84 2.67 1.62 4.68 -2.01"
DETECTION_LINE = "0,2,298.3,165.1,458.2,281.0,8.3,1.67,1.58,3.61,-7.41,1.73,17.79,-1.46,-1.09"
CALIB_TEXT = (
    "P0: " + " ".join(["7.0e+02", "0", "6.0e+02", "0", "0", "7.0e+02", "1.7e+02", "0", "0", "0", "1", "0"]) + "\n"
    "P2: "
    + " ".join(["7.0e+02", "0", "6.0e+02", "4.5e+01", "0", "7.0e+02", "1.7e+02", "0.2", "0", "0", "1", "0.003"])
    + "\nR0_rect: 0.9999 0.0098 -0.0074 -0.0098 0.9999 -0.0043 0.0074 0.0042 0.9999\n"
    "Tr_velo_to_cam: 0.0075 -0.9999 -0.0006 -0.004 0.0148 0.0007 -0.9999 -0.076 0.9998 0.0075 0.0148 -0.27\n"
    "Tr_imu_to_velo: 1 0 0 -0.8 0 1 0 0.3 0 0 1 -0.8\n"
)
TOKENS = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e400", "1e30", "-1e30", "0", "-1", "1_0", "DontCare", "car", "Tram", "x"]),
    st.text(alphabet=st.characters(blacklist_categories=["Cs"]), min_size=1, max_size=6),
    st.floats(allow_nan=False).map(repr),
    st.integers().map(str),
)


@st.composite
def mutated_lines(draw, line: str, sep: str = " ", max_lines: int = 4) -> bytes:
    out = []
    for _ in range(draw(st.integers(1, max_lines))):
        fields = line.split(sep)
        for _ in range(draw(st.integers(0, 3))):
            op = draw(st.sampled_from(["set", "set", "drop", "insert"]))
            i = draw(st.integers(0, len(fields) - 1)) if fields else 0
            if op == "set" and fields:
                fields[i] = draw(TOKENS)
            elif op == "drop" and fields:
                del fields[i]
            else:
                fields.insert(i, draw(TOKENS))
        out.append(sep.join(fields))
    raw = "\n".join(out).encode()
    if draw(st.integers(0, 9)) == 0:
        raw = raw[: draw(st.integers(0, len(raw)))] + draw(st.binary(max_size=4))
    return raw


def _read_kitti(fn, data: bytes, suffix=".txt"):
    path = _write_tmp(data, suffix)
    try:
        expect_clear(lambda: fn(path), str(path))
    finally:
        path.unlink()


@FUZZ
@given(st.one_of(mutated_lines(OBJECT_LINE), st.binary(max_size=120)))
def test_kitti_object_labels(data):
    _read_kitti(kf.read_object_labels, data)


@FUZZ
@given(st.one_of(mutated_lines(TRACKING_LINE), st.binary(max_size=120)))
def test_kitti_tracking_labels(data):
    _read_kitti(kf.read_tracking_labels, data)


@FEW
@given(st.one_of(mutated_lines(DETECTION_LINE, sep=","), st.binary(max_size=120)))
def test_kitti_pointrcnn_detections(data):
    _read_kitti(kf.read_pointrcnn_detections, data)


@FUZZ
@given(
    st.one_of(
        text_mutation(CALIB_TEXT), mutated_lines(CALIB_TEXT.splitlines()[1], max_lines=1), st.binary(max_size=120)
    )
)
def test_kitti_calib(data):
    _read_kitti(kf.read_calib, data)


@FEW
@given(
    st.one_of(mutated_lines(" ".join(["1.5"] * 30)), mutated_lines("0001 empty 000000 000447"), st.binary(max_size=80))
)
def test_kitti_oxts_and_seqmap(data):
    _read_kitti(kf.read_oxts, data)
    _read_kitti(kf.read_seqmap, data)


def test_kitti_valid_lines_parse(tmp_path):
    for fn, text in [
        (kf.read_object_labels, OBJECT_LINE),
        (kf.read_tracking_labels, TRACKING_LINE),
        (kf.read_pointrcnn_detections, DETECTION_LINE),
        (kf.read_calib, CALIB_TEXT),
    ]:
        p = tmp_path / "f.txt"
        p.write_text(text + "\n")
        fn(p)


# ---------------------------------------------------------------------------------------------------------------------
# 4. native sequences


def _tiny_items(frames: int = 2, objects: int = 3, width: int = 16, height: int = 12):
    rng = np.random.default_rng(0)
    K = np.array([[14.0, 0.0, 8.0], [0.0, 14.0, 6.0], [0.0, 0.0, 1.0]])
    l2c = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.3], [1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0]])
    calib = CameraCalib(intrinsics=K, lidar2cam=l2c, width=width, height=height)
    items = []
    for i in range(frames):
        n = objects
        truth = Truth(
            boxes=rng.uniform(0.5, 5, (n, 7)),
            labels=rng.integers(0, 3, n),
            track_ids=np.arange(n),
            boxes_world=rng.uniform(0.5, 5, (n, 7)),
            velocities=rng.normal(0, 1, (n, 3)),
            num_points=rng.integers(0, 50, n),
            visible=rng.uniform(0, 1, n),
            occlusion=rng.integers(0, 3, n),
            timestamp=0.1 * i,
        )
        pts = rng.normal(0, 5, (20, 5)).astype(np.float32)
        img = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        items.append((Frame(points=pts, images=[img], cameras=[calib], timestamp=0.1 * i, frame_index=i), truth))
    return items


@pytest.fixture(scope="module")
def native_seq(tmp_path_factory):
    path = tmp_path_factory.mktemp("native") / "seq"
    write_sequence(path, _tiny_items(), name="fuzz")
    return path


JSON_FILES = ["meta.json", "calib.json", "poses.json", "done.json"]
BINARY_FILES = ["lidar/000000.bin", "lidar/000001.bin", "image_0/000000.png"]


def _read_everything(path: Path):
    seq = NativeSequence(path)
    for i in range(len(seq)):
        seq[i]
    seq.verify()


@st.composite
def byte_mutation(draw, raw: bytes) -> bytes:
    op = draw(st.sampled_from(["truncate", "flip", "random", "append"]))
    if op == "truncate":
        return raw[: draw(st.integers(0, max(len(raw) - 1, 0)))]
    if op == "flip" and raw:
        b = bytearray(raw)
        for _ in range(draw(st.integers(1, 4))):
            b[draw(st.integers(0, len(b) - 1))] ^= 1 << draw(st.integers(0, 7))
        return bytes(b)
    if op == "append":
        return raw + draw(st.binary(min_size=1, max_size=24))
    return draw(st.binary(max_size=64))


def _with_file(native_seq: Path, rel: str, make):
    """Copy the sequence, replace ``rel`` by ``make(original bytes)`` (None: delete it) and read everything."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "seq"
        shutil.copytree(native_seq, path)
        data = make((path / rel).read_bytes())
        if data is None:
            (path / rel).unlink()
        else:
            (path / rel).write_bytes(data)
        expect_clear(lambda: _read_everything(path), str(path))


@FUZZ
@given(st.data(), st.sampled_from(JSON_FILES))
def test_native_json_documents_mutated(native_seq, data, rel):
    doc = json.loads((native_seq / rel).read_text())
    new = data.draw(mutated(doc))
    _with_file(native_seq, rel, lambda _: json.dumps(new).encode())


@FUZZ
@given(st.data(), st.sampled_from(JSON_FILES + ["truth.jsonl"] + BINARY_FILES))
def test_native_files_bytes_mutated(native_seq, data, rel):
    raw = (native_seq / rel).read_bytes()
    new = data.draw(byte_mutation(raw))
    _with_file(native_seq, rel, lambda _: new)


@FUZZ
@given(st.data())
def test_native_truth_lines_mutated(native_seq, data):
    lines = (native_seq / "truth.jsonl").read_text().splitlines()
    i = data.draw(st.integers(0, len(lines) - 1))
    lines[i] = json.dumps(data.draw(mutated(json.loads(lines[i]))))
    _with_file(native_seq, "truth.jsonl", lambda _: ("\n".join(lines) + "\n").encode())


def test_native_missing_files(native_seq):
    _read_everything(native_seq)
    for rel in JSON_FILES + ["truth.jsonl"] + BINARY_FILES:
        _with_file(native_seq, rel, lambda _: None)


# ---------------------------------------------------------------------------------------------------------------------
# 5. weight files

SIM_BYTES = SIM_WEIGHTS.read_bytes()
SIM_BLOB = torch.load(SIM_WEIGHTS, map_location="cpu", weights_only=True)


def _all_loaders(path: Path):
    expect_clear(lambda: load_torch_file(path, "weights"), str(path))
    expect_clear(lambda: load_model(path), str(path))
    expect_clear(lambda: read_weights(path), str(path))


@FEW
@given(
    st.one_of(
        st.binary(max_size=64),
        st.integers(0, len(SIM_BYTES) - 1).map(lambda n: SIM_BYTES[:n]),
        byte_mutation(SIM_BYTES),
    )
)
def test_weight_files_bytes(data):
    path = _write_tmp(data, ".pt")
    try:
        _all_loaders(path)
    finally:
        path.unlink()


@FEW
@given(mutated({"config": SIM_BLOB["config"], "extra": 0}))
def test_rtmct_weight_file_config_mutated(doc):
    blob = {**doc, "model": SIM_BLOB["model"]} if isinstance(doc, dict) else doc
    path = _write_tmp(b"", ".pt")
    try:
        torch.save(blob, path)
        expect_clear(lambda: load_model(path), str(path))
    finally:
        path.unlink()


def test_weight_files_missing(tmp_path):
    for fn in (lambda p: load_torch_file(p, "weights"), load_model, read_weights):
        with pytest.raises(FileNotFoundError, match="nope.pt"):
            fn(tmp_path / "nope.pt")
    assert load_model(SIM_WEIGHTS) is not None


# ---------------------------------------------------------------------------------------------------------------------
# 6. sweep specs

SPEC_FILES = sorted(SWEEPS_DIR.glob("*.toml"))
SPEC_DOCS = [tomllib.loads(p.read_text()) for p in SPEC_FILES]
SPEC_PLANNERS = {"simval.planner:SamplingPlanner"}


def _keep_planners_importable(doc):
    """Planner names are imported: a mutated one is put back to the default, so a property never imports a module
    that some random name happens to spell (the planner loader has its own tests)."""
    if isinstance(doc, dict) and isinstance(doc.get("planners"), list):
        if not all(isinstance(p, str) and (":" not in p or p in SPEC_PLANNERS) for p in doc["planners"]):
            doc["planners"] = sorted(SPEC_PLANNERS)
    return doc


def _parse_spec(doc):
    return parse_spec(doc, "fuzz_spec.toml", base_dir=SWEEPS_DIR)


def test_sweep_spec_files_parse():
    for p in SPEC_FILES:
        assert load_spec(p).num_tasks > 0


@FUZZ
@given(st.sampled_from(range(len(SPEC_DOCS))).flatmap(lambda i: mutated(SPEC_DOCS[i])).map(_keep_planners_importable))
def test_parse_sweep_spec_mutated(doc):
    expect_clear(lambda: _parse_spec(doc), "fuzz_spec.toml")


@FEW
@given(values.map(_keep_planners_importable))
def test_parse_sweep_spec_random_values(doc):
    expect_clear(lambda: _parse_spec(doc), "fuzz_spec.toml")


def _load_spec_bytes(data: bytes):
    path = _write_tmp(data, ".toml")
    try:
        expect_clear(lambda: load_spec(path), str(path))
    finally:
        path.unlink()


@FEW
@given(st.sampled_from(range(len(SPEC_DOCS))).flatmap(lambda i: mutated(SPEC_DOCS[i])).map(_keep_planners_importable))
def test_load_sweep_spec_mutated_documents(doc):
    _load_spec_bytes(toml_text(doc).encode())  # [[scenarios]] written as an inline array of tables, the same TOML


@FEW
@given(
    st.one_of(
        st.binary(max_size=200),
        st.sampled_from([p.read_text() for p in SPEC_FILES]).flatmap(text_mutation),
    )
)
def test_load_sweep_spec_random_bytes(data):
    _load_spec_bytes(data)


# ---------------------------------------------------------------------------------------------------------------------
# regressions: inputs the properties found (or that they reach too rarely to rely on), each once


@pytest.mark.parametrize(
    "doc",
    [
        {"map": "a" * 300},  # OSError: File name too long (Path.is_file)
        {"map": "campus", "duration": 10**400},  # OverflowError: int too large to convert to float
        {"map": "campus", "robot": {"start": [10**400, 0, 0]}},  # OverflowError in math.isfinite
        {"map": "campus", "sensors": {"camera": {"lighting": []}}},  # TypeError: unhashable type: 'list'
        {"map": "campus", "sensors": {"lidar": {"model": {}}}},
        {"map": "campus", "sensors": {"lidar": {"rate_hz": 10**400}}},
        {"map": "campus", "sensors": {"camera": {"calibration_rotation_deg": [10**400, 0, 0]}}},
    ],
)
def test_scenario_regressions(doc):
    with pytest.raises(ValueError, match="fuzz.toml"):
        parse_scenario(doc, source="fuzz.toml")


@pytest.mark.parametrize(
    "text",
    ["a = " + "9" * 5000, "a = " + "[" * 5000 + "]" * 5000],  # ValueError without the file; RecursionError
)
def test_toml_reader_regressions(tmp_path, text):
    for load in (load_scenario, load_suite):
        p = tmp_path / "bad.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match="bad.toml: not valid TOML"):
            load(p)


@pytest.mark.parametrize(
    "where, key, value",
    [
        ("template", "lighting", [["day"]]),  # TypeError: unhashable type: 'list'
        ("template", "region_jitter", 1e308),  # OverflowError: high - low range exceeds valid bounds
        ("agent", "count", [0, 1e30]),  # ValueError from numpy without the file: high is out of bounds for int64
    ],
)
def test_suite_regressions(where, key, value):
    doc = copy.deepcopy(SUITE_DOCS[0])
    (doc["templates"][0] if where == "template" else doc["templates"][0]["agents"][0])[key] = value
    with pytest.raises(ValueError, match=f"fuzz.toml: templates\\[0\\].*{key}"):
        parse_suite(doc, source="fuzz.toml", name="fuzz")


@pytest.mark.parametrize(
    "fn, data",
    [
        (kf.read_object_labels, b"\x80"),  # UnicodeDecodeError without the file
        (kf.read_calib, b"P2: \xff"),
        (kf.read_tracking_labels, TRACKING_LINE.replace("0 2 ", "1e30 2 ", 1).encode()),  # OverflowError (int64)
        (kf.read_pointrcnn_detections, DETECTION_LINE.replace("0,", "1e30,", 1).encode()),
    ],
)
def test_kitti_regressions(tmp_path, fn, data):
    p = tmp_path / "bad.txt"
    p.write_bytes(data)
    with pytest.raises(ValueError, match="bad.txt"):
        fn(p)


@pytest.mark.parametrize(
    "rel, edit",
    [
        ("truth.jsonl", lambda raw: b"\x80" + raw),  # UnicodeDecodeError without the file
        ("meta.json", lambda raw: raw.replace(b'"point_fields": [', b'"point_fields": 5, "x": [')),  # TypeError
        ("meta.json", lambda raw: raw.replace(b'"image_format": "png"', b'"image_format": []')),  # TypeError
        ("calib.json", lambda raw: b'{"cameras": [5]}'),  # TypeError: 'int' object is not subscriptable
        ("calib.json", lambda raw: raw.replace(b'"width": 16', b'"width": 1e400')),  # OverflowError
        ("poses.json", lambda raw: raw.replace(b'"num_points": 20', b'"num_points": "x"', 1)),  # bare ValueError
        ("done.json", lambda raw: b'{"files": []}'),  # AttributeError: 'list' object has no attribute 'items'
    ],
)
def test_native_regressions(native_seq, rel, edit):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "seq"
        shutil.copytree(native_seq, path)
        (path / rel).write_bytes(edit((path / rel).read_bytes()))
        with pytest.raises(ValueError, match=rel.replace(".", r"\.")):
            _read_everything(path)


def test_native_truth_regressions(native_seq):
    lines = (native_seq / "truth.jsonl").read_text().splitlines()
    for field, value in [("labels", [10**30, 0, 0]), ("timestamp", "soon")]:  # OverflowError; bare ValueError
        d = json.loads(lines[0])
        d[field] = value
        _with_file_text = "\n".join([json.dumps(d), *lines[1:]]) + "\n"
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "seq"
            shutil.copytree(native_seq, path)
            (path / "truth.jsonl").write_text(_with_file_text)
            with pytest.raises(ValueError, match=rf"truth\.jsonl:1: field '{field}'"):
                _read_everything(path)


@pytest.mark.parametrize(
    "key, value",
    [("num_heads", []), ("d_model", 10**6), ("classes", [7]), ("obs_len", "8"), ("num_heads", 5), ("radii", None)],
)
def test_rtmct_config_regressions(tmp_path, key, value):
    # before: TypeError / AssertionError from torch, or an attempt to build a model of terabytes
    cfg = {**SIM_BLOB["config"], key: value}
    path = tmp_path / "w.pt"
    torch.save({"config": cfg, "model": SIM_BLOB["model"]}, path)
    with pytest.raises(ValueError, match=rf"w\.pt: RTMCT config: .*{key}"):
        load_model(path)
