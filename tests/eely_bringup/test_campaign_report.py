"""The campaign report's statistics, cross-checked against scipy."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from eely_bringup.campaign import load_campaign
from eely_bringup.campaign_report import badness, results_frame, spearman, wilson


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (37, 50), (1, 1), (150, 151)])
def test_wilson_interval_matches_scipy(k, n):
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_spearman_matches_scipy_with_ties_and_gaps():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 6, 40).astype(float)
    y = x + rng.normal(size=40)
    y[[3, 9]] = np.nan
    rho, n = spearman(x, y)
    ok = np.isfinite(y)
    assert n == 38
    assert rho == pytest.approx(stats.spearmanr(x[ok], y[ok]).statistic, abs=1e-12)
    assert spearman(np.ones(5), np.arange(5.0))[0] is None
    assert spearman(np.arange(2.0), np.arange(2.0))[0] is None


def test_badness_orders_runs_and_the_table_keeps_campaign_order():
    camp = load_campaign("IV-robustness")
    good = {"status": "completed", "ame.settled.position": 0.01, "sigma.min": 0.2,
            "sigma.sigma_min": 0.1}
    worse = dict(good, **{"ame.settled.position": 0.2})
    assert badness(good, camp) < 0 < badness(worse, camp) < badness({"status": "diverged"},
                                                                     camp)
    rows = [{"index": 2, "run": "c", "status": "completed", "pass": True, "x": 1.0},
            {"index": 0, "run": "a", "status": "error", "pass": False, "x": None},
            {"index": 1, "run": "b", "status": "completed", "pass": False, "x": "text"}]
    frame = results_frame(rows)
    assert list(frame["run"]) == ["a", "b", "c"]
    assert list(frame.columns[:2]) == ["run", "index"]
    assert isinstance(frame, pd.DataFrame) and pd.isna(frame["x"][0])
    assert frame["x"].tolist()[1:] == ["text", "1.0"]


def test_report_of_groups_that_never_pass_or_always_pass(tmp_path):
    """Pass rates of exactly 0 and 1 (their intervals touch the bounds), a group with too
    few completed runs for a sensitivity table, and the plots drawn."""
    from eely_bringup.campaign_report import report_markdown

    camp = load_campaign("IV-robustness")
    rng = np.random.default_rng(4)
    rows = []
    for i in range(60):
        law = ("pid", "gsta")[i % 2]
        rows.append({"index": i, "run": f"r{i}", "scenario": "IV", "variant": "default",
                     "grid_point": 0, "controller": law, "draw": i // 2,
                     "status": "completed" if law == "gsta" or i < 4 else "diverged",
                     "reason": "", "pass": law == "gsta", "param.x": float(rng.uniform()),
                     "ame.settled.position": float(rng.uniform(0.01, 0.04)),
                     "sigma.min": 0.1, "sigma.sigma_min": 0.1, "command": "eely sim"})
    text = report_markdown(results_frame(rows), camp, tmp_path)
    assert "| pid | 30 | 2 | 0 | 0.0 % | [0.0, 11.4] % |" in text
    assert "| gsta | 30 | 30 | 30 | 100.0 % | [88.6, 100.0] % |" in text
    assert "### pid: 2 completed runs, too few" in text and "### gsta (30 completed runs)" in text
    assert (tmp_path / "plots" / "pass_rate.png").is_file()
