"""`simval bench prediction-ethucy`: every figure of the table (RTMCT best-of-K, both baselines, calibration) from one
run on a small subset of a test scene, and the JSON the table is printed from."""

import json

import numpy as np

from simval.paths import WEIGHTS_DIR


def test_bench_reports_best_of_k_baselines_and_calibration(shared_data, tmp_path, capsys):
    from simval.cli import main

    out = tmp_path / "ethucy.json"
    argv = ["bench", "prediction-ethucy", "--splits", "zara1", "--max-samples", "150", "--json", str(out)]
    assert main(argv + ["--weights-dir", str(WEIGHTS_DIR / "rtmct")]) == 0
    res = json.loads(out.read_text())
    scene = res["per_scene"]["zara1"]
    assert scene["samples"] == 150
    ade = {name: [scene[name][str(k)][0] for k in (1, 5, 20)] for name in ("rtmct", "cv_sampled")}
    for name, values in ade.items():
        assert values[0] >= values[1] >= values[2] > 0, (name, values)  # more modes never hurt a best-of-K
    assert scene["cv_sampled"]["1"] == scene["cv"]["1"]  # the sampled baseline's first mode is plain CV
    cal = scene["calibration"]
    assert 0.0 <= cal["ece"] <= 1.0 and 0.0 <= cal["accuracy"] <= 1.0 and cal["nll"] > 0.0
    assert np.isclose(res["average"]["calibration"]["ece"], cal["ece"])
    assert set(res["goal"]["best_of_1_below_cv"]) == {"zara1"}
    table = capsys.readouterr().out
    assert "top-mode ECE" in table and "CV-sampled K=20" in table
