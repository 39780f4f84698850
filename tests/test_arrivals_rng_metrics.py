"""Arrival schedule (common random numbers), counter-based noise, metric formulas."""

import math

import numpy as np
import pytest

from neolane import metrics, rng, scenarios
from neolane.arrivals import headway, schedule
from neolane.engine import layout as L
from neolane.params import Demand


def test_headway_and_count():
    spec = scenarios.discretionary(inflow=1200.0)
    assert headway(spec) == pytest.approx(1.0)  # 3600 / (1200 * 3)
    arr = schedule(spec, seed=0)
    assert len(arr) == 1200
    assert np.allclose(np.diff(arr.times), 1.0)


def test_common_random_numbers_across_penetration():
    base = scenarios.discretionary()
    lo = schedule(base.replace(demand=Demand(penetration=0.2)), seed=7)
    hi = schedule(base.replace(demand=Demand(penetration=0.6)), seed=7)
    assert np.array_equal(lo.lanes, hi.lanes)
    cav_lo, cav_hi = lo.classes == L.CAV, hi.classes == L.CAV
    assert np.all(cav_hi[cav_lo])  # the CAVs at 20% are also CAVs at 60%
    assert 0.15 < cav_lo.mean() < 0.25 and 0.55 < cav_hi.mean() < 0.65
    lanes_share = np.bincount(lo.lanes, minlength=3) / len(lo)
    assert np.allclose(lanes_share, 1 / 3, atol=0.05)


def test_routed_share():
    arr = schedule(scenarios.mandatory(), seed=3)
    assert 0.17 < np.mean(arr.routes == L.RAMP) < 0.23


def test_compiled_noise_equals_python_noise_and_is_standard():
    keys = [(s, st, i, k) for s in (0, 1, 2 ** 40) for st in (1, 2) for i in (0, 5)
            for k in range(40)]
    assert all(rng.normal(*key) == rng.normal_py(*key) for key in keys)
    z = np.array([rng.normal(42, 1, i, k) for i in range(50) for k in range(2000)])
    assert abs(z.mean()) < 0.02
    assert z.std() == pytest.approx(1.0, abs=0.02)
    assert rng.normal(1, 1, 2, 3) != rng.normal(1, 1, 3, 2)


def test_mean_ci_hand_computed():
    mean, low, high, n = metrics.mean_ci([1.0, 2.0, 3.0])
    half = 4.303 * 1.0 / math.sqrt(3)
    assert (mean, n) == (2.0, 3)
    assert low == pytest.approx(2 - half) and high == pytest.approx(2 + half)
    assert metrics.mean_ci([math.nan, 5.0])[:2] == (5.0, pytest.approx(math.nan, nan_ok=True))
    assert metrics.t_quantile_975(100) == pytest.approx(1.984, abs=1e-3)


def test_run_metrics_formulas():
    raw = np.zeros(L.N_METRICS)
    h, c = L.HUMAN * L.N_PER_CLASS, L.CAV * L.N_PER_CLASS
    raw[h + L.SPEED_SUM], raw[h + L.VEH_STEPS] = 300.0, 30.0
    raw[c + L.SPEED_SUM], raw[c + L.VEH_STEPS] = 200.0, 10.0
    raw[h + L.ENTERED], raw[c + L.ENTERED] = 60, 30
    raw[h + L.EXITED_END], raw[h + L.EXITED_RAMP], raw[h + L.FAILURES] = 40, 3, 1
    raw[c + L.EXITED_RAMP], raw[c + L.FAILURES] = 4, 0
    raw[L.T_END] = 1800.0
    m = metrics.run_metrics(raw, n_lanes=3)
    assert m["avg_speed_all"] == pytest.approx(500 / 40)
    assert m["avg_speed_cav"] == pytest.approx(20.0)
    assert m["failure_rate_human"] == pytest.approx(1 / 4)
    assert m["failure_rate_all"] == pytest.approx(1 / 8)
    assert m["outflow_all"] == pytest.approx(47 * 2)
    assert m["realised_inflow"] == pytest.approx(90 * 2 / 3)
