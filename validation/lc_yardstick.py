"""Lane-change yardstick (issue 11): SUMO's own LC2013 model, run natively, against the engine.

SUMO side: the plain ``sumo`` binary (no TraCI / libsumo control), SUMO's own lane changing
(LC2013 with its default parameters), on the engine's network
(``backends.sumo_network.build_network``) with the engine's car following (SUMO's IDM set
to the spec's table by ``backends.sumo.types_file``: speedFactor 1, speedDev 0, sigma 0,
``stepping`` = dt) and lcAssertive = SUMO's default 1; the same demand as the engine
(``arrivals.schedule(spec, seed)``): every arrival up to the end of the run is a vehicle
with depart = its arrival time, departLane = its lane, departPos 0, departSpeed "max"; a
routed arrival (route RAMP) gets the route ``main ramp`` to the off-ramp edge, the others
the through route. The incident: a stopped vehicle with a ``<stop>`` at its position in
its lane for the whole run, or the slow vehicle (its own vType, maxSpeed = its speed)
starting at its position at its speed. Options: ``--step-length dt
--step-method.ballistic true --time-to-teleport -1 --eager-insert true`` (a blocked lane
does not hold up the other lanes' insertions, as the engine's per-lane queues)
``--collision.action warn``. SUMO mirrors the engine runs of the same seed: its demand is
the arrivals up to the first ``--preset``'s run's end (the ``T_END`` column: the
mandatory runs with the slow vehicle end when it leaves, ~386 s), and it simulates up to
the latest last recorded state of the engine runs (later than ``T_END`` when a preset
drains its routed vehicles after the end, as ``realistic`` does); a vehicle SUMO inserts
after ``T_END`` (a late insertion from its own queue) is not counted. The command line's
``--depart-speed`` defaults to ``desired``: "max" leaves part of the demand waiting at 1200
and 1400 veh/h/lane (docs/lane_changes.md), so only ``desired`` compares the same demand.
``--fcd-output`` (every step) and ``--lanechange-output`` are written to a temporary
directory and parsed with ``xml.etree.ElementTree.iterparse``; positions along
the main road are the lane positions plus the edge offsets of
``sumo_names.Layout.lane_offsets`` (rows on a ramp edge are dropped: the
vehicle has left the highway). The corridor roads (on-ramps, off-ramps, closures) are
measured by ``validation.lc_corridor`` with the same SUMO run (:func:`sumo_native`).

Engine side: ``engine.simulate_recorded(spec, seed, record_every=1)`` on the spec of
``runs.grid.make_run(point, seed)``, point = the case's settings (humans only) plus
``{"preset": NAME}`` for each ``--preset`` (when ``make_run`` rejects "preset" the point is
run without it and a note is printed).

The same function, :func:`lc_metrics`, computes every figure of both simulators from
(FCD rows, lane-change rows), the incident vehicle (id 0) excluded everywhere:

- off-ramp failure rate: routed vehicles whose first FCD row at or past
  ``ramp_pos - fail_offset`` (1890 m) is not in lane 0, over the routed vehicles with
  such a row (routed vehicles still upstream at the end are not counted);
- lane changes per vehicle-km (changes / distance driven by the counted vehicles, each
  vehicle's last minus first main-road position), per vehicle, the share of changes
  reversed within 10 s (a change A -> B whose vehicle's next change is B -> A at most
  10 s later) and the changes within the first 250 m per vehicle.

Each figure is over the seeds, with its 95% interval in the detail table: the two
proportions (failure rate, share reversed) pooled over the seeds' counts with the
seed-clustered Wilson interval, the other figures the mean of the runs' values (runs
without a denominator skipped) with the percentile bootstrap interval (``neolane.stats``,
as the engine's own tables): no interval leaves the figure's range.

    python -m validation.lc_yardstick --preset paper --preset realistic --out out/lcy.md
    python -m validation.lc_yardstick --seeds 3 --cases offramp-none --inflows 800
    python -m validation.lc_yardstick --seeds 1 --horizon 120      # a quick look
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import math
import multiprocessing
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np

CASES = (
    ("offramp-none", "off-ramp, no incident", "mandatory", "none", (800.0, 1200.0, 1400.0)),
    ("offramp-slow", "off-ramp, slow vehicle", "mandatory", "slow", (800.0, 1200.0, 1400.0)),
    ("stopped", "stopped incident", "discretionary", "stopped", (800.0, 1200.0)),
    ("free", "free traffic (no ramp, no incident)", "discretionary", "none",
     (800.0, 1200.0, 1400.0)),
)
"""(name, label, scenario, incident, inflows [veh/h/lane]): the issue's table, and free
traffic (its criterion "free traffic: lane changes per vehicle-km within a factor 2")."""
REVERSAL_WINDOW = 10.0
"""A change A -> B is reversed when the vehicle's next change is B -> A within this [s]."""
EARLY_DISTANCE = 250.0
"""Changes at positions below this [m] are 'changes in the first 250 m'."""
SUMO_LABEL = "SUMO LC2013"
SUMO_LC_ASSERTIVE = 1.0
"""lcAssertive of the SUMO vTypes here: SUMO's default (not the backend's 100)."""
INCIDENT_SUMO_ID = "incident"
"""SUMO id of the (first) incident vehicle (backends.sumo.incidents.INCIDENT_ID)."""
FCD_KEYS = ("time", "id", "lane", "pos")
LC_KEYS = ("time", "id", "from", "to", "pos")


def base_point(scenario: str, incident: str, inflow: float, horizon: float | None) -> dict:
    """The settings of a case (humans only), as ``runs.grid.make_run`` takes them."""
    point = {"scenario": scenario, "incident": incident, "inflow": float(inflow),
             "model": "human", "penetration": 0.0}
    if horizon is not None:
        point["horizon"] = float(horizon)
    return point


# =======================================================================================
# The metrics: one function for both simulators
# =======================================================================================

def lc_metrics(fcd: dict, lane_changes: dict, routed_ids, fail_pos: float | None = None,
               incident_id: int = 0, entered_by: float | None = None) -> dict:
    """Lane-change and off-ramp figures of one run from its trajectories.

    fcd: columns ``time`` [s], ``id``, ``lane``, ``pos`` [m along the main road] (rows on
    the main road only; any order); lane_changes: columns ``time``, ``id``, ``from``,
    ``to``, ``pos`` [m] (one row per change); routed_ids: the ids of the vehicles routed
    to the off-ramp; fail_pos: ramp_pos - fail_offset [m] (None: no off-ramp); the
    vehicle ``incident_id`` is left out of everything, and so is every vehicle first seen
    after ``entered_by`` [s] (None: none is; a run that goes on after its demand ends).

    Returns the counts (vehicles, km, hours: the time the counted vehicles were seen,
    changes, reversed, early, routed, routed_passed, routed_failed, routed_unresolved =
    routed vehicles never at 1890 m) and the ratios (failure_rate, lc_per_km, lc_per_veh,
    reversed_share, early_per_veh, mean_speed = distance / time [m/s], the space-mean
    speed; NaN without a denominator).
    """
    vid = np.asarray(fcd["id"], np.int64)
    keep = vid != incident_id
    if entered_by is not None and vid.size:
        t_all = np.asarray(fcd["time"], np.float64)
        first = np.full(int(vid.max()) + 1, np.inf)
        np.minimum.at(first, vid, t_all)
        late = np.nonzero(first > entered_by + 1e-9)[0]
        keep &= ~np.isin(vid, late)
    vid = vid[keep]
    t = np.asarray(fcd["time"], np.float64)[keep]
    lane = np.asarray(fcd["lane"], np.int64)[keep]
    pos = np.asarray(fcd["pos"], np.float64)[keep]
    ids, inv = np.unique(vid, return_inverse=True)
    n_veh = int(ids.size)
    lo = np.full(n_veh, np.inf)
    hi = np.full(n_veh, -np.inf)
    np.minimum.at(lo, inv, pos)
    np.maximum.at(hi, inv, pos)
    km = float(np.sum(hi - lo)) / 1000.0 if n_veh else 0.0
    t_lo = np.full(n_veh, np.inf)
    t_hi = np.full(n_veh, -np.inf)
    np.minimum.at(t_lo, inv, t)
    np.maximum.at(t_hi, inv, t)
    hours = float(np.sum(t_hi - t_lo)) / 3600.0 if n_veh else 0.0

    lid = np.asarray(lane_changes["id"], np.int64)
    lkeep = np.isin(lid, ids)  # the counted vehicles' changes
    lid = lid[lkeep]
    lt = np.asarray(lane_changes["time"], np.float64)[lkeep]
    lfrom = np.asarray(lane_changes["from"], np.int64)[lkeep]
    lto = np.asarray(lane_changes["to"], np.int64)[lkeep]
    lpos = np.asarray(lane_changes["pos"], np.float64)[lkeep]
    o = np.lexsort((lt, lid))  # by vehicle, then time
    lid, lt, lfrom, lto, lpos = lid[o], lt[o], lfrom[o], lto[o], lpos[o]
    n_lc = int(lid.size)
    back = ((lid[1:] == lid[:-1]) & (lfrom[1:] == lto[:-1]) & (lto[1:] == lfrom[:-1])
            & (lt[1:] - lt[:-1] <= REVERSAL_WINDOW + 1e-9))
    n_rev = int(back.sum())
    n_early = int(np.sum(lpos < EARLY_DISTANCE))

    routed = np.isin(ids, np.asarray(list(routed_ids), np.int64))
    n_routed = int(routed.sum())
    passed = failed = 0
    if fail_pos is not None:
        m = np.isin(vid, ids[routed]) & (pos >= fail_pos)
        if m.any():
            sv, st, sl = vid[m], t[m], lane[m]
            o = np.lexsort((st, sv))
            sv, sl = sv[o], sl[o]
            first = np.ones(sv.size, bool)
            first[1:] = sv[1:] != sv[:-1]
            passed = int(first.sum())
            failed = int(np.sum(sl[first] != 0))

    def ratio(a, b):
        return a / b if b > 0 else math.nan

    return {"vehicles": n_veh, "km": km, "hours": hours, "changes": n_lc, "reversed": n_rev,
            "early": n_early, "routed": n_routed, "routed_passed": passed,
            "routed_failed": failed, "routed_unresolved": n_routed - passed,
            "failure_rate": ratio(failed, passed) if fail_pos is not None else math.nan,
            "lc_per_km": ratio(n_lc, km), "lc_per_veh": ratio(n_lc, n_veh),
            "reversed_share": ratio(n_rev, n_lc), "early_per_veh": ratio(n_early, n_veh),
            "mean_speed": ratio(km, hours) / 3.6}


def lane_changes_from_fcd(fcd: dict) -> dict:
    """The lane changes seen in trajectories: consecutive rows of a vehicle in different
    lanes (time and pos of the later row). A check on the simulators' own logs."""
    vid = np.asarray(fcd["id"], np.int64)
    t = np.asarray(fcd["time"], np.float64)
    lane = np.asarray(fcd["lane"], np.int64)
    pos = np.asarray(fcd["pos"], np.float64)
    o = np.lexsort((t, vid))
    vid, t, lane, pos = vid[o], t[o], lane[o], pos[o]
    j = np.nonzero((vid[1:] == vid[:-1]) & (lane[1:] != lane[:-1]))[0] + 1
    return {"time": t[j], "id": vid[j], "from": lane[j - 1], "to": lane[j], "pos": pos[j]}


def routed_ids_of(arrivals) -> np.ndarray:
    """Vehicle ids (arrival k has id k + 1) of the arrivals routed to the off-ramp."""
    from neolane.codes import RAMP

    return np.nonzero(np.asarray(arrivals.routes) == RAMP)[0] + 1


def fail_position(spec) -> float | None:
    r = spec.road
    return None if r.ramp_pos is None else float(r.ramp_pos - r.fail_offset)


# =======================================================================================
# SUMO, natively
# =======================================================================================

def sumo_vehicle_index(name: str) -> int:
    """The engine's id of a SUMO vehicle: ``v<k+1>`` -> k + 1, the incident vehicle -> 0."""
    return 0 if name == INCIDENT_SUMO_ID else int(name[1:])


def route_ids(layout, geo, starts) -> dict:
    """{(main edge index, off-ramp index or None): (route id, its edges)} of the routes
    from the main edges holding the positions ``starts`` [m] (the entrances, the incident):
    to the road end and to every off-ramp downstream. The paper's road keeps its names
    ("through", from the vTypes' file, and "to_ramp"); elsewhere ``<edge>_end`` and
    ``<edge>_<off-ramp edge>``."""
    out = {}
    for x in sorted(set(starts)):
        k = layout.edge_at(x)
        start = layout.main[k].start
        for ramp in [None] + [j for j, (pos, _, _) in enumerate(geo.offramps) if pos > start]:
            edges = layout.route(x, ramp)
            if geo.plain:
                name = "through" if ramp is None else "to_ramp"
            else:
                name = f"{edges[0]}_{'end' if ramp is None else edges[-1]}"
            out[(k, ramp)] = (name, edges)
    return out


def write_vehicles(spec, arrivals, t_end: float, path: Path, depart_speed: str = "max") -> int:
    """The route file of a native run: every arrival with time <= t_end (the incident
    vehicles are in the vTypes' file, backends.sumo.types_file, as the backend places
    them: backends.sumo.incidents) (depart = its time, at its entrance: departLane = SUMO's index of the
    entrance's lane on the edge holding the entrance, departPos = the entrance's position
    on that edge, so an on-ramp's vehicles enter at the start of its acceleration lane;
    departSpeed ``depart_speed``; a routed arrival's route ends on its off-ramp's edge,
    the others' at the road end; with idm.v0_spread > 0 its speedFactor = its desired
    speed / v0, the engine's own driver). Returns the number of arrivals written."""
    from neolane import sumo_names as names
    from neolane.codes import RAMP
    from neolane.settings.geometry import Geometry

    geo = Geometry.of(spec)
    lay = names.layout(geo)
    routes = route_ids(lay, geo, [pos for _, pos in geo.entrances])
    lines = ["<routes>"]
    lines += [f'    <route id="{name}" edges="{" ".join(edges)}"/>'
              for name, edges in routes.values() if name != "through" or not geo.plain]

    def place(lane: int, x: float) -> tuple[int, float]:
        edge = lay.main[lay.edge_at(x)]
        return lane - edge.lane0, float(x) - edge.start

    n = 0
    for k in range(len(arrivals)):
        tk = float(arrivals.times[k])
        if tk > t_end + 1e-9:
            break
        lane, x = geo.entrances[int(arrivals.lanes[k])]
        ramp = int(arrivals.ramps[k]) if int(arrivals.routes[k]) == RAMP else None
        route = routes[(lay.edge_at(x), ramp)][0]
        depart_lane, depart_pos = place(lane, x)
        factor = (f'speedFactor="{float(arrivals.desired_speeds[k]) / spec.idm.v0!r}" '
                  if spec.idm.v0_spread > 0.0 else "")
        pos_text = "0" if depart_pos == 0.0 else repr(depart_pos)
        lines.append(f'    <vehicle id="v{k + 1}" type="human" route="{route}" depart="{tk!r}" '
                     f'departLane="{depart_lane}" departPos="{pos_text}" {factor}'
                     f'departSpeed="{depart_speed}"/>')
        n += 1
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")
    return n


def _lane_split(lane_id: str, offsets: dict) -> tuple[float | None, int]:
    """(x of the edge's start [m] or None off the main road, neolane's lane) of a SUMO
    lane id; offsets: ``Layout.lane_offsets``."""
    edge, _, idx = lane_id.rpartition("_")
    x0, lane0 = offsets.get(edge, (None, 0))
    return x0, lane0 + int(idx)


def read_fcd(path: Path, offsets: dict) -> dict:
    """SUMO FCD (attributes id, lane, pos, and speed when written) as columns time, id,
    lane, pos [m along the main road] (and speed [m/s]), neolane's lanes and positions
    (offsets: ``Layout.lane_offsets``); rows off the main road (the ramps) dropped."""
    cols = {k: [] for k in ("time", "id", "lane", "pos", "speed")}
    buf = []
    for _, el in ET.iterparse(path):
        if el.tag == "vehicle":
            off, lane = _lane_split(el.get("lane"), offsets)
            if off is not None:
                buf.append((sumo_vehicle_index(el.get("id")), lane, off + float(el.get("pos")),
                            float(el.get("speed", "nan"))))
        elif el.tag == "timestep":
            t = float(el.get("time"))
            for row in buf:
                cols["time"].append(t)
                for key, value in zip(("id", "lane", "pos", "speed"), row):
                    cols[key].append(value)
            buf = []
            el.clear()
    out = {k: np.asarray(cols[k], np.int64 if k in ("id", "lane") else np.float64)
           for k in FCD_KEYS}
    if cols["speed"] and not np.isnan(cols["speed"][0]):
        out["speed"] = np.asarray(cols["speed"], np.float64)
    return out


def read_lane_changes(path: Path, offsets: dict) -> tuple[dict, Counter]:
    """SUMO's lanechange-output as columns time, id, from, to (neolane's lanes), pos [m
    along the main road] (offsets: ``Layout.lane_offsets``), and the count of SUMO's
    reasons (strategic, speedGain, keepRight, cooperative; the first word of ``reason``)
    of the non-incident vehicles."""
    cols = {k: [] for k in LC_KEYS}
    reasons = Counter()
    for _, el in ET.iterparse(path):
        if el.tag != "change":
            continue
        off, a = _lane_split(el.get("from"), offsets)
        _, b = _lane_split(el.get("to"), offsets)
        i = sumo_vehicle_index(el.get("id"))
        cols["time"].append(float(el.get("time")))
        cols["id"].append(i)
        cols["from"].append(a)
        cols["to"].append(b)
        cols["pos"].append((off or 0.0) + float(el.get("pos")))
        if i != 0:
            reasons[el.get("reason", "").split("|")[0]] += 1
        el.clear()
    out = {k: np.asarray(v, np.float64 if k in ("time", "pos") else np.int64)
           for k, v in cols.items()}
    return out, reasons


def read_arrivals(path: Path) -> dict:
    """SUMO's tripinfo-output: {neolane's vehicle id: the edge it left the network on}."""
    out = {}
    for _, el in ET.iterparse(path):
        if el.tag == "tripinfo":
            out[sumo_vehicle_index(el.get("id"))] = el.get("arrivalLane").rpartition("_")[0]
            el.clear()
    return out


def read_statistics(path: Path) -> dict:
    """SUMO's statistic-output: vehicles loaded / inserted / running / waiting and the
    collisions, as ints."""
    root = ET.parse(path).getroot()
    out = {k: int(v) for k, v in root.find("vehicles").attrib.items()}
    out["collisions"] = int(root.find("safety").get("collisions"))
    return out


def sumo_native(spec, seed: int, t_end: float, keep_dir: Path | None = None,
                depart_speed: str = "max", t_stop: float | None = None,
                fcd_period: float | None = None) -> dict:
    """One native SUMO run (LC2013) of ``spec``'s road and demand: the arrivals up to t_end
    [s], simulated up to and including the state at t_stop (default t_end; later when the
    engine run drains its routed vehicles after its end).

    Returns {"fcd" (columns as in :func:`lc_metrics` and speed [m/s]), "lane_changes",
    "reasons" (Counter), "stats" (SUMO's statistic-output), "exits" (:func:`read_arrivals`),
    "arrivals" (the schedule), "written" (arrivals in the route file), "wall" [s]}.
    keep_dir: write the SUMO files there (kept) instead of a temporary directory.
    depart_speed: SUMO's departSpeed of the arrivals (default "max", the yardstick's; see
    ``--depart-speed``). fcd_period: FCD every this many seconds [s] (default: every
    step)."""
    from neolane import sumo_names as names
    from neolane.arrivals import schedule
    from neolane.backends import sumo_network as net
    from neolane.backends.sumo import sumo_binary, types_file

    arrivals = schedule(spec, seed)
    network = net.build_network(spec)
    tmp = Path(keep_dir) if keep_dir else Path(tempfile.mkdtemp(prefix="neolane-lcy-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        types = types_file(spec, tmp, lc_assertive=SUMO_LC_ASSERTIVE)
        vehicles = tmp / "vehicles.rou.xml"
        written = write_vehicles(spec, arrivals, t_end, vehicles, depart_speed)
        fcd, lcs, stats = tmp / "fcd.xml", tmp / "lanechanges.xml", tmp / "stats.xml"
        trips = tmp / "tripinfo.xml"
        dt = spec.sim.dt
        cmd = [sumo_binary(), "-n", str(network), "--additional-files", str(types),
               "-r", str(vehicles), "--step-length", repr(float(dt)),
               "--step-method.ballistic", "true", "--time-to-teleport", "-1",
               "--eager-insert", "true", "--collision.action", "warn",
               "--begin", "0",
               "--end", repr(float(t_stop if t_stop is not None else t_end) + float(dt)),
               "--seed", str(int(seed) % (2 ** 31)),
               "--no-step-log", "true", "--no-warnings", "true",
               "--duration-log.disable", "true",
               "--fcd-output", str(fcd), "--fcd-output.attributes", "lane,pos,speed",
               "--lanechange-output", str(lcs), "--statistic-output", str(stats),
               "--tripinfo-output", str(trips)]
        if fcd_period is not None:
            cmd += ["--device.fcd.period", repr(float(fcd_period))]
        t0 = time.time()
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.time() - t0
        if res.returncode != 0:
            raise RuntimeError(f"sumo failed ({res.returncode}): {res.stderr.strip()[-2000:]}")
        offsets = names.road_layout(spec).lane_offsets()
        lane_changes, reasons = read_lane_changes(lcs, offsets)
        return {"fcd": read_fcd(fcd, offsets), "lane_changes": lane_changes,
                "reasons": reasons, "stats": read_statistics(stats),
                "exits": read_arrivals(trips), "arrivals": arrivals, "written": written,
                "wall": wall}
    finally:
        if not keep_dir:
            shutil.rmtree(tmp, ignore_errors=True)


# =======================================================================================
# One seed of one case: the engine (per preset) and SUMO
# =======================================================================================

def resolve_presets(point: dict, presets: list[str | None]) -> tuple[list[tuple[str, dict]],
                                                                       list[str]]:
    """(label, point) per preset (None: the engine's defaults) and notes: a preset that
    ``make_run`` rejects falls back to the point without it (one entry per distinct
    point)."""
    from neolane.runs.grid import make_run
    from neolane.settings import ParamError

    out, notes = [], []
    for name in presets:
        if name is None:
            label, p = "engine", dict(point)
        else:
            label, p = f"engine {name}", {**point, "preset": name}
            try:
                make_run(p, 0)
            except ParamError as exc:
                if "preset" not in str(exc):
                    raise
                notes.append(f"make_run rejects 'preset' ({exc}); '{name}' runs without a "
                             f"preset (today's defaults)")
                label, p = f"engine (no preset; asked: {name})", dict(point)
        if all(q != p for _, q in out):
            out.append((label, p))
    return out, notes


def engine_recorded(point: dict, seed: int):
    """(spec, the engine's Recording, every step) of ``make_run(point, seed).spec``."""
    from neolane.engine import simulate_recorded
    from neolane.runs.grid import make_run

    spec = make_run(point, seed).spec
    return spec, simulate_recorded(spec, seed, record_every=1)


def run_seed(case: str, inflow: float, seed: int, engines: list[tuple[str, dict]],
             sumo_point: dict, depart_speed: str = "max") -> dict:
    """Every simulator on one seed of one case: {"case", "inflow", "seed", "results":
    {label: lc_metrics + "entered", "t_end", "t_last", "wall"}, "checks": {...}}. SUMO
    mirrors the engine runs: its demand is the arrivals up to the first run's end (T_END),
    it simulates up to the latest last recorded state of the runs (later than T_END when a
    run drains its routed vehicles), vehicles SUMO inserts after T_END are not counted, and
    with desired speeds that differ (idm.v0_spread > 0 in the first run) each SUMO vehicle
    gets the first run's vehicle's (speedFactor).
    depart_speed: see :func:`sumo_native`."""
    from neolane import layout as L
    from neolane.runs.grid import make_run

    results, checks = {}, {}
    t_end = t_stop = None
    drivers_spread = 0.0
    for label, point in engines:
        t0 = time.time()
        spec, rec = engine_recorded(point, seed)
        end = float(rec.metrics[L.T_END])  # the demand ends here (then maybe a drain)
        fcd = {k: rec.fcd[k] for k in FCD_KEYS}
        m = lc_metrics(fcd, rec.lane_changes, routed_ids_of(rec.arrivals), fail_position(spec),
                       entered_by=end)
        m["entered"] = int(rec.metrics[L.HUMAN * L.N_PER_CLASS + L.ENTERED]
                           + rec.metrics[L.CAV * L.N_PER_CLASS + L.ENTERED])
        m["engine_failures"] = int(rec.metrics[L.HUMAN * L.N_PER_CLASS + L.FAILURES]
                                   + rec.metrics[L.CAV * L.N_PER_CLASS + L.FAILURES])
        m["t_end"] = end
        m["t_last"] = float(np.max(rec.fcd["time"]))
        m["wall"] = time.time() - t0
        results[label] = m
        if t_end is None:
            t_end = end
            drivers_spread = spec.idm.v0_spread
        t_stop = m["t_last"] if t_stop is None else max(t_stop, m["t_last"])
    spec = make_run(sumo_point, seed).spec
    if drivers_spread:  # SUMO drives the first engine run's drivers (their speedFactor)
        spec = spec.replace(idm=dataclasses.replace(spec.idm, v0_spread=drivers_spread))
    s = sumo_native(spec, seed, t_end, depart_speed=depart_speed, t_stop=t_stop)
    m = lc_metrics(s["fcd"], s["lane_changes"], routed_ids_of(s["arrivals"]),
                   fail_position(spec), entered_by=t_end)
    m["entered"] = m["vehicles"]
    m["t_end"] = t_end
    m["t_last"] = t_stop
    m["wall"] = s["wall"]
    results[SUMO_LABEL] = m
    inc_rows = s["fcd"]["id"] == 0
    checks = {"sumo_stats": s["stats"], "sumo_written": s["written"],
              "v0_spread": drivers_spread,
              "sumo_reasons": dict(s["reasons"]),
              "sumo_incident_changes": int(np.sum(s["lane_changes"]["id"] == 0)),
              "sumo_incident_lanes": sorted(set(s["fcd"]["lane"][inc_rows].tolist()))}
    return {"case": case, "inflow": inflow, "seed": seed, "results": results,
            "checks": checks}


# =======================================================================================
# Tables
# =======================================================================================

METRIC_COLUMNS = (("failure_rate", "off-ramp failure", "pct"),
                  ("lc_per_km", "LC per veh-km", "f2"),
                  ("lc_per_veh", "LC per veh", "f2"),
                  ("reversed_share", "reversed in 10 s", "pct"),
                  ("early_per_veh", "LC in first 250 m per veh", "f2"),
                  ("mean_speed", "mean speed [m/s]", "f2"))


def _num(x: float, kind: str) -> str:
    if not math.isfinite(x):
        return "-"
    return f"{100.0 * x:.1f}%" if kind == "pct" else f"{x:.2f}"


PROPORTIONS = {"failure_rate": ("routed_failed", "routed_passed"),
               "reversed_share": ("reversed", "changes")}
"""Proportions (-> numerator and denominator counts): the Wilson interval of the counts
pooled over seeds; every other figure: the percentile bootstrap over seeds (neolane.stats,
as the engine's own tables)."""


def _interval(rows: list[dict], key: str):
    """The mean (pooled for a proportion) and 95% interval of ``key`` over the seeds' rows."""
    from neolane import stats

    if key in PROPORTIONS:
        num, den = PROPORTIONS[key]
        return stats.pooled_proportion([r[num] for r in rows], [r[den] for r in rows])
    return stats.bootstrap_interval([r[key] for r in rows])


def _mean(rows: list[dict], key: str) -> float:
    return _interval(rows, key).mean


def tables(outcomes: list[dict], labels: list[str]) -> str:
    """The issue-style table (one row per case and inflow; per simulator: failure / LC
    per veh-km / LC per veh / reversed in 10 s / LC in first 250 m per veh / mean speed)
    and the detail
    table (means with 95% intervals (_interval), vehicles, routed vehicles past 1890 m)."""
    groups: dict = {}
    for o in outcomes:
        for label, m in o["results"].items():
            groups.setdefault((o["case"], o["inflow"], label), []).append(m)
    names = {c[0]: c[1] for c in CASES}
    order = [(c[0], inflow) for c in CASES for inflow in sorted({o["inflow"] for o in outcomes
                                                                 if o["case"] == c[0]})]
    figures = " / ".join(h.replace("off-ramp ", "") for _, h, _ in METRIC_COLUMNS)
    head = ("| scenario | inflow [veh/h/lane] | " + " | ".join(
        f"{lab}: {figures}" for lab in labels) + " |")
    lines = [head, "|---|---|" + "---|" * len(labels)]
    for case, inflow in order:
        cells = []
        for lab in labels:
            rows = groups.get((case, inflow, lab), [])
            cells.append(" / ".join(_num(_mean(rows, k), kind) if rows else "-"
                                    for k, _, kind in METRIC_COLUMNS))
        lines.append(f"| {names[case]} | {inflow:g} | " + " | ".join(cells) + " |")
    detail = ["| scenario | inflow | simulator | seeds | " + " | ".join(
        h for _, h, _ in METRIC_COLUMNS) + " | vehicles entered | routed: past 1890 m / failed /"
        " never there | run end [s] |",
        "|---|---|---|---|" + "---|" * len(METRIC_COLUMNS) + "---|---|---|"]
    for case, inflow in order:
        for lab in labels:
            rows = groups.get((case, inflow, lab), [])
            if not rows:
                continue
            cells = []
            for key, _, kind in METRIC_COLUMNS:
                mean, lo, hi, n = _interval(rows, key)
                if n == 0:
                    cells.append("-")
                elif n == 1 or not math.isfinite(lo):
                    cells.append(_num(mean, kind))
                else:
                    cells.append(f"{_num(mean, kind)} [{_num(lo, kind)}, {_num(hi, kind)}]")
            ent = np.mean([r["entered"] for r in rows])
            passed = np.mean([r["routed_passed"] for r in rows])
            failed = np.mean([r["routed_failed"] for r in rows])
            never = np.mean([r["routed_unresolved"] for r in rows])
            tend = np.mean([r["t_end"] for r in rows])
            drain = np.mean([r["t_last"] - r["t_end"] for r in rows])
            end = f"{tend:.0f}" + (f" + {drain:.0f} drain" if drain > 0.01 else "")
            detail.append(f"| {names[case]} | {inflow:g} | {lab} | {len(rows)} | "
                          + " | ".join(cells) + f" | {ent:.0f} | {passed:.1f} / {failed:.1f} / "
                          f"{never:.1f} | {end} |")
    return "\n".join(lines) + "\n\n" + "\n".join(detail) + "\n"


def sumo_reason_table(outcomes: list[dict]) -> str:
    """Shares of SUMO's lane-change reasons per case and inflow (all seeds pooled)."""
    groups: dict = {}
    for o in outcomes:
        groups.setdefault((o["case"], o["inflow"]), Counter()).update(o["checks"]["sumo_reasons"])
    kinds = ["strategic", "speedGain", "keepRight", "cooperative"]
    names = {c[0]: c[1] for c in CASES}
    lines = ["| scenario | inflow | SUMO changes | " + " | ".join(kinds) + " |",
             "|---|---|---|" + "---|" * len(kinds)]
    rank = {c[0]: k for k, c in enumerate(CASES)}
    for (case, inflow), cnt in sorted(groups.items(), key=lambda kv: (rank[kv[0][0]],
                                                                      kv[0][1])):
        total = sum(cnt.values())
        lines.append(f"| {names[case]} | {inflow:g} | {total} | " + " | ".join(
            f"{100.0 * cnt.get(k, 0) / max(total, 1):.0f}%" for k in kinds) + " |")
    return "\n".join(lines) + "\n"


# =======================================================================================
# main
# =======================================================================================

def code_version() -> str:
    """The engine code measured: the neolane package's directory, its git commit and
    whether its files differ from it ("" parts left out when git is unavailable)."""
    import neolane

    src = Path(neolane.__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(src), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "."],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return f"neolane from {src}"
    return f"neolane at commit {head}" + (" with uncommitted changes" if dirty else "")


def run_tasks(fn, tasks: list[tuple], jobs: int, describe) -> list:
    """``fn(*task)`` of every task in ``jobs`` spawned worker processes, the outcomes in
    the order they finish, each reported on stderr as ``# k/N <describe(outcome)>
    (<elapsed> s)``."""
    t0 = time.time()
    outcomes = []
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx) as pool:
        futures = [pool.submit(fn, *task) for task in tasks]
        for k, fut in enumerate(cf.as_completed(futures), 1):
            o = fut.result()
            outcomes.append(o)
            print(f"# {k}/{len(tasks)} {describe(o)} ({time.time() - t0:.0f} s)",
                  file=sys.stderr, flush=True)
    return outcomes


def report(tool: str, argv, version: str, setup: str, body: str, warn: list[str],
           tail: str, out: str | None) -> str:
    """The Markdown report of a validation script: its command line (``python -m
    validation.<tool>`` and ``argv``, None: this process's) and the code measured
    (``version``), the ``setup`` paragraph, the ``body`` (its tables), the checks that
    failed (``warn``, when any) and the ``tail`` note in parentheses; printed, and written
    to ``out`` (its folder made) when given. Returns the text."""
    argv_text = " ".join(sys.argv[1:] if argv is None else argv)
    text = f"`python -m validation.{tool} {argv_text}` ({version})\n\n{setup}\n\n{body}"
    if warn:
        text += "\nChecks that failed:\n\n" + "\n".join(f"- {w}" for w in warn) + "\n"
    text += f"\n({tail})\n"
    print(text)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per case, 1..N (default 10)")
    ap.add_argument("--horizon", type=float, default=None,
                    help="simulated time [s] (default: the scenario's; a slow incident "
                         "leaving the road ends the run earlier)")
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES),
                    help="comma-separated subset of " + ", ".join(c[0] for c in CASES))
    ap.add_argument("--inflows", default=None,
                    help="comma-separated inflows [veh/h/lane] (default: each case's: "
                         "800,1200,1400; stopped 800,1200)")
    ap.add_argument("--preset", action="append", default=None, metavar="NAME",
                    help="engine preset (repeatable; adds {'preset': NAME} to the engine's "
                         "points; default: the engine's defaults, no preset)")
    ap.add_argument("--depart-speed", default="desired",
                    help="SUMO departSpeed of the arrivals (default desired: the whole demand "
                         "enters, as in the engine; 'max' leaves ~13%% of it waiting at 1200 "
                         "veh/h/lane: see docs/lane_changes.md)")
    ap.add_argument("--v0-spread", type=float, default=None,
                    help="idm.v0_spread of every engine run (default: the preset's); SUMO "
                         "drives the first engine run's drivers")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", default=None, help="also write the Markdown tables to this file")
    args = ap.parse_args(argv)
    wanted = args.cases.split(",")
    unknown = [c for c in wanted if c not in {c[0] for c in CASES}]
    if unknown:
        ap.error(f"--cases: unknown {', '.join(unknown)}")
    seeds = list(range(1, args.seeds + 1))
    presets = args.preset or [None]
    version = code_version()  # before the runs: what they run

    tasks, labels, notes = [], [], []
    for name, _, scenario, incident, inflows in CASES:
        if name not in wanted:
            continue
        if args.inflows:
            inflows = tuple(float(x) for x in args.inflows.split(","))
        for inflow in inflows:
            point = base_point(scenario, incident, inflow, args.horizon)
            if args.v0_spread is not None:
                point["idm.v0_spread"] = args.v0_spread
            engines, n = resolve_presets(point, presets)
            for note in n:
                if note not in notes:
                    notes.append(note)
            for lab, _ in engines:
                if lab not in labels:
                    labels.append(lab)
            tasks += [(name, inflow, seed, engines, point, args.depart_speed) for seed in seeds]
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    labels = [SUMO_LABEL] + labels

    t0 = time.time()
    outcomes = run_tasks(run_seed, tasks, args.jobs,
                         lambda o: f"{o['case']} {o['inflow']:g} seed {o['seed']}")
    outcomes.sort(key=lambda o: (o["case"], o["inflow"], o["seed"]))
    wall = time.time() - t0

    # facts the table relies on, reported rather than assumed
    warn = []
    for o in outcomes:
        c = o["checks"]
        st = c["sumo_stats"]
        if st["collisions"]:
            warn.append(f"{o['case']} {o['inflow']:g} seed {o['seed']}: SUMO collisions "
                        f"{st['collisions']}")
        if c["sumo_incident_changes"] or len(c["sumo_incident_lanes"]) > 1:
            warn.append(f"{o['case']} {o['inflow']:g} seed {o['seed']}: the SUMO incident "
                        f"vehicle changed lanes")
        for lab, m in o["results"].items():
            if lab != SUMO_LABEL and m["engine_failures"] != m["routed_failed"]:
                warn.append(f"{o['case']} {o['inflow']:g} seed {o['seed']} {lab}: engine "
                            f"failures {m['engine_failures']} != from FCD {m['routed_failed']}")
    horizon = f"{args.horizon:g} s" if args.horizon else "the scenario's"
    spreads = "/".join(sorted({f"{o['checks']['v0_spread']:g}" for o in outcomes}))
    setup = (f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}), horizon {horizon}, humans only; "
             f"SUMO: native LC2013 (defaults, lcAssertive {SUMO_LC_ASSERTIVE:g}), sigma 0, "
             f"desired speeds: the engine's (idm.v0_spread {spreads}), "
             f"departSpeed {args.depart_speed}, demand up to the engine run's end, simulated "
             f"to the engine runs' last state; failure = "
             f"routed vehicle not in lane 0 at ramp_pos - fail_offset; reversed = next change "
             f"of the vehicle undoes it within {REVERSAL_WINDOW:g} s")
    body = tables(outcomes, labels)
    body += "\nSUMO's lane-change reasons (first word of `reason`, all seeds):\n\n"
    body += sumo_reason_table(outcomes)
    if notes:
        body += "\n" + "\n".join(f"Note: {n}" for n in notes) + "\n"
    sumo_wall = sum(o["results"][SUMO_LABEL]["wall"] for o in outcomes)
    report("lc_yardstick", argv, version, setup, body, warn,
           f"wall time {wall:.0f} s with {args.jobs} processes; SUMO itself "
           f"{sumo_wall:.0f} s in all", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
