"""Rates with Wilson intervals, sweep gates, the report and `simval sweep compare`, on synthetic tables."""

import json

import pytest

from simval.cli import main
from simval.sweep.aggregate import check_sweep_gates, parse_sweep_gate, rates
from simval.sweep.compare import compare
from simval.sweep.report import write_report
from simval.sweep.spec import SweepSpec
from simval.sweep.stats import rate_worse_p, statistic, wilson


def test_wilson_interval_holds_the_rate_exactly_at_zero_and_one():
    """At k = 0 or k = n the bounds equal the rate exactly (a rounding residue above 0 made the report's error bars
    negative and the nightly report fail)."""
    for n in range(1, 400):
        for k in (0, n):
            lo, hi = wilson(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n, lo, hi)


def test_wilson_interval_matches_published_values():
    # Newcombe (1998), Table I: 0/10 -> [0, 0.2775]; 81/263 -> [0.2553, 0.3662] (95 %)
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(81, 263) == pytest.approx((0.2553, 0.3662), abs=1e-4)
    lo, hi = wilson(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(0.7225, abs=1e-4)
    with pytest.raises(ValueError):
        wilson(3, 2)


def _rows(family, mode, outcomes, sep=0.5):
    return [
        {
            "family": family,
            "scenario": family,
            "mode": mode,
            "planner": "p:P",
            "seed": i,
            "status": "failed" if o == "error" else "ok",
            "outcome": o,
            "nav.min_separation": None if o == "error" else sep + 0.01 * i,
            "nav.time_to_goal": 10.0 + i,
            "recording": f"recordings/{family}{i}.rrd" if o not in ("success", "error") else None,
            "error": "RuntimeError: x" if o == "error" else None,
        }
        for i, o in enumerate(outcomes)
    ]


def test_gates_on_rates_and_statistics():
    rows = _rows("crowd", "oracle", ["success"] * 18 + ["collision", "timeout"]) + _rows(
        "street", "oracle", ["success"] * 9 + ["error"]
    )
    r = rates(rows)
    assert r.n == 30 and r.counts == {"success": 27, "collision": 1, "timeout": 1, "error": 1}
    gates = [
        parse_sweep_gate("success >= 0.9"),  # 27/30 = 0.9: passes
        parse_sweep_gate("collision_rate <= 0.01"),  # 1/30: fails
        parse_sweep_gate("nav.min_separation.min >= 0.5"),  # passes (errors have no metrics)
        parse_sweep_gate("success >= 0.95", (("family", "crowd"),)),  # 18/20: fails
        parse_sweep_gate("error_rate <= 0", (("family", "crowd"),)),  # passes
    ]
    failed = check_sweep_gates(gates, rows)
    assert len(failed) == 2
    assert failed[0].startswith("collision_rate = 0.03333 fails collision_rate <= 0.01 (30 episodes)")
    assert "[family=crowd]" in failed[1] and "success = 0.9 fails" in failed[1]
    assert statistic([1.0, None, 3.0, float("nan")], "median") == 2.0


def test_report_has_intervals_distributions_and_links_to_the_worst(tmp_path):
    rows = _rows("crowd", "oracle", ["success"] * 8 + ["collision", "timeout"]) + _rows(
        "plaza", "noisy-oracle", ["success"] * 5
    )
    spec = SweepSpec(name="t", source="t.toml", scenarios=(), seeds=(0,), gates=(parse_sweep_gate("success >= 0.99"),))
    md = write_report(tmp_path, rows, spec, ["success = 0.867 fails success >= 0.99 (15 episodes)"]).read_text()
    lo, hi = wilson(8, 10)
    assert f"| crowd | oracle | p:P | 10 | 80.0 [{100 * lo:.1f}, {100 * hi:.1f}]" in md
    assert "FAILED: `success >= 0.99`" in md
    worst = md.split("## Worst episodes")[1]
    assert worst.index("collision") < worst.index("timeout")  # a collision is worse than a timeout
    assert "[recordings/crowd8.rrd](recordings/crowd8.rrd)" in worst
    for png in ("rates.png", "distributions.png"):
        assert (tmp_path / png).stat().st_size > 5000


def _write(folder, rows):
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps({"columns": list(rows[0]), "rows": rows}))


def test_compare_finds_a_significant_regression_and_ignores_noise(tmp_path, capsys):
    a = _rows("crowd", "oracle", ["success"] * 60)
    b_bad = _rows("crowd", "oracle", ["success"] * 45 + ["collision"] * 15, sep=0.2)
    b_noise = _rows("crowd", "oracle", ["success"] * 59 + ["timeout"])
    _write(tmp_path / "a", a)
    _write(tmp_path / "bad", b_bad)
    _write(tmp_path / "noise", b_noise)
    found = compare(tmp_path / "a", tmp_path / "bad")
    sig = {f.what for f in found if f.significant}
    assert {"success rate", "collision rate", "nav.min_separation median"} <= sig
    assert rate_worse_p(0, 60, 15, 60, higher_is_worse=True) < 1e-4
    assert not any(f.significant for f in compare(tmp_path / "a", tmp_path / "noise"))
    assert main(["sweep", "compare", str(tmp_path / "a"), str(tmp_path / "bad")]) == 1
    assert "significant regression" in capsys.readouterr().out
    assert main(["sweep", "compare", str(tmp_path / "a"), str(tmp_path / "noise")]) == 0
    assert main(["sweep", "compare", str(tmp_path / "a"), str(tmp_path / "nowhere")]) == 2
