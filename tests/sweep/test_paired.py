"""Paired comparison of two planners of one sweep: pairs by episode, McNemar on discordant pairs, bootstrap CIs."""

import pytest

from simval.sweep.paired import paired_differences, pairs


def _row(planner, seed, outcome, discomfort=1.0, sep=0.5, family="crowd", status="ok"):
    return {
        "status": status,
        "planner": planner,
        "family": family,
        "scenario": family,
        "seed": seed,
        "mode": "oracle",
        "outcome": outcome,
        "nav.discomfort_time": discomfort,
        "nav.min_separation": sep,
    }


def test_paired_rates_and_exact_mcnemar():
    rows = []
    for s in range(10):
        rows.append(_row("A", s, "collision" if s < 6 else "success", discomfort=2.0))
        rows.append(_row("B", s, "collision" if s == 0 else "success", discomfort=1.0))
    rows.append(_row("A", 99, "success"))  # B never ran seed 99: not a pair
    rows.append(_row("B", 98, "collision", status="failed"))
    assert len(pairs(rows, "A", "B")["crowd"]) == 10
    d = {(x.family, x.what): x for x in paired_differences(rows, "A", "B")}
    col = d[("crowd", "collision")]
    assert col.n == 10 and col.a == 0.6 and col.b == 0.1 and col.diff == pytest.approx(-0.5)
    assert col.p_value == pytest.approx(2 * 0.5**5)  # 5 discordant pairs, all one way
    assert col.ci95[0] <= -0.5 <= col.ci95[1] and col.ci95[1] < 0
    assert d[("crowd", "success")].diff == pytest.approx(0.5)
    dis = d[("crowd", "nav.discomfort_time (mean)")]
    assert dis.diff == pytest.approx(-1.0) and dis.ci95 == pytest.approx((-1.0, -1.0))
    assert d[("all", "collision")].n == 10
    assert paired_differences(rows, "A", "B", seed=1)[0].ci95 is not None  # another bootstrap seed runs


def test_no_common_episode_is_refused_naming_the_planners():
    with pytest.raises(ValueError, match="'A' and 'C'"):
        paired_differences([_row("A", 1, "success"), _row("B", 1, "success")], "A", "C")
