"""Interval methods (neolane.stats) against known values, and the interval rule of the
metric summaries (neolane.metrics.INTERVAL_KIND)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neolane import metrics, stats

Z = 1.959963984540054  # standard normal 0.975 quantile


@pytest.mark.parametrize("n", [1, 5, 20, 263])
def test_wilson_at_0_of_n_and_n_of_n_is_the_closed_form(n):
    assert stats.wilson(0, n) == (0.0, pytest.approx(Z * Z / (n + Z * Z)))
    assert stats.wilson(n, n) == (pytest.approx(n / (n + Z * Z)), 1.0)


@pytest.mark.parametrize("s, n, low, high", [(81, 263, 0.2553, 0.3662),
                                             (15, 148, 0.0624, 0.1605),
                                             (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)])
def test_wilson_matches_newcombe_1998_table(s, n, low, high):
    # Newcombe, Statistics in Medicine 17 (1998) 857-872, Table II, method 3 (score)
    lo, hi = stats.wilson(s, n)
    assert (round(lo, 4), round(hi, 4)) == (low, high)


@pytest.mark.parametrize("df, q", [(1, 12.706), (2, 4.303), (5, 2.571), (10, 2.228),
                                   (30, 2.042), (100, 1.984), (math.inf, 1.960)])
def test_t_quantile_matches_the_printed_table(df, q):
    assert stats.t_quantile(df) == pytest.approx(q, abs=5e-4)
    assert math.isnan(stats.t_quantile(0))


def test_t_quantile_is_scipy_stats_t_ppf():
    from scipy.stats import norm, t

    for df in (1, 2, 3, 7, 29, 99, 1000):
        for level in (0.9, 0.95, 0.99):
            assert stats.t_quantile(df, level) == pytest.approx(t.ppf(0.5 + level / 2, df),
                                                                rel=1e-12)
    assert stats.t_quantile(math.inf) == pytest.approx(norm.ppf(0.975), rel=1e-12)


def test_t_interval_hand_computed():
    mean, low, high, n = metrics.mean_ci([1.0, 2.0, 3.0])  # the old name still works
    half = 4.302653 / math.sqrt(3)  # s = 1
    assert (mean, n) == (2.0, 3)
    assert (low, high) == (pytest.approx(2 - half), pytest.approx(2 + half))
    one = stats.t_interval([math.nan, 5.0])
    assert one.mean == 5.0 and one.n == 1 and math.isnan(one.low)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 30), min_size=2, max_size=60), st.integers(0, 2**31))
def test_bootstrap_contains_the_mean_and_stays_in_the_data_range(values, seed):
    iv = stats.bootstrap_interval(values, seed=seed)
    assert min(values) <= iv.low <= iv.mean <= iv.high <= max(values)
    assert iv.low >= 0 and iv.n == len(values)
    assert stats.bootstrap_interval(values, seed=seed) == iv  # reproducible with its seed


def test_bootstrap_of_a_skewed_count_does_not_go_negative_where_t_does():
    values = [0] * 18 + [10, 40]  # rare events: the t-interval reaches below 0
    assert stats.t_interval(values).low < 0
    iv = stats.bootstrap_interval(values)
    assert iv.low >= 0 and iv.mean == pytest.approx(2.5)
    # percentile bootstrap agrees with the normal approximation on symmetric data
    sym = np.random.default_rng(3).normal(10, 1, 400)
    b, t = stats.bootstrap_interval(sym), stats.t_interval(sym)
    assert b.low == pytest.approx(t.low, abs=0.03) and b.high == pytest.approx(t.high, abs=0.03)


def test_bootstrap_beyond_its_size_limit_is_the_clipped_t_interval(monkeypatch):
    monkeypatch.setattr(stats, "BOOTSTRAP_MAX_N", 10)
    values = [0.0] * 11 + [50.0]
    t = stats.t_interval(values)
    assert t.low < 0
    assert stats.bootstrap_interval(values) == (t.mean, 0.0, t.high, 12)


def test_pooled_proportion_of_one_seed_is_plain_wilson():
    iv = stats.pooled_proportion([3], [40])
    assert (iv.mean, iv.n) == (3 / 40, 1)
    assert (iv.low, iv.high) == stats.wilson(3, 40)


def test_pooled_proportion_hand_computed_design_effect():
    s, t = np.array([0.0, 4.0, 2.0, 6.0]), np.array([10.0, 10.0, 20.0, 10.0])
    p = 12 / 50
    var = 4 / 3 * np.sum((s - p * t) ** 2) / 50 ** 2
    n_eff = min(50, p * (1 - p) / var) * (Z / 3.182446) ** 2
    iv = stats.pooled_proportion(s, t)
    assert iv.mean == pytest.approx(p) and iv.n == 4
    assert (iv.low, iv.high) == pytest.approx(stats.wilson(p * n_eff, n_eff))
    # seeds without trials do not count; 0 failures everywhere: low bound exactly 0
    zero = stats.pooled_proportion([0, 0, 0], [5, 0, 7])
    assert zero.n == 2 and zero.low == 0.0 and 0 < zero.high < 1


def test_pooled_proportion_covers_clustered_data_where_plain_wilson_does_not():
    rng = np.random.default_rng(1)
    hits = {"clustered": 0, "plain": 0}
    reps = 300
    for _ in range(reps):
        p = rng.beta(1, 9, size=30)  # seed-to-seed variation, mean 0.1
        s = rng.binomial(20, p)
        t = np.full(30, 20)
        lo, hi = stats.pooled_proportion(s, t)[1:3]
        hits["clustered"] += lo <= 0.1 <= hi
        lo, hi = stats.wilson(s.sum(), t.sum())
        hits["plain"] += lo <= 0.1 <= hi
    assert hits["clustered"] / reps > 0.91  # nominal 0.95
    assert hits["plain"] / reps < 0.85  # vehicles of one run are not independent


def test_every_metric_has_an_interval_kind_and_proportions_have_denominators():
    bases = {metrics._base(k)[0] for k in metrics.metric_names()}
    assert bases == set(metrics.INTERVAL_KIND)
    assert {m for m, k in metrics.INTERVAL_KIND.items() if k == "proportion"} == \
        set(metrics.DENOMINATOR)


def test_summaries_pool_proportions_and_keep_counts_non_negative():
    runs = []
    for fails, ramp in ((0, 4), (1, 1), (0, 0), (3, 5)):
        r = {k: 1.0 for k in metrics.metric_names()}
        r.update(failures_cav=fails, exited_ramp_cav=ramp, lane_changes_cav=fails,
                 failure_rate_cav=fails / (fails + ramp) if fails + ramp else math.nan)
        runs.append(r)
    s = metrics.summarise(runs)
    assert s["failure_rate_cav"]["mean"] == pytest.approx(4 / 14)  # ratio of sums
    assert s["failure_rate_cav"]["n"] == 3  # the run with nothing resolved has no rate
    assert 0 <= s["failure_rate_cav"]["low"] < 4 / 14 < s["failure_rate_cav"]["high"] <= 1
    lc = s["lane_changes_cav"]
    assert lc["mean"] == 1.0 and 0 <= lc["low"] <= lc["high"] <= 3
    assert s["avg_speed_all"] == {"mean": 1.0, "low": 1.0, "high": 1.0, "n": 4}


def test_cli_summary_uses_the_declared_intervals(capsys):
    import json

    from neolane.cli import main
    from neolane.summary import format_table

    assert main(["run", "mandatory", "--penetration", "0.3", "--horizon", "120", "--seeds", "4",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    runs, summary = out["runs"], out["summary"]
    fails = sum(r["failures_all"] for r in runs)
    done = fails + sum(r["exited_ramp_all"] for r in runs)
    rate = summary["failure_rate_all"]
    assert rate["mean"] == pytest.approx(fails / done)  # pooled, not a mean of run rates
    assert 0.0 <= rate["low"] <= rate["mean"] <= rate["high"] <= 1.0
    for key in ("exited_ramp_all", "failures_cav", "lane_changes_cav", "waiting"):
        values = [r[key] for r in runs]
        s = summary[key]
        assert min(values) <= s["low"] <= s["mean"] <= s["high"] <= max(values), key
    speed = [r["avg_speed_all"] for r in runs]
    assert summary["avg_speed_all"]["low"] == pytest.approx(stats.t_interval(speed).low)
    text = format_table(summary)
    assert "4 runs; 95% intervals" in text and "Wilson" in text and "bootstrap" in text


def test_wilson_refuses_more_successes_than_trials():
    with pytest.raises(ValueError, match="successes: must be in"):
        stats.wilson(5, 4)
    assert stats.wilson(1e-17 + 4 * (1 / 3) * 3, 4) == stats.wilson(4, 4)


def test_bootstrap_agrees_with_scipy_within_monte_carlo_error():
    from scipy.stats import bootstrap

    values = np.random.default_rng(11).poisson(1.5, 60).astype(float)
    ours = stats.bootstrap_interval(values, resamples=20000)
    ref = bootstrap((values,), np.mean, n_resamples=20000, method="percentile",
                    rng=np.random.default_rng(5)).confidence_interval
    assert ours.low == pytest.approx(ref.low, abs=0.03)
    assert ours.high == pytest.approx(ref.high, abs=0.03)


def test_paper_failure_rate_pools_counts_over_seeds_and_inflows():
    from neolane.paper import experiments as paper

    rows = []
    for seed, q, f, e in ((0, 800.0, 1, 1), (0, 1400.0, 0, 8), (1, 800.0, 3, 17),
                          (2, 800.0, 0, 0)):
        rows.append({"scenario": "mandatory", "incident": "slow", "inflow": q,
                     "penetration": 0.2, "seed": seed, "model": "neo", "lambda_p": 0.0,
                     "sigma_x": 0.0, "sigma_v": 0.0, "failures_cav": float(f),
                     "exited_ramp_cav": float(e)})
    res = paper.Results({k: [r[k] for r in rows] for k in rows[0]})
    rate = res.failure_rate(paper.MANDATORY_NEO, "cav", scenario="mandatory")
    # 4 failures of 30 resolved (a mean of per-seed ratios: (1/10 + 3/20) / 2 = 0.125)
    assert rate["mean"] == pytest.approx(4 / 30) and rate["n"] == 2  # seed 2: none resolved
    assert (rate["low"], rate["high"]) == pytest.approx(
        stats.pooled_proportion([1, 3], [10, 20])[1:3])
