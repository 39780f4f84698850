"""The lane-change yardstick (validation/lc_yardstick.py): SUMO's own LC2013 run natively
against the engine, and the metric code both share.

Skipped without libsumo / sumolib (the sumo extra). The simulations are short (1 seed,
800 veh/h/lane, 120 s; one 300 s SUMO run for the failure rate), a few seconds in all.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("sumolib")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the validation package
from validation import lc_yardstick as y  # noqa: E402

from neolane import layout as L  # noqa: E402

pytestmark = pytest.mark.slow


def _fcd(rows):
    """rows: (time, id, lane, pos) -> FCD columns."""
    a = np.asarray(rows, float).reshape(-1, 4)
    return {"time": a[:, 0], "id": a[:, 1].astype(int), "lane": a[:, 2].astype(int),
            "pos": a[:, 3]}


def _lc(rows):
    """rows: (time, id, from, to, pos) -> lane-change columns."""
    a = np.asarray(rows, float).reshape(-1, 5)
    return {"time": a[:, 0], "id": a[:, 1].astype(int), "from": a[:, 2].astype(int),
            "to": a[:, 3].astype(int), "pos": a[:, 4]}


# ---------------------------------------------------------------------------------------
# the metric code on hand-made inputs
# ---------------------------------------------------------------------------------------

def test_metrics_hand_checked_reversal_and_rates():
    # vehicle 1: 0 -> 1000 m in 50 s (20 m/s), lane 0, then 1 from t = 1, back to 0 at t = 5
    fcd = [(t, 1, 1 if 1 <= t < 5 else 0, 20.0 * t) for t in np.arange(0, 50.25, 0.25)]
    # vehicle 2: 0 -> 500 m, changes 1 -> 2 at t = 10 and back 2 -> 1 at t = 21 (11 s)
    fcd += [(t, 2, 1, 10.0 * t) for t in np.arange(0, 50.25, 0.25)]
    # the incident vehicle (id 0) is ignored: its rows and its change
    fcd += [(t, 0, 0, 1500.0) for t in range(50)]
    lc = [(1.0, 1, 0, 1, 20.0), (5.0, 1, 1, 0, 100.0),
          (10.0, 2, 1, 2, 300.0), (21.0, 2, 2, 1, 410.0), (3.0, 0, 0, 1, 1500.0)]
    m = y.lc_metrics(_fcd(fcd), _lc(lc), routed_ids=[])
    assert m["vehicles"] == 2
    assert m["km"] == pytest.approx(1.5)
    assert m["changes"] == 4
    assert m["reversed"] == 1  # vehicle 1's 0 -> 1 (undone after 4 s); vehicle 2's after 11 s
    assert m["reversed_share"] == pytest.approx(0.25)
    assert m["lc_per_km"] == pytest.approx(4 / 1.5)
    assert m["lc_per_veh"] == pytest.approx(2.0)
    assert m["early"] == 2 and m["early_per_veh"] == pytest.approx(1.0)  # pos 20, 100 < 250
    assert math.isnan(m["failure_rate"])  # no off-ramp
    # space-mean speed: 1500 m in 2 x 50 s
    assert m["hours"] == pytest.approx(100.0 / 3600.0)
    assert m["mean_speed"] == pytest.approx(15.0)

    # the brief's example alone: 0 -> 1 at t = 1, 1 -> 0 at t = 5: one reversal, share 0.5,
    # 2 changes / distance
    one = y.lc_metrics(_fcd([r for r in fcd if r[1] == 1]), _lc(lc[:2]), routed_ids=[])
    assert (one["reversed"], one["reversed_share"]) == (1, 0.5)
    assert one["lc_per_km"] == pytest.approx(2 / 1.0)


def test_reversal_means_the_next_change_undoes_it_within_10_s():
    fcd = _fcd([(0.0, 7, 0, 0.0), (60.0, 7, 1, 1200.0)])
    # 0 -> 1 -> 2 -> 1: only the 1 -> 2 is undone (by the next change, 2 s later); the
    # unordered rows are sorted by time; exactly 10 s still counts
    lc = _lc([(12.0, 7, 2, 1, 500.0), (2.0, 7, 0, 1, 50.0), (10.0, 7, 1, 2, 400.0),
              (30.0, 7, 1, 0, 700.0), (40.0, 7, 0, 1, 800.0)])
    m = y.lc_metrics(fcd, lc, routed_ids=[])
    assert m["changes"] == 5
    assert m["reversed"] == 2  # 1 -> 2 at 10 (undone at 12), 1 -> 0 at 30 (undone at 40)
    assert m["early"] == 1


def test_vehicles_entering_after_the_demand_ends_are_not_counted():
    fcd = _fcd([(0.0, 1, 0, 0.0), (10.0, 1, 0, 200.0), (10.25, 2, 1, 0.0), (20.0, 2, 0, 195.0)])
    lc = _lc([(5.0, 1, 0, 1, 100.0), (6.0, 1, 1, 0, 120.0), (15.0, 2, 1, 0, 100.0)])
    m = y.lc_metrics(fcd, lc, routed_ids=[], entered_by=10.0)
    assert (m["vehicles"], m["changes"], m["reversed"]) == (1, 2, 1)
    assert m["km"] == pytest.approx(0.2)
    assert y.lc_metrics(fcd, lc, routed_ids=[])["vehicles"] == 2


def test_failure_detection_on_synthetic_trajectories():
    fail_pos = 1890.0
    rows = []
    # 1: routed, reaches lane 0 at 1885 m, passes 1890 m there: not failed
    rows += [(0.0, 1, 1, 1870.0), (0.25, 1, 1, 1880.0), (0.5, 1, 0, 1885.0),
             (0.75, 1, 0, 1895.0)]
    # 2: routed, first row past 1890 m in lane 1, lane 0 only later: failed
    rows += [(0.0, 2, 1, 1880.0), (0.25, 2, 1, 1888.0), (0.5, 2, 1, 1893.0),
             (0.75, 2, 0, 1898.0)]
    # 3: routed, never gets to 1890 m: not counted
    rows += [(0.0, 3, 1, 1400.0), (0.75, 3, 1, 1500.0)]
    # 4: through traffic in lane 2 past 1890 m: not counted
    rows += [(0.0, 4, 2, 1880.0), (0.75, 4, 2, 1900.0)]
    # 0: the incident vehicle, "routed" and past 1890 m in lane 1: ignored
    rows += [(0.0, 0, 1, 1950.0)]
    rng = np.random.default_rng(0)
    rows = [rows[i] for i in rng.permutation(len(rows))]  # any row order
    m = y.lc_metrics(_fcd(rows), _lc([]), routed_ids=[0, 1, 2, 3], fail_pos=fail_pos)
    assert m["routed"] == 3
    assert (m["routed_passed"], m["routed_failed"]) == (2, 1)
    assert m["failure_rate"] == pytest.approx(0.5)
    assert m["changes"] == 0 and math.isnan(m["reversed_share"])


def test_lane_changes_from_fcd():
    fcd = _fcd([(0.5, 1, 1, 10.0), (0.0, 1, 0, 0.0), (1.0, 1, 1, 20.0), (1.5, 1, 0, 30.0),
                (0.0, 2, 2, 0.0), (1.0, 2, 2, 20.0)])
    lc = y.lane_changes_from_fcd(fcd)
    assert lc["id"].tolist() == [1, 1]
    assert list(zip(lc["from"].tolist(), lc["to"].tolist())) == [(0, 1), (1, 0)]
    assert lc["time"].tolist() == [0.5, 1.5] and lc["pos"].tolist() == [10.0, 30.0]


# ---------------------------------------------------------------------------------------
# the two simulators on the same demand (1 seed, 800 veh/h/lane, 120 s)
# ---------------------------------------------------------------------------------------

SEED = 1
CASES = [(c[0], c[2], c[3]) for c in y.CASES]


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def pair(request):
    name, scenario, incident = request.param
    point = y.base_point(scenario, incident, 800.0, 120.0)
    spec, rec = y.engine_recorded(point, SEED)
    t_end = float(rec.metrics[L.T_END])
    sumo = y.sumo_native(spec, SEED, t_end)
    return name, spec, rec, sumo, t_end


def _first_rows(fcd):
    """{id: (time, pos, lane)} of each vehicle's first row."""
    o = np.lexsort((fcd["time"], fcd["id"]))
    ids = fcd["id"][o]
    first = np.ones(ids.size, bool)
    first[1:] = ids[1:] != ids[:-1]
    return {int(i): (float(t), float(x), int(ln)) for i, t, x, ln in
            zip(ids[first], fcd["time"][o][first], fcd["pos"][o][first],
                fcd["lane"][o][first])}


def test_every_arrival_that_entered_is_counted_once(pair):
    name, spec, rec, sumo, t_end = pair
    arr = rec.arrivals
    assert t_end == pytest.approx(120.0)
    # the same schedule on both sides
    assert np.array_equal(arr.times, sumo["arrivals"].times)
    assert np.array_equal(arr.lanes, sumo["arrivals"].lanes)
    assert np.array_equal(arr.routes, sumo["arrivals"].routes)
    due = int(np.sum(arr.times <= t_end + 1e-9))
    assert due == 80  # 800 veh/h/lane * 3 lanes * 120 s / 3600 s/h
    has_incident = spec.incident.kind != "none"
    for side, fcd, entered in (
            ("engine", {k: rec.fcd[k] for k in y.FCD_KEYS},
             rec.metrics[L.HUMAN * L.N_PER_CLASS + L.ENTERED]),
            ("sumo", sumo["fcd"], sumo["stats"]["inserted"] - has_incident)):
        first = _first_rows(fcd)
        counted = {i for i in first if i != 0}
        m = y.lc_metrics(fcd, {k: np.zeros(0) for k in y.LC_KEYS}, [])
        assert m["vehicles"] == len(counted) == int(entered), side
        # at 800 veh/h/lane both insert the whole demand, each arrival once, at x = 0,
        # in its own lane, not before its time
        assert counted == set(range(1, due + 1)), side
        for i in counted:
            t0, x0, ln0 = first[i]
            assert t0 >= arr.times[i - 1] - 1e-9, (side, i)
            assert x0 == pytest.approx(0.0, abs=1e-6), (side, i)
            assert ln0 == arr.lanes[i - 1], (side, i)
        assert (0 in first) == has_incident, side
    st = sumo["stats"]
    assert sumo["written"] == due
    assert st["loaded"] == due + has_incident and st["waiting"] == 0
    assert st["collisions"] == 0
    assert float(np.max(sumo["fcd"]["time"])) <= t_end + 1e-9  # SUMO ends with the engine


def test_lane_change_logs_match_the_trajectories(pair):
    """Both simulators' logs (the engine's, SUMO's lanechange-output) are exactly the lane
    switches seen in their every-step FCD (vehicle by vehicle), and the engine's own failure
    count is the one computed from its FCD."""
    name, spec, rec, sumo, t_end = pair
    for side, fcd, lc in (("engine", {k: rec.fcd[k] for k in y.FCD_KEYS}, rec.lane_changes),
                          ("sumo", sumo["fcd"], sumo["lane_changes"])):
        seen = y.lane_changes_from_fcd(fcd)
        logged = sorted(zip(lc["id"].tolist(), lc["from"].tolist(), lc["to"].tolist()))
        assert logged == sorted(zip(seen["id"].tolist(), seen["from"].tolist(),
                                    seen["to"].tolist())), side
        assert len(logged) > 10, side
    m = y.lc_metrics({k: rec.fcd[k] for k in y.FCD_KEYS}, rec.lane_changes,
                     y.routed_ids_of(rec.arrivals), y.fail_position(spec))
    assert m["routed_failed"] == int(rec.metrics[L.HUMAN * L.N_PER_CLASS + L.FAILURES])


def test_metric_code_agrees_with_the_engines_own_counters(pair):
    """The FCD-based figures of the engine equal the counters its kernel accumulates
    (independent code: the kernel's per-change bookkeeping)."""
    name, spec, rec, sumo, t_end = pair
    if not hasattr(L, "REVERSED_QUICK"):
        pytest.skip("this engine has no lane-change counters of its own")
    m = y.lc_metrics({k: rec.fcd[k] for k in y.FCD_KEYS}, rec.lane_changes,
                     y.routed_ids_of(rec.arrivals), y.fail_position(spec))

    def col(c):
        return rec.metrics[L.HUMAN * L.N_PER_CLASS + c]

    assert m["changes"] == col(L.LANE_CHANGES) > 10
    assert m["reversed"] == col(L.REVERSED_QUICK) > 0
    assert m["early"] == col(L.EARLY_CHANGES)
    # the kernel also counts the last move of a vehicle leaving the road (<= 5 m each)
    assert m["km"] == pytest.approx(col(L.DISTANCE) / 1000.0, rel=0.01)


def test_sumo_incident_vehicle(pair):
    name, spec, rec, sumo, t_end = pair
    fcd = sumo["fcd"]
    inc = fcd["id"] == 0
    assert np.sum(sumo["lane_changes"]["id"] == 0) == 0
    if spec.incident.kind == "none":
        assert not inc.any()
        return
    assert set(fcd["lane"][inc].tolist()) == {0}
    assert fcd["time"][inc].min() == 0.0 and fcd["time"][inc].max() == pytest.approx(t_end)
    x = fcd["pos"][inc][np.argsort(fcd["time"][inc])]
    if spec.incident.kind == "stopped":  # stands at 1500 m for the whole run
        assert np.allclose(x, spec.incident.pos)
    else:  # the slow vehicle: from its position at its speed
        assert x[0] == pytest.approx(spec.incident.pos)
        steps = np.diff(x)
        assert np.all(steps <= spec.incident.speed * spec.sim.dt + 1e-6)
        assert steps.mean() == pytest.approx(spec.incident.speed * spec.sim.dt, rel=0.01)


def test_sumo_lc2013_misses_no_ramp_in_free_traffic():
    """SUMO's LC2013 with no incident at 800 veh/h/lane: (about) no routed vehicle misses
    the off-ramp (the issue's 0.0%), while enough routed vehicles get there to tell."""
    point = y.base_point("mandatory", "none", 800.0, 300.0)
    from neolane.runs.grid import make_run

    spec = make_run(point, SEED).spec
    sumo = y.sumo_native(spec, SEED, 300.0)
    m = y.lc_metrics(sumo["fcd"], sumo["lane_changes"], y.routed_ids_of(sumo["arrivals"]),
                     y.fail_position(spec))
    assert m["routed_passed"] >= 20
    assert m["failure_rate"] <= 0.05
    # and the routed vehicles that passed left by the ramp: none of them drives on
    # beyond the diverge on the main road
    routed = set(y.routed_ids_of(sumo["arrivals"]).tolist())
    beyond = sumo["fcd"]["pos"] > spec.road.ramp_pos + 1.0
    assert not (set(sumo["fcd"]["id"][beyond].tolist()) & routed)


def test_sumo_mirrors_a_draining_engine_run():
    """With a preset that drains its routed vehicles after the end (realistic), SUMO
    simulates as long as the longest engine run but counts only the demand up to T_END."""
    from neolane.runs.grid import make_run
    from neolane.settings import ParamError

    point = y.base_point("mandatory", "none", 800.0, 120.0)
    try:
        spec = make_run({**point, "preset": "realistic"}, SEED).spec
    except ParamError:
        pytest.skip("no presets in this engine")
    if not spec.sim.drain:
        pytest.skip("the realistic preset does not drain")
    engines, notes = y.resolve_presets(point, ["paper", "realistic"])
    assert [lab for lab, _ in engines] == ["engine paper", "engine realistic"] and not notes
    o = y.run_seed("offramp-none", 800.0, SEED, engines, point)
    r = o["results"]
    paper, real, sumo = r["engine paper"], r["engine realistic"], r[y.SUMO_LABEL]
    assert paper["t_last"] == paper["t_end"] == real["t_end"] == sumo["t_end"] == 120.0
    assert real["t_last"] > 120.0 and sumo["t_last"] == real["t_last"]
    assert sumo["vehicles"] == paper["vehicles"] == real["vehicles"] == 80
    # SUMO observed longer than the paper run, so fewer of its routed vehicles are left
    # upstream of 1890 m at the end than in a 120 s run
    short = y.sumo_native(make_run(point, SEED).spec, SEED, 120.0)
    m = y.lc_metrics(short["fcd"], short["lane_changes"], y.routed_ids_of(short["arrivals"]),
                     1890.0)
    assert sumo["routed"] == m["routed"] > 0
    assert sumo["routed_unresolved"] < m["routed_unresolved"]


def test_script_writes_the_table(tmp_path):
    out = tmp_path / "t.md"
    assert y.main(["--seeds", "1", "--horizon", "60", "--inflows", "800", "--jobs", "1",
                   "--preset", "paper", "--out", str(out)]) == 0
    text = out.read_text()
    for label in ("off-ramp, no incident", "off-ramp, slow vehicle", "stopped incident",
                  "SUMO LC2013"):
        assert label in text
    assert "Checks that failed" not in text


def test_sumo_drives_the_engine_drivers_own_desired_speeds(tmp_path):
    """With idm.v0_spread > 0 each SUMO vehicle gets speedFactor = its engine driver's
    v0_i / v0 (none without a spread), and SUMO lets the faster drivers exceed v0: on a
    free road the fastest SUMO speed is the fastest driver's desired speed, not v0."""
    from neolane.arrivals import schedule
    from neolane.runs.grid import make_run

    point = {**y.base_point("discretionary", "none", 300.0, 120.0), "idm.v0_spread": 0.1}
    spec = make_run(point, SEED).spec
    arr = schedule(spec, SEED)
    y.write_vehicles(spec, arr, 120.0, tmp_path / "v.rou.xml")
    text = (tmp_path / "v.rou.xml").read_text()
    for k in (0, 5):
        assert f'id="v{k + 1}"' in text
        assert f'speedFactor="{float(arr.desired_speeds[k]) / spec.idm.v0!r}"' in text
    y.write_vehicles(make_run({**point, "idm.v0_spread": 0.0}, SEED).spec, arr, 120.0,
                     tmp_path / "w.rou.xml")
    assert "speedFactor" not in (tmp_path / "w.rou.xml").read_text()
    s = y.sumo_native(spec, SEED, 120.0, depart_speed="desired")
    fcd = s["fcd"]
    o = np.lexsort((fcd["time"], fcd["id"]))
    vid, t, pos = fcd["id"][o], fcd["time"][o], fcd["pos"][o]
    same = (vid[1:] == vid[:-1]) & (t[1:] - t[:-1] > 0)
    speed = (pos[1:] - pos[:-1])[same] / (t[1:] - t[:-1])[same]
    written = arr.desired_speeds[arr.times <= 120.0]
    assert written.max() > 1.05 * spec.idm.v0
    assert speed.max() > 1.03 * spec.idm.v0
    assert speed.max() <= written.max() + 1e-6


# ---------------------------------------------------------------------------------------
# the corridor roads (validation/lc_corridor.py): engine against SUMO
# ---------------------------------------------------------------------------------------

def test_discharge_flow_from_a_hand_built_detector_series():
    """Detector rows (two detectors, two lanes, 60 s intervals from 0) give the passages
    per measuring interval of the bottleneck, lanes summed, other detectors and intervals
    before the first ignored; the discharge flow is their mean over the queued
    intervals."""
    from validation import lc_corridor as c

    x_b, v0, t_end = 1200.0, 20.0, 360.0
    edges = c.interval_edges(x_b, t_end, v0)
    assert edges.tolist() == [120.0, 180.0, 240.0, 300.0, 360.0]  # 1400 m / 20 m/s = 70 s
    per = {0.0: (9, 9), 60.0: (9, 9), 120.0: (20, 30), 180.0: (25, 26), 240.0: (10, 12),
           300.0: (27, 27)}
    rows = [(t, x_b + c.DOWNSTREAM, lane, n) for t, ns in per.items()
            for lane, n in enumerate(ns)]
    rows += [(t, 5000.0, lane, 99) for t in per for lane in (0, 1)]  # another detector
    table = {k: np.array([r[i] for r in rows]) for i, k in
             enumerate(("time_start", "pos", "lane", "count"))}
    counts = c.detector_counts(table, x_b + c.DOWNSTREAM, edges)
    assert counts.tolist() == [50, 51, 22, 54]
    # a queue at x_b - 300 m in the first, second and fourth interval (3 m/s), not the third
    fcd = {"time": np.arange(120.0, 360.0), "id": np.full(240, 7),
           "lane": np.ones(240, int), "pos": np.full(240, x_b - c.UPSTREAM)}
    fcd["speed"] = np.where((fcd["time"] >= 240.0) & (fcd["time"] < 300.0), 15.0, 3.0)
    assert c.queued_intervals(fcd, x_b, edges).tolist() == [True, True, False, True]
    d = c.discharge_flow(fcd, x_b, t_end, v0, counts)
    assert d["discharge"] == pytest.approx((50 + 51 + 54) / 3 * 60.0)
    assert d["flow"] == pytest.approx((50 + 51 + 22 + 54) / 4 * 60.0)
    assert (d["queued"], d["intervals"]) == (3, 4)
    fcd["speed"] = np.full(240, 15.0)  # no queue: no discharge flow
    assert math.isnan(c.discharge_flow(fcd, x_b, t_end, v0, counts)["discharge"])


def test_ratio_interval_and_verdict():
    """The ratio of the means with the bootstrap interval of the two samples resampled
    each on its own; the verdict on the ratio, noting an interval across a bound."""
    from neolane.stats import Interval
    from validation import lc_corridor as c

    assert tuple(c.ratio_interval([3.0, 3.0, 3.0], [1.5, 1.5])) == (2.0, 2.0, 2.0, 2)
    # num's resampled means are 1, 2, 3 (1/4, 1/2, 1/4): ratios 0.5, 1, 1.5 over den = 2
    assert tuple(c.ratio_interval([1.0, 3.0], [2.0, 2.0])) == (1.0, 0.5, 1.5, 2)
    one = c.ratio_interval([2.0, math.nan], [1.0, 1.0])  # NaN dropped: one value
    assert one.mean == 2.0 and one.n == 1 and math.isnan(one.low)
    assert math.isnan(c.ratio_interval([1.0, 2.0], [0.0, 0.0]).mean)
    assert math.isnan(c.ratio_interval([], [1.0]).mean)
    rng = np.random.default_rng(3)
    a, b = rng.normal(10.0, 1.0, 10), rng.normal(5.0, 0.5, 10)
    iv = c.ratio_interval(a, b)
    assert iv.mean == pytest.approx(a.mean() / b.mean())
    assert iv.low < iv.mean < iv.high and iv.high - iv.low < 0.5

    assert c.verdict(Interval(1.81, 1.76, 1.86, 10), 0.5, 2.0) == "yes"
    assert c.verdict(Interval(1.13, 1.08, 1.18, 10), 0.85, 1.15) == \
        "yes (the interval reaches past 1.15)"
    assert c.verdict(Interval(0.8, 0.7, 0.9, 10), 0.85, 1.15) == \
        "no (the interval reaches past 0.85)"
    assert c.verdict(Interval(2.5, 2.1, 2.9, 10), 0.5, 2.0) == "no"
    assert c.verdict(Interval(1.0, math.nan, math.nan, 1), 0.5, 2.0) == "yes"
    assert c.verdict(Interval(math.nan, math.nan, math.nan, 0), 0.5, 2.0) == "-"


def test_clip_keeps_the_rows_up_to_the_end():
    from validation import lc_corridor as c

    cols = {"time": np.array([0.0, 899.0, 900.0, 901.0]), "id": np.array([1, 2, 3, 4])}
    assert c.clip(cols, 900.0)["id"].tolist() == [1, 2, 3]


def test_engine_discharge_from_its_fcd_equals_its_detectors():
    """An engine run with a queue at the closure (lane-closure, 1400 veh/h/lane, realistic,
    300 s): its FCD's crossings and its own loop detector give the same flow and discharge
    flow (within the 1 s sampling of the FCD: a crossing may move to the next interval),
    its lane-change log has the kernel's count, and the two open lanes discharge a
    physical flow; no check fails."""
    from validation import lc_corridor as c

    point = {**y.base_point("lane-closure", "none", 1400.0, 300.0), "preset": "realistic"}
    m = c.engine_run(point, SEED, None, 300.0)
    assert m["logged_changes"] == m["kernel_changes"] == m["changes"] > 0
    b = m["bottlenecks"]["closure at 1200 m"]
    assert b["lanes"] == 2 and b["queued"] >= 2
    assert b["detector_flow"] == pytest.approx(b["flow"], rel=c.DETECTOR_AGREEMENT)
    one = 3600.0 / c.INTERVAL  # one vehicle more or less in each queued interval
    assert abs(b["detector_discharge"] - b["discharge"]) <= one
    assert 1000.0 < b["discharge"] / b["lanes"] < 2200.0
    assert m["off_road_rows"] == 0
    assert c.run_checks("engine realistic", m) == []
