"""The SUMO backend with incidents that appear and clear, several incidents and the V2X
reception of the broadcast (docs/model.md, "Incidents with a lifetime", "V2X reception";
backends.sumo.incidents, backends.sumo.v2x).

In SUMO (skipped without libsumo; short runs, one at a time): a cleared incident's place is
free and its lane's speed recovers; two incidents are both rows of the broadcast table; a
run reproduces by seed; the mean speed is close to the engine's on a V2X case. Without
SUMO (decide_lane_changes on a hand-made state): a CAV farther than detection.range
upstream of the queue tail holds no row, one within it does, a human none.
"""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

from neolane import scenarios
from neolane.backends import sumo as sb
from neolane.codes import CAV, HUMAN, INCIDENT, MAIN
from neolane.controller.broadcast import BC_TAIL, BC_VALID, empty_broadcast
from neolane.controller.record import run_record
from neolane.engine import simulate
from neolane.metrics import run_metrics
from neolane.settings import ParamError, drivers
from neolane.settings.spec import ExtraIncident

POS = 1500.0
"""The discretionary task's stopped incident [m] (lane 0)."""
needs_sumo = pytest.mark.skipif(importlib.util.find_spec("libsumo") is None,
                                reason="needs libsumo (the sumo extra)")


def _spec(horizon=300.0, penetration=0.5, inflow=800.0, **sections):
    """Discretionary, stopped incident, inflow [veh/h/lane], noise off, NEO CAVs;
    sections: {section: {field: value}} replaced."""
    spec = scenarios.build("discretionary", "stopped", inflow=inflow)
    spec = spec.replace(idm=dataclasses.replace(spec.idm, accel_noise=0.0),
                        sim=dataclasses.replace(spec.sim, horizon=horizon),
                        cav=drivers.MODELS["neo"],
                        demand=dataclasses.replace(spec.demand, penetration=penetration))
    for section, fields in sections.items():
        spec = spec.replace(**{section: getattr(spec, section).replace(**fields)})
    return spec


CLEARS = dict(incident={"end": 120.0}, detection={"latency": 1.0, "loss": 0.2})
"""The incident clears at 120 s; the broadcast arrives 1 s late, a fifth of it lost."""


def test_reception_range_at_the_decision():
    """range 200 m, the queue tail at 1490 m: a CAV 140 m upstream of it receives the
    update of step 0 (valid, its tail), one 290 m upstream holds nothing, and a human
    (who does not read the broadcast) nothing either, within range or not."""
    spec = _spec(detection={"range": 200.0})
    rows = [(0, POS, 0.0, INCIDENT), (0, POS - 10.0, 0.0, HUMAN), (1, POS - 150.0, 20.0, CAV),
            (1, POS - 300.0, 20.0, CAV), (2, POS - 150.0, 20.0, HUMAN)]
    n = len(rows)
    rx = sb.Reception.of(spec, run_record(spec), n)
    assert rx is not None
    sb.decide_lane_changes(spec, list(range(n)), [r[0] for r in rows], [r[1] for r in rows],
                        [r[2] for r in rows], [r[3] for r in rows], [MAIN] * n, [0.0] * n,
                        t=0.0, step=0, broadcast=empty_broadcast(spec.road.n_lanes),
                        reception=rx)
    _, _, held, held_at, _ = rx.arrays
    assert held_at[2, 0] == 0 and held[2, 0, BC_VALID] == 1.0
    assert held[2, 0, BC_TAIL] == POS - 10.0
    assert held_at[3, 0] == -1 and held_at[1, 0] == -1 and held_at[4, 0] == -1
    assert rx.held_rows(2, 0)[0]["usable"] and rx.held_rows(3, 0) == [None]


def test_ideal_reception_forced_equals_the_shared_broadcast():
    """One incident, ideal reception forced onto the reception path (Reception.of(...,
    force=True)): the same decisions as with the shared broadcast over a few update steps,
    and every reading CAV holds the shared vector."""
    spec = _spec()
    rows = [(0, POS, 0.0, INCIDENT), (0, POS - 10.0, 0.0, HUMAN), (0, POS - 80.0, 15.0, CAV),
            (1, POS - 150.0, 20.0, CAV), (0, POS - 400.0, 20.0, CAV), (2, 600.0, 20.0, CAV)]
    n = len(rows)
    shared = empty_broadcast(spec.road.n_lanes)
    rx = sb.Reception.of(spec, run_record(spec), n, force=True)
    for step in (0, 4, 8):
        args = (spec, list(range(n)), [r[0] for r in rows], [r[1] for r in rows],
                [r[2] for r in rows], [r[3] for r in rows], [MAIN] * n, [0.0] * n)
        kw = dict(t=step * spec.sim.dt, step=step, seed=5)
        a = sb.decide_lane_changes(*args, broadcast=shared, **kw)
        b = sb.decide_lane_changes(*args, broadcast=empty_broadcast(spec.road.n_lanes),
                                   reception=rx, **kw)
        assert a == b
        held, held_at = rx.arrays[2], rx.arrays[3]
        for i in (2, 3, 4, 5):
            assert held_at[i, 0] == step and np.array_equal(held[i, 0], shared)


@pytest.fixture(scope="module")
def clears():
    """One recorded 300 s run, seed 3, 1500 veh/h/lane (a queue forms): the incident
    clears at 120 s (CLEARS)."""
    spec = _spec(inflow=1500.0, **CLEARS)
    return spec, sb.run_one(spec, 3, record=True)


@needs_sumo
@pytest.mark.slow
def test_an_incident_that_clears(clears):
    """The incident is on the road until 120 s, never after (removed at the state of 120
    s); a queue stood behind it (lane 0 within 50 m before it: mean speed below 8 m/s in
    the last minute); from 150 s nobody is slower than 5 m/s within 20 m of its place,
    and in the last minute lane 0's speed within 200 m of it is back to 90% of lane 2's."""
    spec, run = clears
    end = spec.incident.end
    fcd = [r for r in run["fcd"] if r[1] != sb.INCIDENT_ID]
    inc_t = [r[0] for r in run["fcd"] if r[1] == sb.INCIDENT_ID]
    assert min(inc_t) == 0.0 and max(inc_t) == end - spec.sim.dt

    def speeds(t0, lane, x0, x1, t1=end):
        return np.array([v for t, _, ln, x, v in fcd if t0 <= t < t1 and ln == lane
                         and x0 <= x < x1])
    before = speeds(end - 60.0, 0, POS - 50.0, POS)
    assert before.size and before.mean() < 8.0, before.mean()
    after = speeds(end + 30.0, 0, POS - 20.0, POS + 20.0, t1=1e9)
    assert after.size and after.min() > 5.0, after.min()
    late = speeds(240.0, 0, POS - 200.0, POS + 200.0, t1=1e9)
    free = speeds(240.0, 2, POS - 200.0, POS + 200.0, t1=1e9)
    assert late.mean() > 0.9 * free.mean(), (late.mean(), free.mean())


@needs_sumo
@pytest.mark.slow
def test_same_seed_same_result(clears):
    spec, run = clears
    again = sb.run_one(spec, 3, record=True)
    assert np.array_equal(run["metrics"], again["metrics"])
    assert run["fcd"] == again["fcd"]
    assert run["controller"].lane_change_log == again["controller"].lane_change_log


@needs_sumo
@pytest.mark.slow
def test_two_incidents_both_in_the_broadcast_table():
    """A second stopped vehicle in lane 2 at 1000 m from 30 s: both are valid rows of the
    broadcast table at the end (heads at their places, noise off), it appears at 30 s at
    its place (SUMO inserts it once no vehicle of its lane is within idm.length + s0), and
    every CAV upstream of both (inserted before the last delivery) holds both rows."""
    spec = _spec(horizon=120.0, incident={"extra": (
        ExtraIncident("stopped", 2, 1000.0, None, 30.0, None),)})
    run = sb.run_one(spec, 2, record=True)
    ctl = run["controller"]
    rows = ctl.reception.rows()
    assert [r["valid"] for r in rows] == [True, True]
    assert [r["x_head"] for r in rows] == [POS, 1000.0]
    second = [(t, lane, x, v) for t, vid, lane, x, v in run["fcd"] if vid == sb.incident_id(1)]
    assert 30.0 <= second[0][0] < 35.0 and {r[1:] for r in second} == {(2, 1000.0, 0.0)}
    step = int(round(spec.sim.horizon / spec.sim.dt))
    ids, _, xs, _ = ctl.state
    upstream = [int(i) for i, x in zip(ids, xs) if ctl.cls[i] == CAV and 200.0 < x < 900.0]
    assert upstream
    assert all(all(h is not None and h["usable"] for h in ctl.reception.held_rows(i, step))
               for i in upstream)


@needs_sumo
@pytest.mark.slow
def test_v2x_speed_close_to_engine():
    """The clearing incident with the late, lossy broadcast (CLEARS), 3 seeds: SUMO's mean
    average speed within 3% of the engine's (the human-only comparison's tolerance,
    tests/test_sumo.py)."""
    spec = _spec(**CLEARS)
    seeds = [1, 2, 3]
    sumo = np.mean([run_metrics(r, 3)["avg_speed_all"] for r in sb.run_sumo(spec, seeds)])
    eng = np.mean([run_metrics(r, 3)["avg_speed_all"]
                   for r in simulate([spec] * len(seeds), seeds)])
    assert abs(sumo - eng) / eng < 0.03, (sumo, eng)


def test_reception_path_needs_a_reception():
    """A spec on the reception path with only a shared broadcast vector: a one-line
    ParamError naming ``reception``."""
    spec = _spec(detection={"loss": 0.5})
    with pytest.raises(ParamError, match=r"^reception: the spec takes the per-vehicle"):
        sb.decide_lane_changes(spec, [0], [0], [POS], [0.0], [INCIDENT], [MAIN], [0.0],
                               t=0.0, broadcast=empty_broadcast(spec.road.n_lanes))
