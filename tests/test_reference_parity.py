"""The fast engine against the plain-Python reference stepper (neolane.reference).

Small roads and short horizons (the reference is slow). For each case: identical
lane-change logs, FCD rows equal within 1e-6, equal integer counters. Each case also
asserts that the rule it is meant to exercise really happens in it (lane changes,
failures, ramp exits, NEO-driven changes, guard activations, ...), so a parity pass is
not a pass on an empty run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import small_spec

from neolane.engine import simulate_recorded
from neolane import layout as L
from neolane.settings import IDMParams, LaneChangeParams, RunSpec, Weights
from neolane.detectors import Detectors
import neolane.reference as reference
from neolane.reference import run_reference

TOL = 1e-6
NEO = Weights(lambda_s=1.0, lambda_p=1.0, lambda_d=100.0, lambda_m=100.0, realign=True)
CLASS_COUNTERS = (L.VEH_STEPS, L.ENTERED, L.EXITED_END, L.EXITED_RAMP, L.LANE_CHANGES,
                  L.ROUTED, L.FAILURES, L.TRIPS)
CLASS_SUMS = (L.SPEED_SUM, L.TT_SUM, L.DELAY_SUM, L.TT_P50, L.TT_P90)
RUN_COUNTERS = (L.RELEASED, L.WAITING, L.GUARD, L.REDUCED_INSERT, L.INCIDENT_EXIT)


def assert_same(eng, ref) -> None:
    """Raise AssertionError unless the two recordings agree."""
    le, lr = eng.lane_changes, ref.lane_changes
    assert len(le["time"]) == len(lr["time"]), "number of lane changes"
    for col in ("time", "id", "from", "to", "reason"):
        assert np.array_equal(le[col], lr[col]), f"lane-change column {col}"
    assert np.allclose(le["pos"], lr["pos"], rtol=0.0, atol=TOL), "lane-change pos"
    fe, fr = eng.fcd, ref.fcd
    assert len(fe["time"]) == len(fr["time"]), "number of FCD rows"
    for col in ("id", "lane", "class", "route"):
        assert np.array_equal(fe[col], fr[col]), f"FCD column {col}"
    for col in ("time", "pos", "speed", "accel"):
        assert np.allclose(fe[col], fr[col], rtol=0.0, atol=TOL), f"FCD column {col}"
    me, mr = eng.metrics, ref.metrics
    for c in (L.HUMAN, L.CAV):
        for col in CLASS_COUNTERS:
            j = c * L.N_PER_CLASS + col
            assert me[j] == mr[j], f"metric column {j} (class {c}, counter {col})"
        for col in CLASS_SUMS:
            j = c * L.N_PER_CLASS + col
            assert me[j] == pytest.approx(mr[j], rel=1e-9, abs=TOL, nan_ok=True), \
                f"metric column {j} (class {c}, sum {col})"
    for col in RUN_COUNTERS:
        assert me[col] == mr[col], f"metric column {col}"
    for col in (L.TT_P50_ALL, L.TT_P90_ALL):
        assert me[col] == pytest.approx(mr[col], abs=1e-9, nan_ok=True), f"metric column {col}"
    assert (eng.det is None) == (ref.det is None), "detectors recorded by one only"
    if eng.det is not None:
        assert np.array_equal(eng.det[..., L.DET_COUNT], ref.det[..., L.DET_COUNT]), \
            "detector counts"
        assert np.allclose(eng.det, ref.det, rtol=1e-9, atol=TOL), "detector sums"
    assert me[L.T_END] == pytest.approx(mr[L.T_END], abs=1e-9), "end time"


def both(spec: RunSpec, seed: int, record_every: int = 4, detectors=None):
    """(engine recording, reference recording), asserted equal."""
    eng = simulate_recorded(spec, seed, record_every, detectors)
    ref = run_reference(spec, seed, record_every, detectors)
    assert_same(eng, ref)
    return eng, ref


def counter(rec, col: int) -> float:
    """A per-class counter summed over humans and CAVs."""
    return sum(rec.metrics[c * L.N_PER_CLASS + col] for c in (L.HUMAN, L.CAV))


def test_reference_idm_equilibrium_gap():
    # docs/model.md: at 10 m/s the IDM equilibrium gap is 14.5 m (s0 + vT)/sqrt(1-(v/v0)^4)
    p = IDMParams()
    s_eq = (p.s0 + 10.0 * p.T) / np.sqrt(1.0 - (10.0 / p.v0) ** 4)
    assert s_eq == pytest.approx(14.46, abs=0.01)
    assert reference.idm(s_eq, 10.0, 10.0, p) == pytest.approx(0.0, abs=1e-12)
    assert reference.idm(np.inf, p.v0, 0.0, p) == 0.0
    # gaps below 0.01 m are evaluated at 0.01 m
    assert reference.idm(-3.0, 5.0, 0.0, p) == reference.idm(0.01, 5.0, 0.0, p)


@pytest.mark.parametrize("seed, noise", [(1, 0.2), (2, 0.0)])
def test_stopped_incident(seed, noise):
    spec = small_spec(inflow=1500.0, accel_noise=noise)
    eng, _ = both(spec, seed)
    lc = eng.lane_changes
    assert np.sum(lc["from"] == 0) > 0  # vehicles leave the blocked lane
    assert eng.metrics[L.REDUCED_INSERT] > 0
    assert eng.metrics[L.INCIDENT_EXIT] == 0
    # the stopped vehicle stays where it is
    at0 = eng.fcd["id"] == 0
    assert np.all(eng.fcd["pos"][at0] == 450.0) and np.all(eng.fcd["speed"][at0] == 0.0)


def test_stopped_incident_two_lanes_left_lane():
    spec = small_spec(length=400.0, n_lanes=2, inc_lane=1, inc_pos=300.0, inflow=1800.0,
                      horizon=90.0)
    eng, _ = both(spec, 7, record_every=3)
    assert np.sum(eng.lane_changes["from"] == 1) > 0


def test_slow_incident_ends_the_run():
    # 8 m/s from 50 m on a 500 m road: the incident leaves after ~56 s of 150 s
    spec = small_spec(length=500.0, inflow=1500.0, kind="slow", inc_pos=50.0, inc_speed=8.0,
                      horizon=150.0)
    eng, _ = both(spec, 3, detectors=Detectors((100.0, 250.0, 499.0), (0, 1, 2), 20.0))
    assert eng.metrics[L.INCIDENT_EXIT] == 1
    assert eng.det[..., L.DET_COUNT].sum() > 0
    assert 50.0 < eng.metrics[L.T_END] < 70.0
    assert len(eng.lane_changes["time"]) > 0


def test_off_ramp_routed_vehicles():
    spec = small_spec(length=800.0, ramp_pos=600.0, routed_share=0.5, inflow=1800.0,
                      kind="stopped", inc_pos=700.0, horizon=150.0)
    eng, _ = both(spec, 3, detectors=Detectors((250.0, 590.0, 610.0), (0, 1, 2), 30.0))
    assert counter(eng, L.TRIPS) == counter(eng, L.EXITED_END) + counter(eng, L.EXITED_RAMP)
    assert counter(eng, L.ROUTED) > 0
    assert counter(eng, L.EXITED_RAMP) > 0
    assert counter(eng, L.FAILURES) > 0
    assert np.sum(eng.lane_changes["reason"] == L.REASON_MANDATORY) > 0
    assert np.any(eng.fcd["route"] == L.FAILED)


def test_off_ramp_slow_incident_no_noise():
    spec = small_spec(length=600.0, ramp_pos=500.0, inflow=1500.0, routed_share=0.3,
                      kind="slow", inc_pos=50.0, inc_speed=5.0, accel_noise=0.0, horizon=100.0)
    eng, _ = both(spec, 4)
    assert counter(eng, L.EXITED_RAMP) > 0
    assert np.sum(eng.lane_changes["reason"] == L.REASON_MANDATORY) > 0


NEO_CASES = {
    # stopped just before the ramp: the head is never overtaken in time (realignment),
    # and sigma_v = 5 m/s often pushes the queue's speeds below 0 (clipping)
    "stopped-near-ramp": dict(kind="stopped", inc_pos=480.0, accel_noise=0.2, sigma_x=20.0,
                              sigma_v=5.0, seed=5),
    "slow-no-noise": dict(kind="slow", inc_pos=50.0, inc_speed=5.0, accel_noise=0.0,
                          sigma_x=20.0, sigma_v=1.0, seed=6),
    # incident in the middle lane: the overtaking lane is the one to its left
    "stopped-middle-lane": dict(kind="stopped", inc_lane=1, inc_pos=400.0, accel_noise=0.2,
                                sigma_x=50.0, sigma_v=1.0, seed=9),
}


@pytest.mark.parametrize("case", sorted(NEO_CASES))
def test_neo_cavs_with_detection_noise(monkeypatch, case):
    realigned = []
    original = reference.realign

    def spy(h, ramp_pos, x_tail, x_int, x_safe):
        out = original(h, ramp_pos, x_tail, x_int, x_safe)
        realigned.append(out != h)
        return out

    monkeypatch.setattr(reference, "realign", spy)
    params = dict(NEO_CASES[case])
    seed = params.pop("seed")
    spec = small_spec(length=650.0, ramp_pos=550.0, inflow=1500.0, routed_share=0.3,
                      penetration=0.5, cav=NEO, horizon=120.0, **params)
    eng, _ = both(spec, seed)
    lc = eng.lane_changes
    cav_ids = set(eng.fcd["id"][eng.fcd["class"] == L.CAV])
    assert cav_ids
    downstream = lc["id"][lc["reason"] == L.REASON_DOWNSTREAM]
    assert len(downstream) > 0 and set(downstream) <= cav_ids  # only CAVs read the broadcast
    assert any(realigned)  # the realigned virtual vehicles were used in this run


def test_neo_broadcast_after_the_incident_left():
    # the run continues after the slow vehicle leaves (~55 s): the broadcast turns invalid
    spec = small_spec(length=400.0, inflow=1500.0, kind="slow", inc_pos=20.0, inc_speed=7.0,
                      penetration=0.5, cav=NEO, sigma_x=50.0, sigma_v=5.0, horizon=90.0,
                      stop_on_exit=False)
    eng, _ = both(spec, 8)
    assert eng.metrics[L.INCIDENT_EXIT] == 1
    assert eng.metrics[L.T_END] == 90.0
    lc = eng.lane_changes
    assert np.sum(lc["reason"] == L.REASON_DOWNSTREAM) > 0
    left = eng.fcd["time"][eng.fcd["id"] == 0].max()
    assert np.all(lc["reason"][lc["time"] > left + 1.0] != L.REASON_DOWNSTREAM)


def test_overlap_guard_with_coarse_step_and_strong_noise():
    spec = small_spec(length=400.0, n_lanes=2, inc_pos=300.0, inflow=2500.0, dt=1.0,
                      accel_noise=5.0, horizon=80.0)
    eng, _ = both(spec, 0, record_every=1)
    assert eng.metrics[L.GUARD] > 0


def test_equal_positions_are_applied_lower_lane_first(monkeypatch):
    # without noise, vehicles inserted in one step in two lanes drive side by side, so
    # candidates at exactly equal positions occur and the tie rule decides the conflict
    per_step = []
    orig_decide_step, orig_decide = reference._Run.decide, reference.wanted_direction

    def changes_spy(self, t):
        per_step.append([])
        return orig_decide_step(self, t)

    def decide_spy(spec, lanes, veh, bc):
        d, g = orig_decide(spec, lanes, veh, bc)
        if d != 0:
            per_step[-1].append(veh.x)
        return d, g

    monkeypatch.setattr(reference._Run, "decide", changes_spy)
    monkeypatch.setattr(reference, "wanted_direction", decide_spy)
    spec = small_spec(kind="none", n_lanes=3, inflow=2500.0, accel_noise=0.0, horizon=100.0)
    both(spec, 1)
    assert any(len(xs) != len(set(xs)) for xs in per_step)


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_four_lanes_polite_humans_and_other_delta(seed):
    spec = small_spec(length=500.0, n_lanes=4, ramp_pos=450.0, routed_share=0.3,
                      penetration=0.5, inc_lane=2, inc_pos=350.0, inflow=1400.0,
                      sigma_x=250.0, sigma_v=5.0, horizon=90.0, idm=IDMParams(delta=3.5),
                      human=Weights(lambda_p=0.5),
                      cav=Weights(lambda_s=1.0, lambda_p=0.5, lambda_d=10.0, lambda_m=100.0))
    eng, _ = both(spec, seed)
    assert set(eng.lane_changes["from"]) == {0, 1, 2, 3}
    assert counter(eng, L.ROUTED) > 0


def test_the_comparison_detects_a_difference():
    # a one-step shorter cooldown in the reference alone must be caught
    spec = small_spec(length=400.0, inflow=1500.0, inc_pos=300.0, horizon=60.0)
    eng = simulate_recorded(spec, 1)
    ref = run_reference(spec.replace(lc=LaneChangeParams(cooldown=2.75)), 1)
    with pytest.raises(AssertionError):
        assert_same(eng, ref)
    # and a different noise seed changes the trajectories
    with pytest.raises(AssertionError):
        assert_same(eng, run_reference(spec, 2))


KEEP_RIGHT = "mobil-keep-right"
KEEP_RIGHT_CASES = {
    # egoistic humans: the stopped vehicle in lane 0 sends them left, the bias back right
    "humans": dict(inflow=1500.0, human=Weights(lc_model=KEEP_RIGHT)),
    # polite humans (lambda_p = 0.5) on 4 lanes, the stopped vehicle in lane 1
    "humans-polite-4-lanes": dict(length=500.0, n_lanes=4, inc_lane=1, inc_pos=350.0,
                                  inflow=1500.0, horizon=90.0,
                                  human=Weights(lc_model=KEEP_RIGHT, lambda_p=0.5)),
    # NEO CAVs (lambda_p = 1, downstream, mandatory, realignment) on keep-right beside
    # symmetric-MOBIL humans, routed vehicles, an off-ramp, a noisy broadcast
    "cavs-neo-ramp": dict(length=650.0, ramp_pos=550.0, inflow=1500.0, routed_share=0.3,
                          penetration=0.5, sigma_x=20.0, sigma_v=1.0,
                          cav=dataclasses.replace(NEO, lc_model=KEEP_RIGHT)),
    # keep-right changes (to the right only thanks to the bias) wait 3 s (keep_right_time)
    "humans-keep-right-time": dict(inflow=1500.0,
                                   human=Weights(lc_model=KEEP_RIGHT, keep_right_time=3.0)),
    # both classes on keep-right with their own bias, v_crit and politeness; slow incident
    "both-classes-own-settings": dict(
        inflow=1200.0, kind="slow", inc_pos=50.0, inc_speed=12.0, penetration=0.5,
        human=Weights(lc_model=KEEP_RIGHT, lambda_p=0.5, bias_right=0.3, v_crit=10.0),
        cav=Weights(lc_model=KEEP_RIGHT, lambda_p=1.0, lambda_d=10.0, v_crit=12.0)),
}


def spy_keep_right(monkeypatch) -> list[tuple[int, bool]]:
    """Record (class, the passing rule's cap binds) of every reference.keep_right_gain
    call. The cap binds when v_ego > v_left_leader > v_crit and the acceleration behind
    the left lane's leader is below the ego's in the right lane of the pair."""
    calls = []
    original = reference.keep_right_gain

    def spy(spec, ego, target, cur_leader, cur_follower, new_leader, new_follower, lambda_s):
        p, w = spec.idm, reference.weights_of(spec, ego)
        a_cur = reference.ego_accel(ego, cur_leader, p)
        a_new = reference.ego_accel(ego, new_leader, p)
        if target < ego.lane:  # right: the current lane is the left one
            left_leader, behind_left, in_right = cur_leader, a_cur, a_new
        else:
            left_leader, behind_left, in_right = new_leader, a_new, a_cur
        binds = (left_leader is not None and ego.v > left_leader.v > w.v_crit
                 and behind_left < in_right)
        calls.append((ego.cls, binds))
        return original(spec, ego, target, cur_leader, cur_follower, new_leader,
                        new_follower, lambda_s)

    monkeypatch.setattr(reference, "keep_right_gain", spy)
    return calls


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("case", sorted(KEEP_RIGHT_CASES))
def test_keep_right_model(monkeypatch, case, seed):
    calls = spy_keep_right(monkeypatch)
    spec = small_spec(**KEEP_RIGHT_CASES[case])
    eng, _ = both(spec, seed)
    lc = eng.lane_changes
    cls = np.r_[L.INCIDENT, eng.arrivals.classes][lc["id"]]
    keep_right_classes = {c for c, w in ((L.HUMAN, spec.human), (L.CAV, spec.cav))
                          if w.lc_model == KEEP_RIGHT}
    # the reference evaluated the keep-right gain for exactly those classes, and the
    # passing rule's cap decided some of those evaluations
    assert {c for c, _ in calls} == keep_right_classes
    assert any(binds for _, binds in calls)
    for c in keep_right_classes:  # lane changes in both directions by keep-right drivers
        mine = cls == c
        assert np.sum(mine & (lc["to"] < lc["from"])) > 5
        assert np.sum(mine & (lc["to"] > lc["from"])) > 5
    if case == "cavs-neo-ramp":
        assert counter(eng, L.ROUTED) > 0 and counter(eng, L.EXITED_RAMP) > 0
        assert np.sum(lc["reason"] == L.REASON_MANDATORY) > 0
        assert np.sum((lc["reason"] == L.REASON_DOWNSTREAM) & (cls == L.CAV)) > 0


def test_keep_right_parity_detects_a_different_bias_or_passing_rule():
    # the engine's run against a reference with another bias, or without the passing rule
    spec = small_spec(**KEEP_RIGHT_CASES["humans"])
    eng = simulate_recorded(spec, 1)
    for human in (Weights(lc_model=KEEP_RIGHT, bias_right=0.25),
                  Weights(lc_model=KEEP_RIGHT, v_crit=100.0),
                  Weights(lc_model=KEEP_RIGHT, keep_right_time=3.0)):
        with pytest.raises(AssertionError):
            assert_same(eng, run_reference(spec.replace(human=human), 1))
