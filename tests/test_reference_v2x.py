"""The reference stepper with incidents that appear, clear and come several at a time, and
with the per-vehicle V2X reception of the broadcast (docs/model.md, "V2X reception",
"Incidents with a lifetime").

Invariants of the reference's own runs (no overlap, clearing incidents, the latency and
maximum age of what a vehicle reads, lossy reception, the reception draws' independence,
the reading rule, the per-vehicle path against the shared broadcast), then its parity with
the engine on each new option, skipped while the engine does not take them.

Short roads and horizons: the reference is slow.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from helpers import min_gap
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_reference_parity import assert_same, both

import neolane.reference as reference
from neolane import layout as L
from neolane import rng
from neolane.arrivals import schedule
from neolane.reference import Broadcast, Reception, _Run, run_reference
from neolane.runs.grid import make_run
from neolane.settings import RunSpec

SEED = 1
BASE = {
    "discretionary": {"road.length": 800.0, "incident.pos": 600.0},
    "mandatory": {"road.length": 800.0, "road.ramp_pos": 700.0},
    "lane-closure": {"road.length": 1700.0},
}
"""The short runs of each scenario: an 800 m road, the stopped vehicle of the
discretionary task at 600 m, the off-ramp of the mandatory task at 700 m (its slow vehicle
at 5 m/s from 100 m, the scenario's); the lane-closure road (lane 0 closed over
[1200, 1600) m) cut to 1700 m."""


def spec_of(settings: dict | None = None, scenario: str = "discretionary",
            preset: str = "paper", penetration: float = 0.3, horizon: float = 90.0,
            ) -> RunSpec:
    """A short run of a scenario under a preset with NEO CAVs at ``penetration`` and a
    noisy broadcast (sigma_x 10 m, sigma_v 1 m/s); settings: further sweep settings."""
    point = {"scenario": scenario, "preset": preset, "model": "neo",
             "penetration": penetration, "horizon": horizon, "detection.sigma_x": 10.0,
             "detection.sigma_v": 1.0, **BASE[scenario], **(settings or {})}
    return make_run(point, SEED).spec


def incident_rows(rec, vid: int):
    """(times [s], lanes, positions [m], speeds [m/s]) of vehicle vid's FCD rows."""
    fcd = rec.fcd
    m = fcd["id"] == vid
    return fcd["time"][m], fcd["lane"][m], fcd["pos"][m], fcd["speed"][m]


# ---------------------------------------------------------------------------------------
# Incidents with a lifetime, several incidents
# ---------------------------------------------------------------------------------------

incident_specs = st.builds(
    lambda kind, lane, pos, start, duration, second, lane2, pos2, start2, inflow: spec_of({
        "incident.kind": kind, "incident.lane": lane, "incident.pos": pos,
        "incident.start": start, "incident.end": None if duration is None else start + duration,
        "incident.extra": [] if not second else [
            {"kind": "stopped", "lane": lane2 if lane2 != lane else (lane + 1) % 3,
             "pos": pos2, "start": start2, "end": start2 + 20.0}],
        "inflow": inflow, "road.length": 600.0}, horizon=60.0),
    kind=st.sampled_from(["stopped", "slow"]),
    lane=st.integers(0, 2),
    pos=st.floats(150.0, 500.0),
    start=st.sampled_from([0.0, 5.0, 17.5, 30.0]),
    duration=st.one_of(st.none(), st.floats(5.0, 40.0)),
    second=st.booleans(),
    lane2=st.integers(0, 2),
    pos2=st.floats(100.0, 550.0),
    start2=st.floats(0.0, 30.0),
    inflow=st.sampled_from([1000.0, 2000.0]),
)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spec=incident_specs)
def test_incidents_appearing_and_clearing_keep_the_lanes_sound(spec):
    rec = run_reference(spec, SEED, record_every=1)
    fcd, dt = rec.fcd, spec.sim.dt
    for col in ("pos", "speed", "accel"):
        assert np.all(np.isfinite(fcd[col])), col
    assert fcd["speed"].min() >= 0.0
    assert min_gap(fcd, spec.idm.length) >= 0.0
    n = len(rec.arrivals)
    ids = [0] + [n + k for k in range(1, len(spec.incident.all))]
    assert set(fcd["id"][fcd["class"] == L.INCIDENT].tolist()) <= set(ids)
    assert fcd["id"][fcd["class"] != L.INCIDENT].max() <= n  # arrival ids never move
    for vid, inc in zip(ids, spec.incident.all):
        t, lane, pos, speed = incident_rows(rec, vid)
        if not len(t):  # its place was never free, or its start came too late
            assert inc.start > 0.0
            continue
        assert np.all(lane == inc.lane)
        # on the road once, from the step after its start, and for the last time at the
        # record just before the step its end comes at (the removal heads a step)
        assert np.allclose(np.diff(t), dt), f"incident {vid} appeared twice"
        first = t[0] - dt if inc.start > 0.0 else 0.0
        assert first >= inc.start - 1e-9
        if inc.end is not None:
            assert t[-1] <= math.ceil(inc.end / dt - 1e-9) * dt + 1e-9
        if inc.kind == "stopped":
            assert np.all(pos == inc.pos) and np.all(speed == 0.0)
        else:
            assert pos[0] == inc.pos if inc.start == 0.0 else pos[0] >= inc.pos


def test_after_an_incident_ends_its_place_is_free_and_the_lane_recovers():
    pos, end = 450.0, 50.0
    spec = spec_of({"road.length": 600.0, "incident.pos": pos, "incident.end": end,
                    "inflow": 2000.0}, horizon=150.0)
    rec = run_reference(spec, SEED, record_every=1)
    fcd, length = rec.fcd, spec.idm.length
    t, _, _, _ = incident_rows(rec, 0)
    assert t.max() == pytest.approx(end)
    lane0 = (fcd["lane"] == 0) & (fcd["class"] != L.INCIDENT)
    near = lane0 & (fcd["pos"] > pos - 100.0) & (fcd["pos"] < pos + 100.0)

    def window(t0, t1):
        m = near & (fcd["time"] > t0) & (fcd["time"] <= t1)
        return fcd["speed"][m]

    queue = window(end - 10.0, end)
    assert queue.size and queue.min() == 0.0 and queue.mean() < 8.0  # a queue stood there
    after = fcd["time"] > end + 1e-9
    at_place = lane0 & after & (np.abs(fcd["pos"] - pos) < length) & (fcd["speed"] < 1.0)
    assert not at_place.any()  # nobody stands at the incident's place after its end
    assert np.any(lane0 & after & (fcd["pos"] > pos + length))  # the lane is driven again
    late = window(spec.sim.horizon - 10.0, spec.sim.horizon)
    assert late.size and late.min() > 10.0 and late.mean() > 14.0  # and its speed recovers


def test_an_incident_appears_only_where_its_place_is_free(monkeypatch):
    checks = []
    original = _Run.place

    def spy(self, veh):
        lane = self.lanes[veh.lane]
        checks.append(min((abs(o.x - veh.x) for o in lane), default=math.inf))
        original(self, veh)

    monkeypatch.setattr(_Run, "place", spy)
    spec = spec_of({"road.length": 600.0, "incident.pos": 450.0, "incident.start": 20.0,
                    "inflow": 2000.0}, penetration=0.0, horizon=40.0)
    rec = run_reference(spec, SEED, record_every=1)
    assert len(checks) == 1 and checks[0] >= spec.idm.length
    t, _, _, _ = incident_rows(rec, 0)
    assert t[0] >= 20.0 + spec.sim.dt - 1e-9
    # the followers brake for it: its lane's vehicles behind it stop within the run
    fcd = rec.fcd
    behind = (fcd["lane"] == 0) & (fcd["pos"] < 450.0) & (fcd["time"] > t[0])
    assert fcd["speed"][behind & (fcd["class"] != L.INCIDENT)].min() < 1.0


def test_further_incidents_are_blockages_after_the_first():
    spec = spec_of({"incident.extra": [{"kind": "slow", "lane": 2, "pos": 100.0,
                                        "speed": 8.0, "start": 10.0}]})
    run = _Run(spec, SEED, 4)
    n = len(run.arrivals)
    assert [veh.vid for veh in run.incidents] == [0, n + 1]
    assert run.blockages == run.incidents and run.reception is not None
    assert np.array_equal(run.arrivals.times, schedule(spec_of(), SEED).times)
    rec = run.run()
    t, lane, pos, speed = incident_rows(rec, n + 1)
    assert np.all(lane == 2) and pos[0] > 100.0  # it drives at (at most) its own speed
    assert speed.max() <= 8.0 + 1e-9 and speed.mean() > 7.0


# ---------------------------------------------------------------------------------------
# Reception
# ---------------------------------------------------------------------------------------

def spy_reads(monkeypatch) -> list[tuple[int, dict, int | None]]:
    """Record (step, copy of the held rows, the row read) of every read_row call."""
    reads = []
    original = reference.read_row

    def spy(held, x, k, dt, max_age):
        b = original(held, x, k, dt, max_age)
        reads.append((k, dict(held), b))
        return b

    monkeypatch.setattr(reference, "read_row", spy)
    return reads


def test_what_a_vehicle_reads_is_never_fresher_than_the_latency_nor_older_than_max_age(
        monkeypatch):
    reads = spy_reads(monkeypatch)
    spec = spec_of({"detection.latency": 2.0, "detection.loss": 0.5,
                    "detection.max_age": 3.0})
    rec = run_reference(spec, SEED)
    r, dt = Reception.of(spec), spec.sim.dt
    assert r.delay == 8
    every = round(spec.detection.period / dt)
    expired = 0
    for k, held, b in reads:
        for row, k_u in held.values():
            assert k - k_u >= r.delay and k_u % every == 0
        if b is not None:
            assert held[b][0].valid and (k - held[b][1]) * dt <= 3.0 + 1e-9
        elif any(row.valid for row, _ in held.values()):
            expired += 1
    assert sum(b is not None for _, _, b in reads) > 100
    assert expired > 0  # some held rows were too old to be read
    assert np.sum(rec.lane_changes["reason"] == L.REASON_DOWNSTREAM) > 0


def test_with_loss_one_nobody_ever_holds_a_row(monkeypatch):
    reads = spy_reads(monkeypatch)
    spec = spec_of({"detection.loss": 1.0}, scenario="mandatory")
    rec = run_reference(spec, SEED)
    assert reads and all(not held and b is None for _, held, b in reads)
    assert np.sum(rec.lane_changes["reason"] == L.REASON_DOWNSTREAM) == 0


def spy_losses(monkeypatch) -> dict[tuple[int, int], bool]:
    """Record {(vehicle id, update number): lost} of every delivery."""
    out = {}
    original = reference.receive

    def spy(veh, rows, k_u, u, r, seed):
        before = dict(veh.held)
        original(veh, rows, k_u, u, r, seed)
        out[(veh.vid, u)] = veh.held == before and bool(rows)
        if r.burst == math.inf and r.range == math.inf and not r.sidelink:
            assert out[(veh.vid, u)] == (reference.uniform_py(
                seed, reference.STREAM_V2X, veh.vid, 64 * u) < r.loss)

    monkeypatch.setattr(reference, "receive", spy)
    return out


def test_the_reception_draws_depend_only_on_seed_vehicle_update_and_blockage(monkeypatch):
    noise = {}
    original = reference.normal_py

    def spy(seed, stream, i, k):
        value = original(seed, stream, i, k)
        if stream == reference.STREAM_ACCEL:
            assert noise.setdefault((i, k), value) == value
        return value

    monkeypatch.setattr(reference, "normal_py", spy)
    lost = {}
    recs = {}
    for loss in (0.2, 0.6):
        with pytest.MonkeyPatch.context() as mp:
            lost[loss] = spy_losses(mp)
            recs[loss] = run_reference(spec_of({"detection.loss": loss}), SEED)
    a, b = recs[0.2].arrivals, recs[0.6].arrivals
    for name in ("times", "lanes", "classes", "routes", "desired_speeds"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    both_runs = set(lost[0.2]) & set(lost[0.6])
    assert len(both_runs) > 100
    # one uniform per (vehicle, update): whatever is lost at 0.2 is lost at 0.6 too
    assert all(lost[0.6][key] for key in both_runs if lost[0.2][key])
    assert sum(lost[0.6][key] for key in both_runs) > sum(lost[0.2][key] for key in both_runs)
    # the V2X stream is its own
    assert reference.STREAM_V2X not in (rng.STREAM_ACCEL, rng.STREAM_DETECTION)


def test_uniform_draws():
    u = np.array([reference.uniform_py(7, reference.STREAM_V2X, i, k)
                  for i in range(50) for k in range(200)])
    assert u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.01 and abs(np.mean(u < 0.3) - 0.3) < 0.01
    assert len(np.unique(u)) == u.size
    if hasattr(rng, "uniform_py"):  # the integrated rng's twin must agree
        for i, k in ((0, 0), (3, 64), (12345, 64 * 99 + 5)):
            assert rng.uniform_py(7, 3, i, k) == reference.uniform_py(7, 3, i, k)


def test_gilbert_elliott_losses_have_the_mean_loss_and_burst():
    loss, burst = 0.3, 3.0
    r = Reception(0, loss, burst, math.inf, math.inf, False, frozenset())
    veh = reference.Vehicle(5, L.CAV, L.MAIN)
    lost = [reference.update_lost(veh, r, reference.uniform_py(2, reference.STREAM_V2X, 5,
                                                               64 * u))
            for u in range(40000)]
    assert np.mean(lost) == pytest.approx(loss, abs=0.02)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost, 0])))[::2]  # lengths of bursts
    assert np.mean(runs) == pytest.approx(burst, rel=0.1)
    independent = Reception(0, loss, math.inf, math.inf, math.inf, False, frozenset())
    assert reference.update_lost(veh, independent, 0.29) and not reference.update_lost(
        veh, independent, 0.3)


def test_sidelink_reception_ratio():
    prr = reference.sidelink_prr
    assert prr(0.0) == 1.0 and prr(100.0) == pytest.approx(0.96)
    assert prr(300.0) == pytest.approx(0.69) and prr(500.0) == pytest.approx(0.53)
    assert prr(200.0) == pytest.approx(0.825) and prr(50.0) == pytest.approx(0.98)
    assert prr(2000.0) == 0.53


def row(x_head: float, valid: bool = True) -> Broadcast:
    """A hand-made broadcast row with its head at x_head [m], tail 50 m upstream."""
    return Broadcast(valid, x_head, x_head - 50.0, (10.0, 10.0, 10.0), 0)


def test_the_reading_rule_on_hand_made_rows():
    read, dt = reference.read_row, 0.25
    held = {0: (row(500.0), 40), 1: (row(300.0), 40), 2: (row(800.0), 40)}
    assert read(held, 350.0, 44, dt, math.inf) == 0  # the nearest head downstream
    assert read(held, 100.0, 44, dt, math.inf) == 1
    assert read(held, 799.0, 44, dt, math.inf) == 2
    assert read(held, 900.0, 44, dt, math.inf) == 2  # past every head: the largest
    assert read(held, 800.0, 44, dt, math.inf) == 2  # x_h must be greater than x
    # an invalid row, an old one and a missing one are not usable
    held = {0: (row(500.0, valid=False), 40), 1: (row(300.0), 40), 2: (row(800.0), 0)}
    assert read(held, 350.0, 44, dt, 10.0) == 1  # no usable head downstream: the largest
    assert read(held, 350.0, 44, dt, 11.0) == 2  # (44 - 0) * 0.25 s = 11 s: still usable
    assert read(held, 200.0, 44, dt, 10.0) == 1
    assert read({}, 0.0, 0, dt, math.inf) is None
    assert read({0: (row(500.0, valid=False), 0)}, 0.0, 0, dt, math.inf) is None
    # equal heads: the lower blockage
    held = {1: (row(500.0), 0), 0: (row(500.0), 0)}
    assert read(held, 100.0, 4, dt, math.inf) == 0 and read(held, 600.0, 4, dt,
                                                              math.inf) == 0
    # the information's age: the newest usable row
    held = {0: (row(500.0), 40), 1: (row(300.0), 36), 2: (row(800.0, valid=False), 44)}
    assert reference.information_age(held, 44, dt, math.inf) == 1.0
    assert reference.information_age(held, 44, dt, 0.5) == math.inf
    assert reference.information_age({}, 44, dt, math.inf) == math.inf


def test_range_and_reading_of_a_delivery():
    r = Reception(0, 0.0, math.inf, 300.0, math.inf, False, frozenset({L.CAV}))
    rows = [row(600.0), row(900.0), Broadcast(False)]
    veh = reference.Vehicle(3, L.CAV, L.MAIN, x=300.0)
    reference.receive(veh, rows, 8, 2, r, SEED)
    assert set(veh.held) == {0, 2} and veh.held[0] == (rows[0], 8)  # 550 - 300 <= 300 m
    veh.x = 200.0
    reference.receive(veh, [Broadcast(False), row(900.0), row(700.0)], 12, 3, r, SEED)
    # an invalid row is received in range or not; the valid ones are out of range now
    assert not veh.held[0][0].valid and veh.held[0][1] == 12 and 1 not in veh.held
    assert veh.held[2] == (rows[2], 8)


@pytest.mark.parametrize("scenario, preset, settings", [
    ("discretionary", "paper", {"detection.period": 0.25}),
    ("discretionary", "realistic", {}),
    ("lane-closure", "paper", {"incident": "none", "detection.period": 0.25}),
])
def test_the_ideal_single_blockage_on_the_per_vehicle_path_equals_the_shared_one(
        scenario, preset, settings):
    # every period a shared update reaches every reader at once; a vehicle inserted
    # between two updates holds nothing until the next one, so the two paths agree when
    # an update comes every step (period = dt) or before a new vehicle may change lanes
    # (realistic: insert_hold 3 s >= period 1 s)
    spec = spec_of(settings, scenario=scenario, preset=preset, horizon=90.0)
    shared = _Run(spec, SEED, 4)
    assert shared.reception is None
    per_vehicle = _Run(spec, SEED, 4, per_vehicle=True)
    a, b = shared.run(), per_vehicle.run()
    assert_same(a, b)
    assert np.sum(a.lane_changes["reason"] == L.REASON_DOWNSTREAM) > 0


def test_an_incident_and_a_closure_are_two_blockages():
    spec = spec_of({"incident": "stopped"}, scenario="lane-closure")
    run = _Run(spec, SEED, 4)
    assert run.blockages == run.incidents + list(spec.road.closures)
    assert len(run.blockages) == 2 and run.reception is not None
    one = _Run(spec_of({"incident": "none"}, scenario="lane-closure"), SEED, 4)
    assert one.blockages == list(spec.road.closures) and one.reception is None


# ---------------------------------------------------------------------------------------
# Parity with the engine
# ---------------------------------------------------------------------------------------

def engine_takes_v2x() -> bool:
    """Whether the compiled kernel takes the V2X arguments (its ``v2x`` parameter)."""
    from neolane.engine import kernel

    return "v2x" in inspect.signature(kernel.simulate_run.py_func).parameters


needs_v2x_engine = pytest.mark.skipif(
    not engine_takes_v2x(),
    reason="the engine does not take incidents with a lifetime or V2X reception yet "
           "(no v2x argument of neolane.engine.kernel.simulate_run)")

PARITY_CASES = {
    "incident-end": ("discretionary", {"incident.end": 40.0}),
    "incident-start": ("discretionary", {"incident.start": 30.0}),
    "two-incidents": ("discretionary", {"incident.extra": [
        {"kind": "stopped", "lane": 1, "pos": 400.0, "start": 10.0, "end": 60.0}]}),
    "latency-2s": ("mandatory", {"detection.latency": 2.0}),
    "loss-0.3": ("discretionary", {"detection.loss": 0.3}),
    "loss-0.3-burst-3": ("mandatory", {"detection.loss": 0.3, "detection.burst": 3.0}),
    "range-300m": ("discretionary", {"detection.range": 300.0}),
    "sidelink": ("discretionary", {"detection.profile": "sidelink"}),
    "cellular": ("mandatory", {"detection.profile": "cellular"}),
}
"""name -> (scenario, settings) of the engine-parity runs."""
PARITY_RUNS = [(name, "paper") for name in PARITY_CASES] + [
    (name, "realistic") for name in ("incident-end", "two-incidents", "loss-0.3-burst-3",
                                     "sidelink")]


@needs_v2x_engine
@pytest.mark.parametrize("case, preset", PARITY_RUNS,
                         ids=[f"{c}-{p}" for c, p in PARITY_RUNS])
def test_engine_equals_reference_with_v2x(case, preset):
    scenario, settings = PARITY_CASES[case]
    spec = spec_of(settings, scenario=scenario, preset=preset)
    eng, _ = both(spec, SEED)
    lc = eng.lane_changes
    assert len(lc["time"]) > 0
    ids = set(eng.fcd["id"][eng.fcd["class"] == L.INCIDENT].tolist())
    if case == "two-incidents":
        assert ids == {0, len(eng.arrivals) + 1}
    if case in ("incident-end", "incident-start"):
        t = eng.fcd["time"][eng.fcd["id"] == 0]
        assert 0.0 < t.min() or t.max() < spec.sim.horizon
    if case not in ("incident-end", "incident-start", "two-incidents"):
        assert np.sum(lc["reason"] == L.REASON_DOWNSTREAM) + np.sum(
            lc["reason"] == L.REASON_MANDATORY) > 0
