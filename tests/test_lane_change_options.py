"""The lane-change options beyond the paper's literal model (merging that finds a gap,
yielding, urgency, insertion hold, NEO's downstream scope and routed weight, the drain)
and the diagnostics: the engine against the reference stepper with every option on, and
the physical facts each option is meant to produce."""

import numpy as np
import pytest

from neolane import engine, layout as L, metrics, scenarios
from neolane.reference import run_reference

REALISTIC_LC = {"lc.persistence": 1.0, "lc.merge_distance": 300.0, "lc.merge_decel": 2.0,
                "lc.b_safe_urgent": 6.0, "lc.yield_decel": 1.0, "lc.insert_hold": 2.0,
                "sim.drain": True}


def _short_mandatory(incident="slow", **settings):
    return scenarios.build("mandatory", incident, **{
        "road.length": 900.0, "road.ramp_pos": 800.0, "incident.pos": 50.0,
        "sim.horizon": 120.0, "demand.penetration": 0.4, "demand.inflow": 1400.0,
        **settings})


def _same(eng, ref, tol=1e-6):
    for col in ("time", "id", "from", "to", "reason"):
        assert np.array_equal(eng.lane_changes[col], ref.lane_changes[col]), col
    assert len(eng.fcd["time"]) == len(ref.fcd["time"])
    for col in ("id", "lane", "class", "route"):
        assert np.array_equal(eng.fcd[col], ref.fcd[col]), col
    for col in ("pos", "speed"):
        assert np.allclose(eng.fcd[col], ref.fcd[col], rtol=0.0, atol=tol), col
    counted = [c * L.N_PER_CLASS + k for c in (L.HUMAN, L.CAV)
               for k in (L.ENTERED, L.EXITED_END, L.EXITED_RAMP, L.LANE_CHANGES, L.ROUTED,
                         L.FAILURES, L.REVERSED, L.REVERSED_QUICK, L.EARLY_CHANGES)]
    assert np.array_equal(eng.metrics[counted], ref.metrics[counted])
    for k in (L.DISTANCE, L.SLOW_TIME, L.SPEED_SUM):
        cols = [c * L.N_PER_CLASS + k for c in (L.HUMAN, L.CAV)]
        assert np.allclose(eng.metrics[cols], ref.metrics[cols], rtol=1e-9), k
    assert eng.metrics[L.T_END] == ref.metrics[L.T_END]
    assert eng.metrics[L.T_DRAIN] == ref.metrics[L.T_DRAIN]
    assert eng.metrics[L.DRAIN_VEH_STEPS] == ref.metrics[L.DRAIN_VEH_STEPS]


@pytest.mark.parametrize("seed", [1, 2])
def test_engine_equals_reference_with_every_option_on(seed):
    spec = _short_mandatory(**REALISTIC_LC, model="neo", **{
        "cav.lc_model": "mobil-keep-right", "human.lc_model": "mobil-keep-right",
        "cav.lambda_d": 100.0, "cav.lambda_m": 100.0, "cav.realign": True,
        "cav.lambda_d_routed": 0.0, "cav.downstream_scope": "incident-lane",
        "lc.cooldown": 2.0, "idm.v0_spread": 0.15})
    eng = engine.simulate_recorded(spec, seed, record_every=2)
    ref = run_reference(spec, seed, record_every=2)
    _same(eng, ref)
    # the options were exercised: changes both ways, ramp exits, a drain
    assert set(eng.lane_changes["to"] - eng.lane_changes["from"]) == {-1, 1}
    assert eng.metrics[L.HUMAN * L.N_PER_CLASS + L.EXITED_RAMP] > 0
    assert eng.metrics[L.T_DRAIN] > 0


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("scenario", ["mandatory", "discretionary"])
def test_engine_equals_reference_with_the_accumulated_speed_gain(scenario, seed):
    keep_right = {"lc.speed_gain_threshold": 0.2, **{
        f"{c}.{k}": v for c in ("human", "cav") for k, v in (
            ("lc_model", "mobil-keep-right"), ("keep_right_time", 2.0))}}
    if scenario == "mandatory":  # routed vehicles: their changes to the right are strategic
        spec = _short_mandatory(**keep_right, **{"lc.merge_distance": 300.0,
                                                 "idm.v0_spread": 0.15, "lc.cooldown": 2.0})
    else:  # a stopped incident: changes away from it within 100 m are strategic
        spec = scenarios.build("discretionary", "stopped", **keep_right, **{
            "road.length": 700.0, "incident.pos": 450.0, "sim.horizon": 120.0,
            "demand.inflow": 1200.0, "idm.v0_spread": 0.15, "lc.cooldown": 2.0})
    eng = engine.simulate_recorded(spec, seed, record_every=2)
    ref = run_reference(spec, seed, record_every=2)
    _same(eng, ref)
    assert set(eng.lane_changes["to"] - eng.lane_changes["from"]) == {-1, 1}


def test_merging_speed_adaptation_is_applied_identically():
    spec = _short_mandatory("none", **REALISTIC_LC, **{"demand.routed_share": 0.5,
                                                       "idm.accel_noise": 0.0})
    eng = engine.simulate_recorded(spec, 3, record_every=1)
    _same(eng, run_reference(spec, 3, record_every=1))
    # some routed vehicle outside lane 0 braked at the merging cap in the zone
    fcd = eng.fcd
    zone = (fcd["route"] == L.RAMP) & (fcd["lane"] > 0) & (fcd["pos"] > 800.0 - 10 - 300)
    assert np.any(np.isclose(fcd["accel"][zone], -2.0))


def test_drain_resolves_every_routed_vehicle_and_keeps_the_other_metrics():
    base = _short_mandatory("none", **{"sim.horizon": 60.0})
    drained = base.replace(sim=base.sim.__class__(dt=0.25, horizon=60.0, drain=True))
    raw = engine.simulate([base, drained], [4, 4])
    m_base, m_drain = (metrics.run_metrics(r, 3) for r in raw)
    assert m_base["unresolved_all"] > 0  # censored: routed vehicles still on the road
    assert m_drain["unresolved_all"] == 0
    assert m_drain["drain_time"] > 0
    assert (m_drain["failures_all"] + m_drain["exited_ramp_all"]
            == m_drain["routed_all"] == m_base["routed_all"])
    for key in ("avg_speed_all", "entered_all", "lane_changes_all", "veh_km_all"):
        assert m_drain[key] == m_base[key], key  # the run's own metrics do not change
    # the drain's work is counted apart: one vehicle-step per vehicle on the road at the
    # start of each step after the end (the recorded states from t_end to the last step's
    # start, the incident vehicle left out)
    rec = engine.simulate_recorded(drained, 4, record_every=1)
    t_end, t_last = rec.metrics[L.T_END], rec.metrics[L.T_END] + rec.metrics[L.T_DRAIN]
    t = rec.fcd["time"]
    moved = (t > t_end - 1e-9) & (t < t_last - 1e-9) & (rec.fcd["class"] != L.INCIDENT)
    assert raw[1, L.DRAIN_VEH_STEPS] == moved.sum() > 0
    assert raw[0, L.DRAIN_VEH_STEPS] == 0.0


def test_insert_hold_stops_changes_right_after_insertion():
    spec = scenarios.build("discretionary", "stopped", inflow=1200.0, **{"sim.horizon": 200.0})
    held = scenarios.build("discretionary", "stopped", inflow=1200.0,
                           **{"sim.horizon": 200.0, "lc.insert_hold": 5.0})
    for s, expect_early in ((spec, True), (held, False)):
        rec = engine.simulate_recorded(s, 5, record_every=1)
        lc = rec.lane_changes
        entry = {}
        fcd = rec.fcd
        for t, i in zip(fcd["time"], fcd["id"]):
            entry.setdefault(int(i), t)
        soon = [t - entry[int(i)] < 5.0 - 1e-9 for t, i in zip(lc["time"], lc["id"])]
        assert any(soon) == expect_early


def test_downstream_scope_leaving_only_acts_out_of_the_incident_lane():
    spec = scenarios.build("discretionary", "stopped", inflow=1400.0, model="neo",
                           penetration=1.0, **{"sim.horizon": 300.0,
                                               "cav.downstream_scope": "leaving"})
    lc = engine.simulate_recorded(spec, 2, record_every=20).lane_changes
    down = lc["reason"] == L.REASON_DOWNSTREAM
    assert down.sum() > 0
    assert np.all(lc["from"][down] == 0)  # only out of the incident lane (lane 0)


def test_diagnostics_match_the_lane_change_log():
    spec = scenarios.build("discretionary", "stopped", inflow=1000.0, **{"sim.horizon": 300.0})
    rec = engine.simulate_recorded(spec, 6, record_every=1)
    lc, m = rec.lane_changes, rec.metrics
    last = {}
    rev = quick = early = 0
    for t, i, a, b, x in zip(lc["time"], lc["id"], lc["from"], lc["to"], lc["pos"]):
        if int(i) in last and last[int(i)][1] == b:
            rev += 1
            quick += t - last[int(i)][0] <= 10.0 + 1e-9
        early += x < 250.0
        last[int(i)] = (t, a)
    h = L.HUMAN * L.N_PER_CLASS
    assert rev > 0 and quick > 0 and early > 0
    assert (m[h + L.REVERSED], m[h + L.REVERSED_QUICK], m[h + L.EARLY_CHANGES]) == (rev, quick,
                                                                                    early)
    assert m[h + L.DISTANCE] > 0
    out = metrics.run_metrics(m, 3)
    assert out["lc_per_veh_km_all"] == pytest.approx(len(lc["time"]) / (m[h + L.DISTANCE] / 1000))


from helpers import min_gap  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from neolane.runs.grid import make_run  # noqa: E402


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario=st.sampled_from([("mandatory", "none"), ("mandatory", "slow"),
                                 ("discretionary", "stopped"), ("discretionary", "slow")]),
       inflow=st.floats(300.0, 2200.0), pen=st.floats(0.0, 1.0),
       model=st.sampled_from(["human", "neo", "altruistic-mobil"]),
       noise=st.sampled_from([0.0, 0.2, 1.0]), lanes=st.integers(2, 4),
       seed=st.integers(0, 2 ** 31))
def test_realistic_preset_invariants(scenario, inflow, pen, model, noise, lanes, seed):
    point = {"scenario": scenario[0], "incident": scenario[1], "preset": "realistic",
             "model": model, "inflow": inflow, "penetration": pen, "horizon": 90.0,
             "road.length": 700.0, "road.n_lanes": lanes, "idm.accel_noise": noise,
             "incident.pos": 150.0 if scenario[1] != "stopped" else 500.0}
    if scenario[0] == "mandatory":
        point["road.ramp_pos"] = 650.0
    spec = make_run(point, seed).spec
    rec = engine.simulate_recorded(spec, seed, record_every=1)
    fcd = rec.fcd
    assert min_gap(fcd, spec.idm.length) >= 0.0  # no overlap, no pass-through in a lane
    assert fcd["speed"].min() >= 0.0 and np.all(np.isfinite(fcd["pos"]))
    assert np.all((fcd["lane"] >= 0) & (fcd["lane"] < lanes))
    assert np.all(np.abs(rec.lane_changes["to"] - rec.lane_changes["from"]) == 1)
    m = metrics.run_metrics(rec.metrics, lanes)
    assert m["entered_all"] > 0 and np.isfinite(m["avg_speed_all"])
    assert np.isfinite(m["lc_per_veh_km_all"])
    if m["drain_time"] < spec.sim.drain_cap:  # the drain resolved every routed vehicle
        assert m["unresolved_all"] == 0
