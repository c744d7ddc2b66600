"""``simval bench ablations`` end to end on generated smoke sequences (tiny config, 2 steps): every variant and seed
trained with one budget, scored on the same frames, a finished run never retrained, the table written."""

import argparse
import json

import pytest

from simval.bench import ablations
from simval.cli import main
from simval.datasets.generate import GenerateConfig, generate


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    generate(GenerateConfig("smoke", out, sequences=2, frames=3, seed=4, workers=1), progress=False)
    return out


def _bench(smoke, out, json_path, *extra):
    return main(
        [
            "bench",
            "ablations",
            "--config",
            "tiny",
            "--budget",
            "2",
            "--seeds",
            "2",
            "--variants",
            "full",
            "lidar_only",
            "no_l2i",
            "--data",
            str(smoke),
            "--val",
            str(smoke),
            "--test",
            str(smoke),
            "--eval-every",
            "2",
            "--bootstrap",
            "3",
            "--out",
            str(out),
            "--json",
            str(json_path),
            "--no-progress",
            *extra,
        ]
    )


def test_ablations_train_each_variant_once_and_score_them_on_the_same_frames(smoke, tmp_path):
    out, js = tmp_path / "runs", tmp_path / "ablations.json"
    assert _bench(smoke, out, js, "--plot", str(tmp_path / "ablations.png")) == 0
    table = json.loads(js.read_text())
    assert table["budget"] == 2 and table["frames"] == 6
    assert list(table["variants"]) == ["full", "lidar_only", "no_l2i"]
    for name, r in table["variants"].items():
        assert len(r["per_seed"]) == 2 and len(r["bev_map_per_seed"]) == 2
        for run in r["runs"]:
            summary = json.loads((tmp_path / "runs" / run.split("/")[-1] / "summary.json").read_text())
            assert summary["result"]["steps"] == 2
            assert summary["config"] == "tiny" + {"full": "", "lidar_only": "+lidar_only", "no_l2i": "+no_l2i"}[name]
        if name != "full":
            boot = r["bootstrap_vs_full"]
            assert boot["draws"] == 3 and boot["p05"] <= boot["median"] <= boot["p95"]
    assert "bootstrap_vs_full" not in table["variants"]["full"]
    assert (tmp_path / "ablations.png").stat().st_size > 0
    # the seeds differ; the cached detections are what a rescoring reads, and nothing is retrained
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/best.pt")}
    assert len(stamps) == 6
    assert _bench(smoke, out, tmp_path / "again.json") == 0
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/best.pt")} == stamps
    again = json.loads((tmp_path / "again.json").read_text())
    for name in table["variants"]:
        assert again["variants"][name]["per_seed"] == table["variants"][name]["per_seed"]


def test_train_command_resumes_an_interrupted_run(tmp_path):
    args = argparse.Namespace(
        out=tmp_path,
        config="tiny",
        refine_references=True,
        data="d",
        val="v",
        budget=7,
        threads=1,
        eval_every=5,
        no_progress=True,
    )
    v = ablations.BY_NAME["global"]
    cmd = ablations.train_command(args, v, 1)
    assert cmd[:6] == ["train", "detector", "--config", "tiny", "--fusion", "global"] and "--resume" not in cmd
    assert "--refine-references" in cmd and cmd[cmd.index("--seed") + 1] == "1"
    run = ablations.run_dir(tmp_path, v, 1)
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"x")
    assert "--resume" in ablations.train_command(args, v, 1)
    assert not ablations.finished(run, 7)
    (run / "summary.json").write_text(json.dumps({"result": {"steps": 5}}))
    (run / "best.pt").write_bytes(b"x")
    assert not ablations.finished(run, 7)  # another budget is not this run
    (run / "summary.json").write_text(json.dumps({"result": {"steps": 7}}))
    assert ablations.finished(run, 7)


def test_bad_settings_are_refused(smoke, tmp_path, capsys):
    assert _bench(smoke, tmp_path / "r", tmp_path / "x.json", "--budget", "0") == 2
    assert "--budget 0" in capsys.readouterr().err
