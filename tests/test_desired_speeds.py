"""Drivers' own desired speeds (idm.v0_spread): the draw, and what a desired speed does to
car following, lane changes, insertion and the delay."""

import math

import numpy as np
import pytest
from helpers import idm

from neolane import engine, layout as L, scenarios
from neolane.arrivals import schedule
from neolane.controller.mobil import current_lane_terms, target_lane_terms

V0 = 20.0
TRUNCATED_SD = math.sqrt(1.0 - 4.0 * math.exp(-2.0) / math.sqrt(2.0 * math.pi)
                         / math.erf(2.0 / math.sqrt(2.0)))
"""Standard deviation of N(0, 1) truncated to [-2, 2] (0.8796)."""


def test_no_spread_gives_every_vehicle_v0_exactly():
    arr = schedule(scenarios.mandatory(), seed=4)
    assert np.all(arr.desired_speeds == V0)


def test_spread_draws_truncated_normal_factors_and_leaves_the_other_draws():
    base = scenarios.build("mandatory", "none", **{"demand.penetration": 0.3,
                                                   "sim.horizon": 3600.0})
    spread = scenarios.build("mandatory", "none", **{"demand.penetration": 0.3,
                                                     "sim.horizon": 3600.0,
                                                     "idm.v0_spread": 0.1})
    a, b = schedule(base, seed=9), schedule(spread, seed=9)
    for name in ("times", "lanes", "classes", "routes"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    f = b.desired_speeds / V0
    n = len(f)
    assert n >= 3600
    assert f.min() >= 0.8 and f.max() <= 1.2  # redrawn outside two deviations
    assert abs(f.mean() - 1.0) < 3.0 * 0.1 * TRUNCATED_SD / math.sqrt(n)
    assert f.std() == pytest.approx(0.1 * TRUNCATED_SD, rel=0.05)
    assert np.array_equal(schedule(spread, seed=9).desired_speeds, b.desired_speeds)


def test_mobil_terms_use_each_vehicle_own_desired_speed():
    P = (1.2, 1.5, 2.0, 4.0, 2.0)  # T, a, b, delta, s0
    # ego at 100 m, 15 m/s, v0 25; leader at 140 m, 10 m/s; follower at 70 m, 18 m/s, v0 16
    a_c, d_old = current_lane_terms(100.0, 15.0, 140.0, 10.0, 70.0, 18.0, 5.0, 25.0, 16.0,
                                    *P, True)
    assert a_c == pytest.approx(idm(35.0, 15.0, 10.0, v0=25.0), abs=1e-12)
    assert d_old == pytest.approx(idm(65.0, 18.0, 10.0, v0=16.0)
                                  - idm(25.0, 18.0, 15.0, v0=16.0), abs=1e-12)
    # target lane: free ahead, new follower at 60 m, 19 m/s, v0 22
    a_new, d_new, safe = target_lane_terms(100.0, 15.0, math.inf, 0.0, 60.0, 19.0, 5.0, 4.0,
                                           math.inf, 25.0, 22.0, *P, True)
    assert safe and a_new == pytest.approx(1.5 * (1.0 - (15.0 / 25.0) ** 4), abs=1e-12)
    assert d_new == pytest.approx(idm(35.0, 19.0, 15.0, v0=22.0)
                                  - idm(math.inf, 19.0, 0.0, v0=22.0), abs=1e-12)


def _one_lane(**settings):
    return scenarios.build("discretionary", "none", **{
        "road.n_lanes": 1, "road.length": 3000.0, "demand.inflow": 300.0,
        "sim.horizon": 300.0, "idm.accel_noise": 0.0, "idm.v0_spread": 0.2, **settings})


def test_without_noise_no_vehicle_exceeds_its_own_desired_speed_and_the_first_keeps_it():
    spec = _one_lane()
    rec = engine.simulate_recorded(spec, 3, record_every=5)
    v0 = np.r_[np.nan, rec.arrivals.desired_speeds]  # by vehicle id
    ids, speed = rec.fcd["id"], rec.fcd["speed"]
    assert np.all(speed <= v0[ids] + 1e-12)
    first = ids == 1
    assert np.all(speed[first] == v0[1])  # inserted at its v0 on the empty road, stays there
    # a faster driver that has caught up with a slower one (gap < 60 m) drives below its
    # own v0
    at_end = rec.fcd["time"] == rec.fcd["time"].max()
    order = np.argsort(-rec.fcd["pos"][at_end])
    i_end, x_end, v_end = ids[at_end][order], rec.fcd["pos"][at_end][order], speed[at_end][order]
    caught = [k for k in range(1, len(i_end)) if x_end[k - 1] - 5.0 - x_end[k] < 60.0
              and v0[i_end[k]] > v0[i_end[k - 1]] + 1.0]
    assert caught
    for k in caught:
        assert v_end[k] < v0[i_end[k]] - 0.5


def test_free_road_insertion_and_delay_use_the_vehicle_own_desired_speed():
    # one vehicle every 60 s on a 1 km road: each drives alone, at its v0 from x = 0
    spec = _one_lane(**{"road.length": 1000.0, "demand.inflow": 60.0,
                        "sim.horizon": 1200.0})
    rec = engine.simulate_recorded(spec, 5, record_every=1)
    v0 = np.r_[np.nan, rec.arrivals.desired_speeds]
    entry = rec.fcd["pos"] == 0.0
    assert np.array_equal(rec.fcd["speed"][entry], v0[rec.fcd["id"][entry]])
    m = rec.metrics
    trips = m[L.HUMAN * L.N_PER_CLASS + L.TRIPS]
    assert trips > 10
    assert m[L.REDUCED_INSERT] == 0.0
    # travel time = whole steps until the front passes 1000 m; delay against 1000 / v0_i
    # is below one step for every trip
    assert 0.0 <= m[L.HUMAN * L.N_PER_CLASS + L.DELAY_SUM] < trips * spec.sim.dt
