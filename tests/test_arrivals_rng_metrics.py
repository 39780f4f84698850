"""Arrival schedule (common random numbers), counter-based noise, metric formulas."""

import math

import numpy as np
import pytest
from numba import njit

from neolane import metrics, rng, scenarios
from neolane.arrivals import headway, schedule
from neolane import layout as L
from neolane.settings import Demand


def test_headway_and_count():
    spec = scenarios.build("discretionary", inflow=1200.0)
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
            for k in range(1500)]
    z_py = [rng.normal_py(*key) for key in keys]
    assert [rng.normal(*key) for key in keys] == z_py  # bit for bit, wedges and tail included
    assert rng.normal(1, 1, 2, 3) != rng.normal(1, 1, 3, 2)
    assert rng.normal_at(np.uint64(rng.stream_key(4, 1, 9)), 7) == rng.normal(4, 1, 9, 7)


def test_ziggurat_layers_have_equal_area_and_close_at_the_top():
    x, f = rng.ZIG_X, rng.ZIG_F
    # layer i >= 1: width X[i], heights f(X[i])..f(X[i+1]); the last must reach f(0) = 1
    areas = x[1:-1] * (f[2:] - f[1:-1])
    assert np.allclose(areas, rng.ZIG_AREA, rtol=1e-8)
    # base layer: rectangle R x f(R) plus the tail beyond R
    tail = math.sqrt(math.pi / 2) * math.erfc(rng.ZIG_R / math.sqrt(2))
    assert rng.ZIG_R * f[1] + tail == pytest.approx(rng.ZIG_AREA, rel=1e-9)
    assert x[0] * f[1] == pytest.approx(rng.ZIG_AREA, rel=1e-12)
    assert np.all(np.diff(x) < 0) and x[-1] == 0.0


@njit
def _draws(key, n):
    out = np.empty(n)
    for k in range(n):
        out[k] = rng.normal_at(key, k)
    return out


def test_noise_is_standard_normal():
    n = 4_000_000
    z = _draws(np.uint64(rng.stream_key(42, 1, 3)), n)
    assert abs(z.mean()) < 0.002 and z.std() == pytest.approx(1.0, abs=0.002)
    # chi-square over 160 bins on [-4, 4] (df 160: a wrong wedge test gives 500+)
    edges = np.linspace(-4.0, 4.0, 161)
    counts, _ = np.histogram(z, edges)
    expected = n * np.diff([0.5 * math.erfc(-e / math.sqrt(2)) for e in edges])
    assert np.sum((counts - expected) ** 2 / expected) < 230  # p ~ 3e-4 under the null
    # the tail beyond R (its own branch): P(|z| > R) = erfc(R / sqrt 2) = 2.6e-4, and
    # E[|z| - R | |z| > R] = phi(R) / Q(R) - R
    big = np.abs(z)[np.abs(z) > rng.ZIG_R] - rng.ZIG_R
    p_tail = math.erfc(rng.ZIG_R / math.sqrt(2))
    assert abs(len(big) - n * p_tail) < 4 * math.sqrt(n * p_tail)
    phi = math.exp(-rng.ZIG_R ** 2 / 2) / math.sqrt(2 * math.pi)
    assert big.mean() == pytest.approx(phi / (p_tail / 2) - rng.ZIG_R, abs=0.03)
    assert abs(np.sum(z > 0) - n / 2) < 4 * math.sqrt(n / 4)  # symmetric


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
