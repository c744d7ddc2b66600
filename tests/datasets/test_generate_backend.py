"""`simval generate --backend ray`: the same dataset bytes as the local backend for the same suite and seed.

Slow: starts a local Ray instance (~20 s on a shared core) and simulates two short sequences per backend. Without
ray the test is skipped, except under CI=true, where the missing package is a failure."""

import importlib.util
import os
from pathlib import Path

import pytest

from simval.cli import main
from simval.datasets.generate import GenerateConfig, generate
from simval.datasets.generate_ray import sequence_from_json
from simval.datasets.suites import draw_sequence, load_suite

FRAMES = 2


def require_ray() -> None:
    if importlib.util.find_spec("ray") is not None:
        return
    reason = "ray is not installed (pip install 'simval[ray]'): the Ray backend is untested"
    if os.environ.get("CI") == "true":
        pytest.fail(reason, pytrace=False)
    pytest.skip(reason)


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_sequence_spec_survives_json():
    import json

    spec = draw_sequence(load_suite("smoke"), 1, 7, FRAMES)
    assert sequence_from_json(json.loads(json.dumps(spec.to_json()))) == spec


@pytest.mark.slow
def test_ray_backend_writes_the_same_bytes_as_the_local_backend(tmp_path, capsys):
    require_ray()
    local = tmp_path / "local"
    generate(GenerateConfig("smoke", local, sequences=2, frames=FRAMES, seed=3, workers=1), progress=False)
    ray_out = tmp_path / "ray"
    argv = ["generate", "--suite", "smoke", "--out", str(ray_out), "--sequences", "2", "--frames", str(FRAMES)]
    assert main([*argv, "--seed", "3", "--workers", "2", "--backend", "ray"]) == 0
    a, b = files(local), files(ray_out)
    assert sorted(a) == sorted(b) and len(a) > 10
    different = [name for name in a if a[name] != b[name]]
    assert different == []  # every file, manifest.json and run.json included
    assert not list(ray_out.glob(".*.partial"))


def test_bad_backend_settings_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="backend: expected one of local, ray, got 'spark'"):
        generate(GenerateConfig("smoke", tmp_path, backend="spark"), progress=False)
    with pytest.raises(ValueError, match="address: only with backend 'ray'"):
        generate(GenerateConfig("smoke", tmp_path, address="auto"), progress=False)
