"""SUMO on the corridor roads (issue 24): the networks of backends.sumo_network have the
lanes the geometry says, and SUMO's own LC2013 run on them (validation.lc_yardstick's
native run) keeps every vehicle on a lane that exists at its position, sends routed
vehicles out at their own off-ramp and no vehicle into a closure. The SUMO backend with
our controller (neolane.backends.sumo, skipped without libsumo) does the same, conserves
vehicles, never teleports one, counts the corridor metrics as the engine's rules say,
repeats itself for a seed and agrees with the engine on speed."""

import dataclasses
import math
import xml.etree.ElementTree as ET
from collections import Counter

import numpy as np
import pytest

from neolane import layout as L
from neolane.settings.geometry import Closure, Geometry

sumolib = pytest.importorskip("sumolib")

from validation import lc_corridor as c  # noqa: E402
from validation import lc_yardstick as y  # noqa: E402

HORIZON = 240.0
SEED = 1


def _spec(scenario, inflow=1000.0, horizon=HORIZON, ramp_inflow=None):
    return c.case_spec(y.base_point(scenario, "none", inflow, horizon), SEED, ramp_inflow)


def _network(spec):
    from neolane.backends.sumo_network import build_network
    from neolane.settings import ParamError

    try:
        return build_network(spec)
    except ParamError as e:
        pytest.skip(str(e))


def _middle_closure():
    spec = _spec("lane-closure")
    return spec.replace(road=dataclasses.replace(spec.road,
                                                 closures=(Closure(1, 1200.0, 1600.0),)))


ROADS = {"onramp": lambda: _spec("onramp"), "lane-closure": lambda: _spec("lane-closure"),
         "corridor": lambda: _spec("corridor"), "middle-closure": _middle_closure}


@pytest.mark.parametrize("road", list(ROADS))
def test_network_has_the_geometrys_lanes(road):
    """Per main edge: as many lanes as the lanes that exist along it (a closed lane
    between open ones kept, disallowed), the lengths summing to the road's; each main
    lane connected to itself on the next edge, a lane that ends connected nowhere, each
    off-ramp fed by its lane."""
    from neolane import sumo_names as names

    spec = ROADS[road]()
    geo = Geometry.of(spec)
    lay = names.layout(geo)
    root = ET.parse(_network(spec)).getroot()
    edges = {e.get("id"): e for e in root.iter("edge") if e.get("function") != "internal"}
    assert sum(float(edges[e.id].find("lane").get("length")) for e in lay.main) == \
        pytest.approx(geo.length)
    for e in lay.main:
        lanes = edges[e.id].findall("lane")
        assert len(lanes) == e.n_lanes
        mid = (e.start + e.end) / 2
        there = [ln for ln in range(geo.n_lanes) if geo.exists(ln, mid)]
        assert [e.lane0 + i for i, lane in enumerate(lanes)
                if lane.get("disallow") != "all"] == there
    links = Counter((k.get("from"), int(k.get("fromLane")), k.get("to"), int(k.get("toLane")))
                    for k in root.iter("connection"))
    for a, b in zip(lay.main[:-1], lay.main[1:]):
        onwards = Counter(k[1] for k in links if k[0] == a.id and k[2] == b.id)
        for ln in a.lanes():
            want = int(a.open(ln) and b.open(ln))  # a lane that ends: no link onwards
            assert onwards[ln - a.lane0] == want
            if want:
                assert links[(a.id, ln - a.lane0, b.id, ln - b.lane0)] == 1
    for (edge, after, lane), (pos, q, _) in zip(lay.offramps, geo.offramps):
        src = lay.main[after]
        assert lane == q and src.end == pos
        assert links[(src.id, q - src.lane0, edge, 0)] == 1
    for edge, k in lay.onramps:
        assert lay.main[k].lane0 == 0
        assert links[(edge, 0, lay.main[k].id, 0)] == 1


def test_the_papers_road_keeps_its_edges():
    from neolane import scenarios
    from neolane.sumo_names import road_layout

    for name in ("mandatory", "discretionary"):
        spec = scenarios.build(name)
        lay = road_layout(spec)
        edges = [("main", 0.0)] + ([("main2", spec.road.ramp_pos)] if name == "mandatory" else [])
        assert [(e.id, e.start) for e in lay.main] == edges
        assert all(e.lane0 == 0 and e.n_lanes == 3 and not e.closed for e in lay.main)
        assert [r[0] for r in lay.offramps] == (["ramp"] if name == "mandatory" else [])


@pytest.fixture(scope="module", params=["onramp", "lane-closure", "corridor"])
def native(request):
    spec = _spec(request.param, inflow=1400.0 if request.param == "lane-closure" else 1000.0,
                 horizon=HORIZON if request.param != "corridor" else 600.0)
    if request.param == "lane-closure":
        _network(spec)
    s = y.sumo_native(spec, SEED, float(spec.sim.horizon), depart_speed="desired",
                      fcd_period=c.FCD_PERIOD)
    return request.param, spec, s


def test_sumo_vehicles_only_on_lanes_that_exist(native):
    name, spec, s = native
    geo = Geometry.of(spec)
    f = s["fcd"]
    assert f["pos"].size > 1000
    assert c.off_road_rows(f, geo) == 0
    lanes = set(f["lane"].tolist())
    assert lanes == set(range(geo.n_lanes))  # every lane used, the acceleration lane too
    lc = s["lane_changes"]
    assert lc["id"].size > 0 and np.all(np.abs(lc["to"] - lc["from"]) == 1)
    assert c.off_road_rows({"lane": lc["to"], "pos": lc["pos"]}, geo) == 0
    if geo.onramps:  # on-ramp vehicles enter at the start of the acceleration lane
        n_main = len(geo.entrances) - len(geo.onramps)
        ramp = np.nonzero(np.asarray(s["arrivals"].lanes) >= n_main)[0] + 1
        first = {}
        for t, i, ln, x in zip(f["time"], f["id"], f["lane"], f["pos"]):
            if i in first and first[i][0] <= t:
                continue
            first[i] = (t, ln, x)
        seen = [(i, *first[i]) for i in ramp if i in first]
        merged = {(int(i), int(b)) for i, a, b in zip(lc["id"], lc["from"], lc["to"]) if a == 0}
        # first seen in the acceleration lane, or (FCD every second) just merged out of it
        assert seen and all(ln == 0 or (int(i), int(ln)) in merged for i, _, ln, _ in seen)
        starts = {r.pos for r in geo.onramps}
        assert all(any(0.0 <= x - p < 25.0 for p in starts) for _, _, _, x in seen)


def test_routed_sumo_vehicles_leave_at_their_off_ramp(native):
    name, spec, s = native
    geo = Geometry.of(spec)
    assert c.wrong_exits(s["exits"], s["arrivals"], spec) == 0
    if geo.offramps and name == "corridor":
        edges = Counter(s["exits"].values())
        assert edges["ramp"] > 0 and edges["ramp2"] > 0


def test_no_sumo_vehicle_inside_a_closure(native):
    name, spec, s = native
    f = s["fcd"]
    for cl in Geometry.of(spec).closures:
        inside = (f["lane"] == cl.lane) & (f["pos"] > cl.start) & (f["pos"] < cl.end)
        assert not inside.any()


def test_measurements_on_hand_made_rows():
    """The discharge detector counts each crossing once in queued intervals only; the
    lane-end waits count each vehicle once per cause."""
    geo = Geometry.of(_spec("lane-closure"))
    x_b = 1200.0
    rows = []  # (t, id, lane, pos, speed)
    for k in range(40):  # a vehicle crossing x_b + 200 m every 3 s from t = 120 s
        t0 = 120.0 + 3.0 * k
        rows += [(t0, 10 + k, 1, x_b + 199.0, 10.0), (t0 + 1.0, 10 + k, 1, x_b + 201.0, 10.0)]
    for t in np.arange(120.0, 240.0, 1.0):  # slow traffic at the queue detector until 180 s
        rows.append((t, 5, 2, x_b - c.UPSTREAM, 3.0 if t < 180.0 else 15.0))
    rows += [(200.0, 1, 0, 1198.5, 0.5), (201.0, 1, 0, 1198.5, 0.0),  # waits at the closure
             (200.0, 2, 0, 1190.0, 0.5),  # 10 m before the end: not by neolane's rule
             (200.0, 3, 0, 1000.0, 15.0)]  # in the closed lane, upstream
    fcd = {k: np.array([r[i] for r in rows]) for i, k in
           enumerate(("time", "id", "lane", "pos", "speed"))}
    d = c.discharge_flow(fcd, x_b, 240.0, 20.0)
    assert d["intervals"] == 2 and d["queued"] == 1
    assert d["discharge"] == pytest.approx(20 * 60.0)  # 20 crossings in [120, 180) s
    w = c.lane_end_waits(fcd, geo, 3.0)
    assert (w["closure_stops"], w["onramp_stops"], w["closed_lane_vehicles"]) == (1, 0, 3)
    assert w["end_wait_time"] == pytest.approx(2 * c.FCD_PERIOD)
    assert c.lane_end_waits(fcd, geo, c.NEAR_END)["closure_stops"] == 2
    assert c.closest_to_end(fcd, geo) == pytest.approx(1.5)


def test_the_yardstick_runs_sumo_on_a_corridor_road(tmp_path):
    out = tmp_path / "c.md"
    assert c.main(["--cases", "lane-closure", "--seeds", "1", "--horizon", "300",
                   "--out", str(out)]) == 0
    text = out.read_text()
    assert "closure at 1200 m" in text and "SUMO LC2013" in text
    assert "Checks that failed" not in text


# -- the SUMO backend with our controller (neolane.backends.sumo) on the corridor roads ----

CONTROLLER_RUNS = {"onramp": ("onramp", 180.0, {}), "lane-closure": ("lane-closure", 180.0, {}),
                   "corridor": ("corridor", 480.0, {}),
                   "onramp-dense": ("onramp", 180.0, {"inflow": 1900.0})}
"""The recorded runs: scenario, horizon [s] (the corridor's long enough for vehicles from
x = 0 to reach its second off-ramp, 7500 m), settings (onramp-dense: above the merge's
capacity, so that on-ramp vehicles wait at the end of the acceleration lane)."""


def _controller_spec(scenario, horizon, **settings):
    from neolane import scenarios

    spec = scenarios.build(scenario, model="neo", penetration=0.2, **settings)
    return spec.replace(idm=dataclasses.replace(spec.idm, accel_noise=0.0),
                        sim=dataclasses.replace(spec.sim, horizon=horizon))


@pytest.fixture(scope="module", params=list(CONTROLLER_RUNS))
def controlled(request):
    """A recorded run of the SUMO backend (our controller, the engine's insertion), NEO
    CAVs at 20%, noise off."""
    pytest.importorskip("libsumo")
    from neolane.backends import sumo as sb

    scenario, horizon, settings = CONTROLLER_RUNS[request.param]
    spec = _controller_spec(scenario, horizon, **settings)
    return request.param, spec, sb.run_one(spec, SEED, record=True)


def _rows(run):
    """The recorded rows as arrays: time [s], id, lane, x [m], v [m/s]."""
    t, vid, lane, x, v = zip(*run["fcd"])
    return (np.asarray(t), np.asarray(vid), np.asarray(lane), np.asarray(x), np.asarray(v))


def test_controller_vehicles_on_lanes_that_exist(controlled):
    """Every recorded (lane, x) of the SUMO backend lies in a stretch of its lane (closed
    at its end, where a vehicle waits: docs/model.md, "Corridor roads"), every lane is
    used, and every lane change is to a neighbouring lane that exists there."""
    name, spec, run = controlled
    geo = Geometry.of(spec)
    t, vid, lane, x, v = _rows(run)
    assert x.size > 1000
    inside = np.zeros(x.size, bool)
    for ln, a, b in geo.stretches:
        inside |= (lane == ln) & (x >= a) & ((x <= b) | (b >= geo.length))
    assert inside.all(), list(zip(lane[~inside][:5], x[~inside][:5]))
    assert set(lane.tolist()) == set(range(geo.n_lanes))
    log = run["controller"].lane_change_log
    assert len(log) > 20
    for _, _, a, b, xc in log:
        assert abs(a - b) == 1 and geo.stretch(b, xc) is not None, (a, b, xc)


def test_controller_vehicles_conserved_and_never_teleported(controlled):
    """Entered = left at the road end + left at an off-ramp + on the road at the end;
    released = entered + waiting; no vehicle jumps (at most v0 dt + 1 mm per step, at
    most one lane per step), no overlap within a lane, no SUMO collision."""
    name, spec, run = controlled
    raw, ctl = run["metrics"], run["controller"]
    ids = ctl.state[0]
    on_road = int(np.sum(ids != 0))
    per = lambda col: raw[col] + raw[L.N_PER_CLASS + col]  # noqa: E731
    assert per(L.ENTERED) == per(L.EXITED_END) + len(ctl.exit_ramps) + on_road
    assert raw[L.RELEASED] == per(L.ENTERED) + raw[L.WAITING]
    assert len(ctl.exit_ramps) == per(L.EXITED_RAMP)
    t, vid, lane, x, v = _rows(run)
    order = np.lexsort((t, vid))
    same = vid[order][1:] == vid[order][:-1]
    dx = np.diff(x[order])[same]
    assert np.all(dx >= -1e-9) and np.all(dx <= spec.idm.v0 * spec.sim.dt + 1e-3)
    assert np.all(np.abs(np.diff(lane[order])[same]) <= 1)
    key = np.lexsort((x, lane, t))
    gap = np.diff(x[key]) - spec.idm.length
    same_lane = (np.diff(t[key]) == 0) & (np.diff(lane[key]) == 0)
    assert np.all(gap[same_lane] >= 0.0)
    assert raw[L.GUARD] == 0


def test_controller_entrances_and_corridor_counts(controlled):
    """Each arrival enters at its own entrance (lane, position), on-ramp arrivals count
    in onramp_entered, and the lane-end waits are those of the recorded states (the
    rule of docs/model.md, counted once per vehicle and cause)."""
    from neolane.layout import END_ZONE, SLOW_SPEED

    name, spec, run = controlled
    geo = Geometry.of(spec)
    arr, raw = run["arrivals"], run["metrics"]
    t, vid, lane, x, v = _rows(run)
    first = {}
    for k in np.lexsort((t,))[::-1]:
        first[vid[k]] = (lane[k], x[k])
    n_onramp = 0
    for name_, *_ in run["inserted"]:
        k = int(name_[1:]) - 1
        ln, pos = geo.entrances[int(arr.lanes[k])]
        if ln < geo.aux:
            n_onramp += 1
        lane0, x0 = first[name_]
        assert lane0 == ln and 0.0 <= x0 - pos <= spec.idm.v0 * spec.sim.dt + 1e-6
    per = lambda col: raw[col] + raw[L.N_PER_CLASS + col]  # noqa: E731
    assert per(L.ONRAMP_ENTERED) == n_onramp and (n_onramp > 0) == bool(geo.onramps)
    ends = np.array([geo.lane_end(int(a), float(b)) if geo.stretch(int(a), float(b))
                     else math.inf for a, b in zip(lane, x)])
    # a state at a lane's very end: the stretch that ends there (closed at its end)
    for ln, a, b in geo.stretches:
        ends[(lane == ln) & (x == b) & (b < geo.length)] = b
    waits = (x >= ends - spec.idm.s0 - END_ZONE) & (v < SLOW_SPEED) & (t > 0)
    waits &= np.array([r != "incident" for r in vid])
    onramp = waits & (lane < geo.aux)
    closure = waits & (lane >= geo.aux)
    assert per(L.ONRAMP_STOPS) == len(set(vid[onramp].tolist()))
    assert per(L.CLOSURE_STOPS) == len(set(vid[closure].tolist()))
    inserted_now = {(n, tt) for n, tt, *_ in run["inserted"]}
    n_wait = sum(1 for n, tt in zip(vid[waits], t[waits]) if (n, tt) not in inserted_now)
    assert per(L.END_WAIT_TIME) == pytest.approx(n_wait * spec.sim.dt)
    if name == "onramp-dense":  # waiting at the lane end, at most at its end
        assert per(L.ONRAMP_STOPS) > 0
        end = geo.onramps[0].pos + geo.onramps[0].length
        assert np.any((lane == 0) & (x == end) & (v == 0.0))


def test_controller_routed_vehicles_leave_at_their_off_ramp(controlled):
    """A vehicle seen on an off-ramp edge is a routed one of that off-ramp, that was in
    the off-ramp's lane when it left; a failed one never takes an off-ramp; on the
    corridor both off-ramps are used."""
    name, spec, run = controlled
    geo = Geometry.of(spec)
    arr, ctl = run["arrivals"], run["controller"]
    assert not set(ctl.exit_ramps) & set(ctl.failed_ids)
    last = {}
    for tt, n, ln, xx, _ in run["fcd"]:
        last[n] = (ln, xx)
    for n, ramp in ctl.exit_ramps.items():
        k = int(n[1:]) - 1
        assert arr.routes[k] == L.RAMP and arr.ramps[k] == ramp
        pos, lane, _ = geo.offramps[ramp]
        assert last[n][0] == lane and last[n][1] >= pos - spec.road.fail_offset
    if name == "corridor":
        assert set(ctl.exit_ramps.values()) == {0, 1}
        assert sum(ctl.failed) + len(ctl.exit_ramps) > 0


def test_controller_same_seed_same_result():
    pytest.importorskip("libsumo")
    from neolane.backends import sumo as sb

    spec = _controller_spec("onramp", 90.0)
    a, b = sb.run_sumo(spec, [SEED, SEED])
    assert np.array_equal(a, b)


def test_controller_speed_close_to_engine():
    """Cross-validation in small (docs/validation.md, the corridor roads): lane-closure,
    human-only, 240 s, noise off, 2 seeds: the mean average speeds agree within 3%."""
    pytest.importorskip("libsumo")
    from neolane import scenarios
    from neolane.backends import sumo as sb
    from neolane.engine import simulate
    from neolane.metrics import run_metrics

    spec = scenarios.build("lane-closure")
    spec = spec.replace(idm=dataclasses.replace(spec.idm, accel_noise=0.0),
                        sim=dataclasses.replace(spec.sim, horizon=240.0))
    seeds = [1, 2]
    n = spec.road.n_lanes
    sumo = np.mean([run_metrics(r, n)["avg_speed_all"] for r in sb.run_sumo(spec, seeds)])
    eng = np.mean([run_metrics(r, n)["avg_speed_all"]
                   for r in simulate([spec] * len(seeds), seeds)])
    assert abs(sumo - eng) / eng < 0.03, (sumo, eng)


def test_decide_lane_changes_on_a_corridor_road():
    """The decision step on a state given by hand, with the onramp road's geometry: a
    vehicle 40 m before the end of the acceleration lane (lane 0) with lane 1 free asks
    for lane 1; one in lane 1 with free road stays (the acceleration lane's mandatory
    headway keeps it out); at 500 m a routed corridor vehicle in lane 2 asks for lane 1
    when its off-ramp is the one at 3000 m (reached from lane 1), not when it is the one
    at 7500 m."""
    from neolane import scenarios
    from neolane.backends.sumo import decide_lane_changes
    from neolane.codes import HUMAN, MAIN, RAMP

    spec = scenarios.build("onramp")
    out = decide_lane_changes(spec, [1, 2], [0, 1], [1010.0, 600.0], [15.0, 20.0],
                              [0, HUMAN, HUMAN], [MAIN] * 3, [0.0] * 3, t=10.0)
    assert out == [(1, 1)]
    spec = scenarios.build("corridor")
    out = decide_lane_changes(spec, [1], [2], [500.0], [20.0], [0, HUMAN], [MAIN, RAMP],
                              [0.0] * 2, t=10.0, ramps=[0, 0])
    assert out == [(1, 1)]
    out = decide_lane_changes(spec, [1], [2], [500.0], [20.0], [0, HUMAN], [MAIN, RAMP],
                              [0.0] * 2, t=10.0, ramps=[0, 1])  # its off-ramp: 7500 m
    assert out == []
