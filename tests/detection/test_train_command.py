"""``simval train detector`` and ``simval bench detection`` end to end on generated smoke sequences (tiny config):
outputs written, resume finishes a run, another config or bad folders refused with a one-line error (exit 2)."""

import json

import pytest

from simval.cli import main
from simval.datasets.generate import GenerateConfig, generate


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    generate(GenerateConfig("smoke", out, sequences=2, frames=3, seed=9, workers=1), progress=False)
    return out


def _train(smoke, out, *extra):
    return main(
        [
            "train",
            "detector",
            "--config",
            "tiny",
            "--data",
            str(smoke),
            "--val",
            str(smoke),
            "--val-stride",
            "1",
            "--out",
            str(out),
            "--steps",
            "4",
            "--eval-every",
            "2",
            "--checkpoint-every",
            "2",
            "--no-progress",
            *extra,
        ]
    )


def test_train_command_writes_a_resumable_run(smoke, tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(smoke, out) == 0
    for name in ("checkpoint.pt", "best.pt", "log.csv", "val.jsonl", "summary.json"):
        assert (out / name).is_file(), name
    vals = [json.loads(x) for x in (out / "val.jsonl").read_text().splitlines()]
    assert [v["step"] for v in vals] == [2, 4] and all("bev_map" in v for v in vals)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["train_frames"] == 6 and summary["result"]["steps"] == 4
    assert _train(smoke, out) == 2  # the run is there: refused without --resume
    assert "already there" in capsys.readouterr().err
    assert _train(smoke, out, "--resume") == 0  # finished: nothing left to do
    assert _train(smoke, out, "--resume", "--lidar-only") == 2
    err = capsys.readouterr().err
    assert "checkpoint.pt: made for another UniMT config" in err and "use_camera" in err

    assert (
        main(
            [
                "bench",
                "detection",
                "--weights",
                str(out / "best.pt"),
                "--data",
                str(smoke),
                "--json",
                str(tmp_path / "d.json"),
            ]
        )
        == 0
    )
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["frames"] == 6 and d["results"]["oracle"]["overall"]["bev_map"] == pytest.approx(100.0)


def test_train_command_names_bad_input(tmp_path, capsys):
    assert main(["train", "detector", "--config", "nope", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "unknown config 'nope'" in capsys.readouterr().err
    assert main(["train", "detector", "--config", "tiny", "--data", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert f"{tmp_path}: no completed sequence" in capsys.readouterr().err
