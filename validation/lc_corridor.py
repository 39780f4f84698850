"""Lane-change yardstick on the corridor roads (issue 24): SUMO's LC2013 run natively on
the on-ramp, lane-closure and corridor roads, and the engine against it.

SUMO side: ``validation.lc_yardstick.sumo_native`` (the plain ``sumo`` binary, LC2013
with its defaults, lcAssertive 1, sigma 0, the spec's IDM) on the road's network
(``backends.sumo_network.build_network``: acceleration lanes, closures, off-ramps), with
the demand of ``arrivals.schedule(spec, seed)``: every arrival at its entrance (a main
lane at x = 0 or the start of an on-ramp's acceleration lane), departSpeed ``desired``, a
routed arrival on a route ending on its own off-ramp; FCD every ``FCD_PERIOD`` and
SUMO's lane-change output, read back as neolane's lanes and positions.

SUMO drives the first engine column's drivers: with ``idm.v0_spread > 0`` (the
``realistic`` preset) each vehicle's speedFactor is its driver's ``v0_i / v0``, as in
``lc_yardstick``.

Engine side, for each ``--preset``: ``engine.simulate_recorded`` of
``runs.grid.make_run(point + {"preset": NAME}, seed)`` (the registered scenarios
``onramp``, ``lane-closure``, ``corridor``; a case's ``ramp_inflow`` replaces every
on-ramp's inflow [veh/h]), recorded every ``FCD_PERIOD``, with a virtual loop detector
(``neolane.detectors``, all lanes, ``INTERVAL`` s) at each bottleneck's discharge position.
Both simulators are measured up to the horizon: SUMO's demand and run end there, and the
rows of a preset's drain after it (``sim.drain``) are left out. Every run, either
simulator, is checked (failures listed under "Checks that failed"): every FCD row lies on
a lane that exists at its position (Geometry's stretches, closed at their end); SUMO: no
collision, every vehicle left on its route's last edge; engine: its lane-change log
holds as many changes as its kernel counted, and its detectors give the discharge flow
of its FCD within ``DETECTOR_AGREEMENT``.

The same code measures both simulators (the incident vehicle, id 0, left out):

- lane changes per vehicle-km: ``lc_yardstick.lc_metrics`` (changes / the distance from
  each vehicle's first to its last position on the main road);
- discharge flow of each bottleneck (:func:`bottlenecks`: an acceleration lane's end, a
  closure's start, at x_b): the flow [veh/h, all lanes] over a detector at x_b +
  ``DOWNSTREAM`` during the ``INTERVAL`` s intervals in which a queue stands upstream,
  i.e. the mean speed of the FCD rows within ``ZONE`` m of x_b - ``UPSTREAM`` (all lanes)
  is below ``V_QUEUE``; intervals from the first that starts after a vehicle at v0 from
  x = 0 could reach the detector; NaN for a run without such an interval (no queue):
  :func:`discharge_flow`;
- waiting at a lane end (docs/model.md, rule "waiting at a lane end"): a vehicle whose
  front is within s0 + END_ZONE of the end of its lane's stretch at below SLOW_SPEED;
  counted once per vehicle and cause (acceleration lane: ``onramp_stops``, over the
  vehicles that entered at an on-ramp; closure: ``closure_stops``, over the vehicles seen
  in a stretch that ends at a closure) and the time spent so (:func:`lane_end_waits`);
- off-ramp failures: a routed vehicle whose first row at or past r_k - fail_offset is not
  in lane q_k of its off-ramp k (:func:`ramp_failures`), over the routed vehicles that got
  there.

Over seeds: proportions pooled with the seed-clustered Wilson interval, the other figures
the mean of the runs' values (runs without a value skipped) with the percentile bootstrap
(``neolane.stats``), as ``lc_yardstick``. Engine against SUMO (:func:`comparison`): the
ratio of the engine's mean to SUMO's with the bootstrap interval of the two samples
resampled each on its own (:func:`ratio_interval`), judged by issue 24's criteria: LC
per veh-km within a factor ``LC_FACTOR``, the discharge flow within
``DISCHARGE_TOLERANCE`` (:func:`verdict`).

``--cache DIR`` keeps each simulator's run of a seed (its figures as JSON, keyed by the
simulator, case, seed, settings and, for SUMO, the drivers and departSpeed, with the code
version that measured it) and reuses it; the report names the versions of reused runs
that differ from the current one.

    python -m validation.lc_corridor --seeds 10 --preset realistic --jobs 2 --out out/lcc.md
    python -m validation.lc_corridor --cases onramp --seeds 1 --horizon 300
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from neolane.layout import END_ZONE
from validation import lc_yardstick as y

CASES = (
    ("onramp", "on-ramp, 1200 veh/h/lane + ramp 600 veh/h", "onramp", 1200.0, 600.0),
    ("onramp-ramp1200", "on-ramp, 1200 veh/h/lane + ramp 1200 veh/h", "onramp", 1200.0,
     1200.0),
    ("onramp-congested", "on-ramp, 1500 veh/h/lane + ramp 1200 veh/h", "onramp", 1500.0,
     1200.0),
    ("lane-closure", "lane closure, 1000 veh/h/lane", "lane-closure", 1000.0, None),
    ("lane-closure-1400", "lane closure, 1400 veh/h/lane", "lane-closure", 1400.0, None),
    ("corridor", "corridor, 1000 veh/h/lane + ramps 500 veh/h", "corridor", 1000.0, None),
)
"""(name, label, scenario, main inflow [veh/h/lane], on-ramp inflow [veh/h] or None: the
scenario's)."""
FCD_PERIOD = 1.0
"""FCD sampling of both simulators [s]."""
UPSTREAM = 300.0
"""The queue detector is this far upstream of a bottleneck [m]."""
ZONE = 50.0
"""Half-length of the queue detector's zone [m]."""
DOWNSTREAM = 200.0
"""The discharge detector is this far downstream of a bottleneck [m]."""
INTERVAL = 60.0
"""Length of a measuring interval [s]."""
V_QUEUE = 10.0
"""A queue stands at the queue detector when its mean speed is below this [m/s]."""
NEAR_END = 20.0
"""Waiting near a lane end: as neolane's rule with the front within this [m] of the end
(SUMO's LC2013 vehicles mostly merge or wait farther from a lane end than s0 + 1 m:
docs/lane_changes.md, "Corridor roads")."""
DEFAULT_HORIZON = 900.0
LC_FACTOR = 2.0
"""Issue 24: the engine's lane changes per vehicle-km within this factor of SUMO's."""
DISCHARGE_TOLERANCE = 0.15
"""Issue 24: the engine's discharge flow within this share of SUMO's."""
DETECTOR_AGREEMENT = 0.02
"""A check: the engine's discharge flow from its FCD and from its own detectors agree
within this share (the FCD's crossing times are its 1 s rows)."""


def case_spec(point: dict, seed: int, ramp_inflow: float | None = None):
    """The RunSpec of a case's point (``lc_yardstick.base_point`` and maybe a preset):
    ``make_run``'s, every on-ramp's inflow set to ``ramp_inflow`` [veh/h] (None: the
    scenario's)."""
    from neolane.runs.grid import make_run

    spec = make_run(point, seed).spec
    if ramp_inflow is not None:
        spec = spec.replace(road=dataclasses.replace(spec.road, onramps=tuple(
            dataclasses.replace(r, inflow=float(ramp_inflow)) for r in spec.road.onramps)))
    return spec


# =======================================================================================
# The measurements: one code for both simulators
# =======================================================================================

def off_road_rows(fcd: dict, geo) -> int:
    """FCD rows whose lane does not exist at their position (a stretch start <= x <= its
    end: a vehicle may stand at the end of its stretch)."""
    lane, pos = np.asarray(fcd["lane"]), np.asarray(fcd["pos"])
    ok = np.zeros(lane.shape, bool)
    for ln, a, b in geo.stretches:
        ok |= (lane == ln) & (pos >= a) & ((pos <= b) | (b >= geo.length))
    return int(np.sum(~ok))


def bottlenecks(geo) -> list[tuple[str, float]]:
    """(label, x_b [m]) of every lane end of the road, in order: each acceleration lane's
    end ("merge") and each closure's start ("closure")."""
    out = [(f"merge at {r.pos + r.length:g} m", r.pos + r.length) for r in geo.onramps]
    out += [(f"closure at {c.start:g} m", c.start) for c in geo.closures]
    return sorted(out, key=lambda b: b[1])


def _crossings(fcd: dict, x: float) -> np.ndarray:
    """Times [s] at which the vehicles' positions first reach x [m] (the time of the first
    row at or past x after a row before it)."""
    vid, t, pos = (np.asarray(fcd[k]) for k in ("id", "time", "pos"))
    o = np.lexsort((t, vid))
    vid, t, pos = vid[o], t[o], pos[o]
    j = np.nonzero((vid[1:] == vid[:-1]) & (pos[:-1] < x) & (pos[1:] >= x))[0] + 1
    return t[j]


def interval_edges(x_b: float, t_end: float, v0: float) -> np.ndarray:
    """The measuring intervals of the bottleneck at x_b [m] (module docstring): INTERVAL s
    each, from the first that starts after a vehicle at v0 [m/s] from x = 0 could reach
    its discharge detector, up to t_end [s] (fewer than 2 edges: none)."""
    t_first = math.ceil((x_b + DOWNSTREAM) / v0 / INTERVAL) * INTERVAL
    return np.arange(t_first, t_end + 1e-9, INTERVAL)


def queued_intervals(fcd: dict, x_b: float, edges: np.ndarray) -> np.ndarray:
    """Per interval of ``edges``: whether a queue stands upstream of x_b, i.e. the FCD rows
    within ZONE of x_b - UPSTREAM (all lanes) have a mean speed below V_QUEUE."""
    t, pos, v = (np.asarray(fcd[k], np.float64) for k in ("time", "pos", "speed"))
    near = np.abs(pos - (x_b - UPSTREAM)) <= ZONE
    n = np.histogram(t[near], edges)[0]
    vsum = np.histogram(t[near], edges, weights=v[near])[0]
    return (n > 0) & (vsum < V_QUEUE * n)


def detector_counts(table: dict, x: float, edges: np.ndarray) -> np.ndarray:
    """Passages per interval of ``edges`` at the detector at x [m], all its lanes summed,
    from a detector table (``neolane.detectors.table`` columns; its intervals those of
    ``edges``: INTERVAL long from t = 0)."""
    out = np.zeros(max(edges.size - 1, 0), np.int64)
    at = np.isclose(np.asarray(table["pos"], np.float64), x)
    start = np.asarray(table["time_start"], np.float64)[at]
    count = np.asarray(table["count"], np.int64)[at]
    k = np.searchsorted(edges, start + 1e-9, side="right") - 1
    ok = (k >= 0) & (k < out.size)
    ok[ok] = np.isclose(start[ok], edges[k[ok]])
    np.add.at(out, k[ok], count[ok])
    return out


def discharge_flow(fcd: dict, x_b: float, t_end: float, v0: float,
                   counts: np.ndarray | None = None) -> dict:
    """The bottleneck at x_b [m] (module docstring): {"discharge" [veh/h] (NaN: no queue),
    "flow" [veh/h] over every interval, "queued" intervals, "intervals"}; the passages per
    interval are the FCD's crossings of x_b + DOWNSTREAM or, given, ``counts`` (one per
    interval of :func:`interval_edges`, e.g. :func:`detector_counts`)."""
    edges = interval_edges(x_b, t_end, v0)
    if edges.size < 2:
        return {"discharge": math.nan, "flow": math.nan, "queued": 0, "intervals": 0}
    if counts is None:
        counts = np.histogram(_crossings(fcd, x_b + DOWNSTREAM), edges)[0]
    queued = queued_intervals(fcd, x_b, edges)
    scale = 3600.0 / INTERVAL
    return {"discharge": float(counts[queued].mean() * scale) if queued.any() else math.nan,
            "flow": float(np.mean(counts) * scale), "queued": int(queued.sum()),
            "intervals": int(counts.size)}


def lane_end_waits(fcd: dict, geo, reach: float) -> dict:
    """Waiting at a lane end (module docstring), the front within ``reach`` [m] of the end
    (neolane's rule: s0 + END_ZONE): {"onramp_stops", "closure_stops" (vehicles),
    "closed_lane_vehicles" (vehicles seen in a stretch that ends at a closure),
    "end_wait_time" [s] (rows waiting times FCD_PERIOD)}."""
    from neolane.layout import SLOW_SPEED

    vid, lane = np.asarray(fcd["id"]), np.asarray(fcd["lane"])
    pos, v = np.asarray(fcd["pos"], np.float64), np.asarray(fcd["speed"], np.float64)
    stops = {"onramp": set(), "closure": set()}
    closed_lane, rows = set(), 0
    for ln, a, b in geo.stretches:
        if b >= geo.length:
            continue
        cause = "onramp" if ln < geo.aux else "closure"
        inside = (lane == ln) & (pos >= a) & (pos <= b)
        wait = inside & (pos >= b - reach) & (v < SLOW_SPEED)
        stops[cause].update(vid[wait].tolist())
        rows += int(wait.sum())
        if cause == "closure":
            closed_lane.update(vid[inside].tolist())
    return {"onramp_stops": len(stops["onramp"]), "closure_stops": len(stops["closure"]),
            "closed_lane_vehicles": len(closed_lane), "end_wait_time": rows * FCD_PERIOD}


def closest_to_end(fcd: dict, geo) -> float:
    """The least distance [m] from a vehicle's front to the end of its lane's stretch (the
    stretches that end before the road end; NaN: no row in one)."""
    lane, pos = np.asarray(fcd["lane"]), np.asarray(fcd["pos"], np.float64)
    best = math.inf
    for ln, a, b in geo.stretches:
        inside = (lane == ln) & (pos >= a) & (pos <= b)
        if b < geo.length and inside.any():
            best = min(best, float(b - pos[inside].max()))
    return best if math.isfinite(best) else math.nan


def ramp_failures(fcd: dict, arrivals, geo, fail_offset: float) -> tuple[int, int]:
    """(routed vehicles that got to r_k - fail_offset, those of them not in lane q_k there),
    arrival k being vehicle k + 1."""
    from neolane.codes import RAMP

    routed = np.nonzero(np.asarray(arrivals.routes) == RAMP)[0]
    ramp_of = {int(k) + 1: int(arrivals.ramps[k]) for k in routed}
    vid, t, lane = (np.asarray(fcd[k]) for k in ("id", "time", "lane"))
    pos = np.asarray(fcd["pos"], np.float64)
    passed = failed = 0
    for k, (r, q, _) in enumerate(geo.offramps):
        ids = np.array([i for i, j in ramp_of.items() if j == k], np.int64)
        m = np.isin(vid, ids) & (pos >= r - fail_offset)
        if not m.any():
            continue
        sv, st, sl = vid[m], t[m], lane[m]
        o = np.lexsort((st, sv))
        sv, sl = sv[o], sl[o]
        first = np.ones(sv.size, bool)
        first[1:] = sv[1:] != sv[:-1]
        passed += int(first.sum())
        failed += int(np.sum(sl[first] != q))
    return passed, failed


def measure(fcd: dict, lane_changes: dict, arrivals, spec, t_end: float,
            detectors: dict | None = None) -> dict:
    """Every figure of one run (either simulator) from its FCD (with speed) and lane
    changes: lc_metrics' counts and ratios; per bottleneck its :func:`discharge_flow`, the
    lanes open at its discharge detector and, given a detector table with a detector
    there (the engine's), "detector_discharge", the discharge flow from its counts
    ("bottlenecks": {label: ...}); the
    :func:`lane_end_waits` by neolane's rule, the stops within NEAR_END ("onramp_near",
    "closure_near") and :func:`closest_to_end`; the on-ramp vehicles; the off-ramp
    failures; the off-road rows."""
    from neolane.settings.geometry import Geometry

    geo = Geometry.of(spec)
    m = y.lc_metrics(fcd, lane_changes, [], None, entered_by=t_end)
    m["bottlenecks"] = {}
    for label, x in bottlenecks(geo):
        b = m["bottlenecks"][label] = discharge_flow(fcd, x, t_end, spec.idm.v0)
        b["lanes"] = sum(geo.exists(ln, x + DOWNSTREAM) for ln in range(geo.n_lanes))
        if detectors is not None:
            counts = detector_counts(detectors, x + DOWNSTREAM,
                                     interval_edges(x, t_end, spec.idm.v0))
            b["detector_discharge"] = discharge_flow(fcd, x, t_end, spec.idm.v0,
                                                     counts)["discharge"]
    m.update(lane_end_waits(fcd, geo, spec.idm.s0 + END_ZONE))
    near = lane_end_waits(fcd, geo, NEAR_END)
    m["onramp_near"], m["closure_near"] = near["onramp_stops"], near["closure_stops"]
    m["closest_to_end"] = closest_to_end(fcd, geo)
    n_main = len(geo.entrances) - len(geo.onramps)
    ramp_ids = np.nonzero(np.asarray(arrivals.lanes) >= n_main)[0] + 1
    m["onramp_vehicles"] = int(np.isin(ramp_ids, np.asarray(fcd["id"])).sum())
    m["routed_passed"], m["routed_failed"] = ramp_failures(fcd, arrivals, geo,
                                                           spec.road.fail_offset)
    m["off_road_rows"] = off_road_rows(fcd, geo)
    return m


def wrong_exits(exits: dict, arrivals, spec) -> int:
    """SUMO vehicles that left the network on an edge other than their route's last: a
    routed arrival on its off-ramp's edge, the others at the road end."""
    from neolane import sumo_names as names
    from neolane.codes import RAMP

    lay = names.road_layout(spec)
    bad = 0
    for vid, edge in exits.items():
        if vid == 0:
            continue
        k = vid - 1
        want = (lay.offramps[int(arrivals.ramps[k])][0] if int(arrivals.routes[k]) == RAMP
                else lay.main[-1].id)
        bad += edge != want
    return bad


# =======================================================================================
# One seed of one case
# =======================================================================================

def clip(columns: dict, t_end: float) -> dict:
    """The rows of FCD or lane-change columns with time <= t_end [s]."""
    keep = np.asarray(columns["time"], np.float64) <= t_end + 1e-9
    return {k: np.asarray(v)[keep] for k, v in columns.items()}


def engine_run(point: dict, seed: int, ramp_inflow: float | None, t_end: float) -> dict:
    """:func:`measure` of the engine's run of a point, up to t_end [s] (a preset's drain
    after it left out, as SUMO's run ends there): FCD every FCD_PERIOD, a detector (all
    lanes, INTERVAL) at each bottleneck's discharge position (each bottleneck's
    "detector_flow" [veh/h] over every interval too); "kernel_changes", the kernel's own
    lane-change count, and "logged_changes", the log's changes before t_end (the kernel
    counts the steps before it); "entered", "waiting" (NaN) and "wall" [s]."""
    from neolane import detectors as D
    from neolane import layout as L
    from neolane.engine import simulate_recorded
    from neolane.settings.geometry import Geometry

    t0 = time.time()
    spec = case_spec(point, seed, ramp_inflow)
    geo = Geometry.of(spec)
    xs = tuple(sorted({x + DOWNSTREAM for _, x in bottlenecks(geo)}))
    det = D.Detectors(xs, tuple(range(geo.n_lanes)), INTERVAL) if xs else None
    rec = simulate_recorded(spec, seed, record_every=max(1, round(FCD_PERIOD / spec.sim.dt)),
                            detectors=det)
    fcd = clip({k: rec.fcd[k] for k in (*y.FCD_KEYS, "speed")}, t_end)
    table = D.table(rec, spec.idm.length) if det else None
    m = measure(fcd, clip(rec.lane_changes, t_end), rec.arrivals, spec, t_end, table)
    for label, x in bottlenecks(geo):
        edges = interval_edges(x, t_end, spec.idm.v0)
        counts = detector_counts(table, x + DOWNSTREAM, edges)
        m["bottlenecks"][label]["detector_flow"] = (float(counts.mean() * 3600.0 / INTERVAL)
                                                    if counts.size else math.nan)
    m["kernel_changes"] = int(rec.metrics[L.HUMAN * L.N_PER_CLASS + L.LANE_CHANGES]
                              + rec.metrics[L.CAV * L.N_PER_CLASS + L.LANE_CHANGES])
    m["logged_changes"] = int(np.sum(np.asarray(rec.lane_changes["time"]) < t_end - 1e-9))
    m.update(entered=m["vehicles"], waiting=math.nan, wall=time.time() - t0)
    return m


def sumo_run(point: dict, seed: int, ramp_inflow: float | None, v0_spread: float,
             depart_speed: str, t_end: float) -> dict:
    """:func:`measure` of SUMO's native run of a point (its drivers' desired speeds spread
    by ``v0_spread``, the engine's), up to t_end [s]; "entered", "waiting" (SUMO's
    vehicles still waiting to enter at the end), "collisions", "wrong_exits"
    (:func:`wrong_exits`) and "wall" [s] (SUMO itself)."""
    spec = case_spec(point, seed, ramp_inflow)
    spec = spec.replace(idm=dataclasses.replace(spec.idm, v0_spread=v0_spread))
    s = y.sumo_native(spec, seed, t_end, depart_speed=depart_speed, fcd_period=FCD_PERIOD)
    m = measure(s["fcd"], s["lane_changes"], s["arrivals"], spec, t_end)
    m.update(entered=s["stats"]["inserted"], waiting=s["stats"]["waiting"],
             collisions=s["stats"]["collisions"],
             wrong_exits=wrong_exits(s["exits"], s["arrivals"], spec), wall=s["wall"])
    return m


def run_one(label: str, case: str, seed: int, point: dict, ramp_inflow: float | None,
            v0_spread: float | None, depart_speed: str | None) -> dict:
    """One simulator's run of one seed of a case, up to the point's horizon: {"label",
    "case", "seed", "result"}; SUMO (label ``lc_yardstick.SUMO_LABEL``, driving drivers of
    ``v0_spread`` with departSpeed ``depart_speed``): :func:`sumo_run`, an engine (its
    preset in ``point``): :func:`engine_run`."""
    t_end = float(case_spec(point, seed, ramp_inflow).sim.horizon)
    if label == y.SUMO_LABEL:
        result = sumo_run(point, seed, ramp_inflow, v0_spread, depart_speed, t_end)
    else:
        result = engine_run(point, seed, ramp_inflow, t_end)
    return {"label": label, "case": case, "seed": seed, "result": result}


def run_checks(label: str, m: dict) -> list[str]:
    """The checks one run (:func:`run_one`'s result) failed: FCD rows on a lane that does
    not exist there; SUMO: collisions, vehicles that left on another edge than their
    route's last; engine: a lane-change log other than the kernel's count, a flow from the
    FCD and from the engine's detectors that differ by more than DETECTOR_AGREEMENT."""
    out = []
    if m["off_road_rows"]:
        out.append(f"{label}: {m['off_road_rows']} FCD rows on a lane that does not exist "
                   f"there")
    if label == y.SUMO_LABEL:
        if m["collisions"]:
            out.append(f"SUMO collisions {m['collisions']}")
        if m["wrong_exits"]:
            out.append(f"SUMO: {m['wrong_exits']} vehicles left on another edge than their "
                       f"route's last")
        return out
    if m["logged_changes"] != m["kernel_changes"]:
        out.append(f"{label}: {m['logged_changes']} lane changes in the log, "
                   f"{m['kernel_changes']} by the kernel's count")
    for b, d in m["bottlenecks"].items():
        if abs(d["detector_flow"] - d["flow"]) > DETECTOR_AGREEMENT * d["flow"]:
            out.append(f"{label}: {b}: flow {d['flow']:.0f} veh/h from the FCD, "
                       f"{d['detector_flow']:.0f} from the engine's detectors")
    return out


def cached_run(cache: Path | None, task: tuple) -> dict | None:
    """The outcome of ``task`` (:func:`run_one`'s arguments) stored in the folder
    ``cache`` (None: no cache), with the code version that measured it ("version"), or
    None when it is not there."""
    if cache is None:
        return None
    path = cache / f"{_key(task)}.json"
    return json.loads(path.read_text()) if path.exists() else None


def store_run(cache: Path | None, version: str, task: tuple, outcome: dict) -> dict:
    """``outcome`` with "version" added, stored under ``task``'s key in ``cache``."""
    outcome = {**outcome, "version": version}
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / f"{_key(task)}.json").write_text(json.dumps(outcome, default=_plain))
    return outcome


def _key(task: tuple) -> str:
    return hashlib.sha256(json.dumps(task, sort_keys=True).encode()).hexdigest()[:20]


def _plain(x):
    """numpy scalars as Python numbers (json)."""
    return x.item()


# =======================================================================================
# Engine against SUMO
# =======================================================================================

def ratio_interval(num, den, level: float | None = None) -> tuple:
    """mean(num) / mean(den) of two independent samples (one value per run, e.g. the
    engine's and SUMO's seeds) with its percentile bootstrap interval: each sample
    resampled with replacement on its own (BOOTSTRAP_RESAMPLES times, generator seeded
    with BOOTSTRAP_SEED, as ``neolane.stats``); non-finite values dropped; n = the smaller
    sample's size; NaN without values, or a zero mean(den); no interval when n < 2."""
    from neolane import stats

    level = stats.LEVEL if level is None else level
    a = np.asarray(num, np.float64).ravel()
    b = np.asarray(den, np.float64).ravel()
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    n = min(a.size, b.size)
    if n == 0 or b.mean() == 0.0:
        return stats.Interval(math.nan, math.nan, math.nan, n)
    ratio = float(a.mean() / b.mean())
    if n < 2:
        return stats.Interval(ratio, math.nan, math.nan, n)
    rng = np.random.default_rng(stats.BOOTSTRAP_SEED)
    k = stats.BOOTSTRAP_RESAMPLES
    ma = a[rng.integers(0, a.size, size=(k, a.size))].mean(axis=1)
    mb = b[rng.integers(0, b.size, size=(k, b.size))].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ma / mb
    low, high = np.quantile(r[np.isfinite(r)], [0.5 - level / 2, 0.5 + level / 2])
    return stats.Interval(ratio, float(low), float(high), n)


def verdict(iv, low: float, high: float) -> str:
    """Whether a ratio (its :func:`ratio_interval`) lies in [low, high]: "yes" / "no"
    ("-": no ratio), with "(the interval reaches past ...)" when its interval is not on the
    same side of both bounds."""
    if not math.isfinite(iv.mean):
        return "-"
    inside = low <= iv.mean <= high
    text = "yes" if inside else "no"
    if math.isfinite(iv.low):
        crosses = [f"{x:g}" for x in (low, high) if iv.low < x < iv.high]
        if crosses:
            text += f" (the interval reaches past {' and '.join(crosses)})"
    return text


def comparison(outcomes: list[dict], labels: list[str]) -> str:
    """Engine against SUMO per engine column: LC per veh-km per case (ratio within
    ``LC_FACTOR``), and the discharge flow per case and bottleneck where either simulator
    queued (ratio within ``DISCHARGE_TOLERANCE``); means with 95% intervals."""
    from neolane import stats

    names = {c[0]: c[1] for c in CASES}
    order = [c[0] for c in CASES if any(o["case"] == c[0] for o in outcomes)]

    def runs(case, lab):
        return [o["results"][lab] for o in outcomes
                if o["case"] == case and lab in o["results"]]

    lc = ["| road | simulator | LC per veh-km: SUMO LC2013 | engine | engine / SUMO | "
          f"within a factor {LC_FACTOR:g} |", "|---|---|---|---|---|---|"]
    flows = ["| road | bottleneck | simulator | seeds with a queue: SUMO / engine | "
             "discharge flow [veh/h]: SUMO LC2013 | engine | engine, its own detectors | "
             f"engine / SUMO | within {100 * DISCHARGE_TOLERANCE:g}% | per open lane "
             "[veh/h/lane]: SUMO / engine |", "|---|---|---|---|---|---|---|---|---|---|"]
    for lab in labels:
        if lab == y.SUMO_LABEL:
            continue
        for case in order:
            sumo, eng = runs(case, y.SUMO_LABEL), runs(case, lab)
            if not eng:
                continue
            s_lc = [r["lc_per_km"] for r in sumo]
            e_lc = [r["lc_per_km"] for r in eng]
            iv = ratio_interval(e_lc, s_lc)
            lc.append(f"| {names[case]} | {lab} | {_cell(stats.bootstrap_interval(s_lc), '.2f')}"
                      f" | {_cell(stats.bootstrap_interval(e_lc), '.2f')} | "
                      f"{_cell(iv, '.2f')} | {verdict(iv, 1 / LC_FACTOR, LC_FACTOR)} |")
            for b in eng[0]["bottlenecks"]:
                s_d = [r["bottlenecks"][b]["discharge"] for r in sumo]
                e_d = [r["bottlenecks"][b]["discharge"] for r in eng]
                s_q, e_q = (int(np.sum(np.isfinite(v))) for v in (s_d, e_d))
                if not s_q and not e_q:
                    continue
                own = [r["bottlenecks"][b]["detector_discharge"] for r in eng]
                lanes = eng[0]["bottlenecks"][b]["lanes"]
                iv = ratio_interval(e_d, s_d)
                per = " / ".join(_cell(stats.bootstrap_interval(np.asarray(v) / lanes), ".0f")
                                 for v in (s_d, e_d))
                flows.append(
                    f"| {names[case]} | {b} | {lab} | {s_q} of {len(sumo)} / {e_q} of "
                    f"{len(eng)} | {_cell(stats.bootstrap_interval(s_d), '.0f')} | "
                    f"{_cell(stats.bootstrap_interval(e_d), '.0f')} | "
                    f"{_cell(stats.bootstrap_interval(own), '.0f')} | {_cell(iv, '.2f')} | "
                    f"{verdict(iv, 1 - DISCHARGE_TOLERANCE, 1 + DISCHARGE_TOLERANCE)} | "
                    f"{per} |")
    return "\n".join(lc) + "\n\n" + "\n".join(flows) + "\n"


# =======================================================================================
# Tables
# =======================================================================================

def _cell(iv, fmt: str) -> str:
    mean, lo, hi, n = iv
    if n == 0 or not math.isfinite(mean):
        return "-"
    text = format(mean * (100.0 if fmt == "pct" else 1.0), ".1f" if fmt == "pct" else fmt)
    text += "%" if fmt == "pct" else ""
    if n > 1 and math.isfinite(lo):
        f = 100.0 if fmt == "pct" else 1.0
        spec = ".1f" if fmt == "pct" else fmt
        text += f" [{format(lo * f, spec)}, {format(hi * f, spec)}]"
    return text


def tables(outcomes: list[dict], labels: list[str]) -> str:
    """Per case and simulator: LC per veh-km, vehicles, lane-end waits, off-ramp failures;
    per case, bottleneck and simulator: the discharge flow, the flow, queued intervals."""
    from neolane import stats

    names = {c[0]: c[1] for c in CASES}
    groups: dict = {}
    for o in outcomes:
        for lab, m in o["results"].items():
            groups.setdefault((o["case"], lab), []).append(m)
    order = [c[0] for c in CASES if any(o["case"] == c[0] for o in outcomes)]
    lines = ["| road | simulator | seeds | LC per veh-km | vehicles entered (SUMO: still "
             "waiting to enter) | on-ramp vehicles waiting at the lane end: within s0 + 1 m "
             f"(within {NEAR_END:g} m) | closed-lane vehicles waiting at the closure: within "
             f"s0 + 1 m (within {NEAR_END:g} m) | closest approach to a lane end [m] | "
             "time waiting at lane ends [s] | off-ramp failure |",
             "|---|---|---|---|---|---|---|---|---|---|"]

    def share(rows, num, near, den):
        iv = stats.pooled_proportion([r[num] for r in rows], [r[den] for r in rows])
        if not iv.n:
            return "-"
        return (f"{_cell(iv, 'pct')} ({sum(r[num] for r in rows)}; "
                f"{sum(r[near] for r in rows)} of {sum(r[den] for r in rows)})")

    for case in order:
        for lab in labels:
            rows = groups.get((case, lab))
            if not rows:
                continue
            lc = stats.bootstrap_interval([r["lc_per_km"] for r in rows])
            wait = stats.bootstrap_interval([r["end_wait_time"] for r in rows])
            fail = stats.pooled_proportion([r["routed_failed"] for r in rows],
                                           [r["routed_passed"] for r in rows])
            entered = np.mean([r["entered"] for r in rows])
            waiting = np.mean([r["waiting"] for r in rows])
            ent = f"{entered:.0f}" + (f" ({waiting:.0f})" if math.isfinite(waiting) else "")
            closest = np.nanmin([r["closest_to_end"] for r in rows])
            lines.append(
                f"| {names[case]} | {lab} | {len(rows)} | {_cell(lc, '.2f')} | {ent} | "
                f"{share(rows, 'onramp_stops', 'onramp_near', 'onramp_vehicles')} | "
                f"{share(rows, 'closure_stops', 'closure_near', 'closed_lane_vehicles')} | "
                f"{closest:.1f} | {_cell(wait, '.0f')} | "
                + (_cell(fail, "pct") if fail.n else "-") + " |")
    flows = ["| road | bottleneck | simulator | seeds with a queue | discharge flow [veh/h] "
             "| per open lane [veh/h/lane] | flow, every interval [veh/h] | queued "
             "intervals |", "|---|---|---|---|---|---|---|---|"]
    for case in order:
        for lab in labels:
            rows = groups.get((case, lab))
            if not rows:
                continue
            for b in rows[0]["bottlenecks"]:
                per = [r["bottlenecks"][b] for r in rows]
                dis = stats.bootstrap_interval([p["discharge"] for p in per])
                per_lane = stats.bootstrap_interval([p["discharge"] / p["lanes"] for p in per])
                flow = stats.bootstrap_interval([p["flow"] for p in per])
                queued = sum(p["queued"] for p in per)
                total = sum(p["intervals"] for p in per)
                flows.append(f"| {names[case]} | {b} | {lab} | {dis.n} of {len(rows)} | "
                             f"{_cell(dis, '.0f')} | {_cell(per_lane, '.0f')} | "
                             f"{_cell(flow, '.0f')} | {queued} of {total} |")
    return "\n".join(lines) + "\n\n" + "\n".join(flows) + "\n"


# =======================================================================================
# main
# =======================================================================================

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per case, 1..N (default 3)")
    ap.add_argument("--horizon", type=float, default=DEFAULT_HORIZON,
                    help=f"simulated time [s] (default {DEFAULT_HORIZON:g})")
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES),
                    help="comma-separated subset of " + ", ".join(c[0] for c in CASES))
    ap.add_argument("--preset", action="append", default=None, metavar="NAME",
                    help="engine preset (repeatable; one engine column each, against SUMO "
                         "driving the first one's drivers; default: SUMO only)")
    ap.add_argument("--depart-speed", default="desired",
                    help="SUMO departSpeed of the arrivals (default desired)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="keep each simulator's run of a seed in this folder and reuse it "
                         "(same case, seed, settings, preset, SUMO drivers)")
    ap.add_argument("--out", default=None, help="also write the Markdown tables to this file")
    args = ap.parse_args(argv)
    wanted = args.cases.split(",")
    unknown = [c for c in wanted if c not in {c[0] for c in CASES}]
    if unknown:
        ap.error(f"--cases: unknown {', '.join(unknown)}")
    seeds = list(range(1, args.seeds + 1))
    version = y.code_version()
    cache = Path(args.cache) if args.cache else None
    labels = [y.SUMO_LABEL] + [f"engine {p}" for p in args.preset or []]
    tasks = []  # run_one's arguments: the engines', then SUMO's driving the first's drivers
    for name, _, scenario, inflow, ramp_inflow in CASES:
        if name not in wanted:
            continue
        point = y.base_point(scenario, "none", inflow, args.horizon)
        engines = [(f"engine {p}", {**point, "preset": p}) for p in args.preset or []]
        spread = case_spec(engines[0][1], 0).idm.v0_spread if engines else 0.0
        for seed in seeds:
            tasks += [(lab, name, seed, p, ramp_inflow, None, None) for lab, p in engines]
            tasks.append((y.SUMO_LABEL, name, seed, point, ramp_inflow, spread,
                          args.depart_speed))
    t0 = time.time()
    done = {k: cached_run(cache, t) for k, t in enumerate(tasks)}
    todo = [k for k, o in done.items() if o is None]
    fresh = y.run_tasks(run_one, [tasks[k] for k in todo], args.jobs,
                        lambda o: f"{o['case']} seed {o['seed']} {o['label']}")
    for o in fresh:
        k = next(k for k in todo if tasks[k][:3] == (o["label"], o["case"], o["seed"]))
        done[k] = store_run(cache, version, tasks[k], o)
    outcomes, warn = {}, []
    for k, task in enumerate(tasks):
        o = done[k]
        run = outcomes.setdefault((o["case"], o["seed"]), {
            "case": o["case"], "seed": o["seed"], "results": {}})
        run["results"][o["label"]] = o["result"]
        if o["label"] == y.SUMO_LABEL:
            run["v0_spread"] = task[5]
        warn += [f"{o['case']} seed {o['seed']}: {c}" for c in run_checks(o["label"],
                                                                          o["result"])]
    outcomes = list(outcomes.values())
    spreads = "/".join(sorted({f"{o['v0_spread']:g}" for o in outcomes}))
    setup = (f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}), horizon {args.horizon:g} s, "
             f"humans only, no incident; SUMO: native LC2013 (defaults, "
             f"lcAssertive {y.SUMO_LC_ASSERTIVE:g}), sigma 0, desired speeds: the engine's "
             f"(idm.v0_spread {spreads}), departSpeed {args.depart_speed}; FCD every "
             f"{FCD_PERIOD:g} s, both up to the horizon; discharge flow: over x_b + "
             f"{DOWNSTREAM:g} m in the {INTERVAL:g} s intervals with mean speed < "
             f"{V_QUEUE:g} m/s within {ZONE:g} m of x_b - {UPSTREAM:g} m")
    older = sorted({o["version"] for o in done.values()} - {version})
    if older:
        setup += f"; runs from the cache measured with {', '.join(older)}"
    body = tables(outcomes, labels)
    if len(labels) > 1:
        body += "\nThe engine against SUMO:\n\n" + comparison(outcomes, labels)
    sumo_wall = sum(o["result"]["wall"] for o in fresh if o["label"] == y.SUMO_LABEL)
    reused = f", {len(tasks) - len(fresh)} of {len(tasks)} from the cache" if cache else ""
    y.report("lc_corridor", argv, version, setup, body, warn,
             f"wall time {time.time() - t0:.0f} s with {args.jobs} processes{reused}; SUMO "
             f"itself {sumo_wall:.0f} s", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
