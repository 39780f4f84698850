"""Invariants over random parameters (hypothesis): no overlap, speeds >= 0, conservation,
determinism by seed."""

import numpy as np
from helpers import min_gap, on_road_at_end, small_spec
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from neolane import engine, layout, metrics
from neolane.settings.drivers import MODELS
from neolane.controller.phase import front_to_back
from neolane.settings import LaneChangeParams

specs = st.builds(
    lambda length, lanes, inflow, pen, kind, pos_frac, speed, noise, cooldown, model, ramp,
    spread:
    small_spec(
        length=length, n_lanes=lanes, ramp_pos=length * 0.8 if ramp else None,
        inflow=inflow, penetration=pen, routed_share=0.3 if ramp else 0.0,
        kind=kind, inc_pos=length * pos_frac, inc_speed=speed if kind == "slow" else 0.0,
        accel_noise=noise, v0_spread=spread, horizon=90.0,
        lc=LaneChangeParams(cooldown=cooldown), cav=MODELS[model]),
    length=st.floats(200.0, 1000.0),
    lanes=st.integers(1, 4),
    inflow=st.floats(200.0, 2500.0),
    pen=st.floats(0.0, 1.0),
    kind=st.sampled_from(["none", "stopped", "slow"]),
    pos_frac=st.floats(0.05, 0.9),
    speed=st.floats(1.0, 15.0),
    noise=st.sampled_from([0.0, 0.2, 1.0]),
    cooldown=st.sampled_from([0.0, 3.0]),
    model=st.sampled_from(sorted(MODELS)),
    ramp=st.booleans(),
    spread=st.sampled_from([0.0, 0.1, 0.3]),
)

SETTINGS = settings(max_examples=30, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(spec=specs, seed=st.integers(0, 2 ** 31))
def test_no_overlap_nonnegative_speed_conservation(spec, seed):
    rec = engine.simulate_recorded(spec, seed, record_every=1)
    m = metrics.run_metrics(rec.metrics, spec.road.n_lanes)
    assert min_gap(rec.fcd, spec.idm.length) >= 0.0
    assert rec.fcd["speed"].min() >= 0.0
    assert m["entered_all"] == m["exited_all"] + on_road_at_end(rec)
    assert m["entered_all"] + m["waiting"] == rec.metrics[layout.RELEASED]
    assert np.all((rec.fcd["lane"] >= 0) & (rec.fcd["lane"] < spec.road.n_lanes))
    # every lane change moves to an adjacent lane
    assert np.all(np.abs(rec.lane_changes["to"] - rec.lane_changes["from"]) == 1)


@SETTINGS
@given(spec=specs, seed=st.integers(0, 2 ** 31))
def test_same_seed_gives_identical_runs(spec, seed):
    a = engine.simulate_recorded(spec, seed, record_every=2)
    b = engine.simulate_recorded(spec, seed, record_every=2)
    assert np.array_equal(a.metrics, b.metrics)
    for k in a.fcd:
        assert np.array_equal(a.fcd[k], b.fcd[k])
    for k in a.lane_changes:
        assert np.array_equal(a.lane_changes[k], b.lane_changes[k])


@SETTINGS
@given(spec=specs, seed=st.integers(0, 2 ** 31))
def test_lane_change_cooldown_is_respected(spec, seed):
    lc = engine.simulate_recorded(spec, seed, record_every=8).lane_changes
    for vid in np.unique(lc["id"]):
        times = lc["time"][lc["id"] == vid]
        assert np.all(np.diff(times) >= spec.lc.cooldown - 1e-9)
        assert np.all(np.diff(times) > 0)


def test_lane_change_cooldown_binds_on_a_busy_fixed_run():
    # the random specs above may change lanes rarely or never: here a stopped incident on 3
    # lanes at high inflow makes vehicles change again and again (measured: 39 pairs; with
    # cooldown 0, 30 of 57 come sooner than 3 s)
    spec = small_spec(inflow=1800.0, lc=LaneChangeParams(cooldown=3.0))
    lc = engine.simulate_recorded(spec, 1, record_every=8).lane_changes
    gaps = np.concatenate([np.diff(lc["time"][lc["id"] == vid]) for vid in np.unique(lc["id"])])
    assert gaps.size >= 20  # consecutive changes of one vehicle
    assert np.all(gaps >= spec.lc.cooldown - 1e-9)
    assert np.all(gaps > 0)


@settings(max_examples=200, deadline=None)
@given(runs=st.lists(st.lists(st.sampled_from([0.0, 1.0, 2.5, 7.0, 100.0, 1e3]), max_size=12),
                     min_size=1, max_size=6))
def test_candidates_merge_front_to_back_stably(runs):
    # candidates lane by lane, each lane's run by decreasing x (ties included): the merge
    # must equal a stable sort by decreasing x, so that on equal x the lower lane goes first
    xs = [xv for run in runs for xv in sorted(run, reverse=True)]
    lanes = [ln for ln, run in enumerate(runs) for _ in run]
    n = len(xs)
    ids = np.arange(n, dtype=np.int64)
    x, lane = np.array(xs + [0.0]), np.array(lanes + [0], dtype=np.int64)
    front_to_back(ids, n, lane, x, np.empty(n + 1, np.int64))
    expected = sorted(range(n), key=lambda i: (-xs[i], lanes[i]))
    assert ids.tolist() == expected
