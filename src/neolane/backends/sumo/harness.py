"""The engine's runs inside SUMO: :func:`run_sumo` and :func:`run_one` (the same arrivals,
the insertion at each entrance, the vehicle types, the incident vehicles (backends.sumo.
incidents: several, with a lifetime) and the metric columns, by neolane.accounting's
rules), on the paper's road and on corridor roads (settings.geometry: on-ramps,
off-ramps, closures)."""

from __future__ import annotations

import math
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from neolane.accounting import (
    add_distance, entered, insert_head, n_due, release, run_columns, vehicle_steps,
)
from neolane.arrivals import schedule
from neolane.backends.sumo.access import import_sumo, sumo_binary
from neolane.backends.sumo.adapter import end_waits
from neolane.backends.sumo.controller import NeoController
from neolane.backends.sumo.incidents import (
    INCIDENT_ID, ends, incident_ids, remove_ended, route_lines,
)
from neolane.layout import (
    CAV, END_ZONE, EXITED_END, GUARD, HUMAN, MAIN, N_METRICS, N_PER_CLASS, RAMP, SLOW_SPEED,
)
from neolane.settings import ParamError, RunSpec
from neolane.settings.geometry import Geometry
from neolane.sumo_names import road_layout

INF = math.inf

LC_ASSERTIVE = 100.0
"""lcAssertive of the vTypes in :func:`run_sumo`: SUMO divides its own required lane-change
gaps (IDM's v T + v dv / (2 sqrt(a b)), 24 m at 20 m/s) by this, so its check is only a
backstop (it still refuses a change closer than minGap to the new leader or follower)
and our controller's MOBIL criterion (b_safe) decides. With SUMO's default 1, SUMO refused
36-46% of the requests at 800 veh/h/lane and speeds fell 1.8-5.6% below the engine's
(docs/validation.md, Table 3: full runs, 10 seeds, the engine's insertion); with 100 it
refuses 0.2-0.3% in free flow (Table 2)."""


def vtype_xml(spec: RunSpec, vid: str, max_speed: float, emergency_decel: float = 9.0,
              lc_assertive: float = 1.0, speed_cap: float | None = None) -> str:
    """A vType with SUMO's IDM set to the spec's table (speedFactor 1, no speed deviation),
    desiredMaxSpeed ``max_speed`` [m/s]; its maxSpeed is ``speed_cap`` (default max_speed),
    which a vehicle's own speedFactor > 1 needs above max_speed."""
    p = spec.idm
    cap = max_speed if speed_cap is None else speed_cap
    return (f'    <vType id="{vid}" carFollowModel="IDM" accel="{p.a}" decel="{p.b}" '
            f'emergencyDecel="{max(emergency_decel, p.b)}" tau="{p.T}" minGap="{p.s0}" '
            f'maxSpeed="{cap}" desiredMaxSpeed="{max_speed}" delta="{p.delta}" '
            f'stepping="{spec.sim.dt}" length="{p.length}" speedFactor="1" speedDev="0" '
            f'sigma="0" laneChangeModel="LC2013" lcAssertive="{lc_assertive}"/>')


THROUGH = "through"
"""Route along the main road from x = 0 to its end (:func:`types_file`)."""


def entrance_routes(spec: RunSpec) -> list[tuple[str, list[str]]]:
    """(route id, edges) per entrance of the road (Geometry.entrances): :data:`THROUGH`
    at x = 0, ``onramp1``, ``onramp2``, ... from each on-ramp's edge to the road end."""

    lay = road_layout(spec)
    routes, k = [], 0
    for _, pos in Geometry.of(spec).entrances:
        if pos == 0.0:
            routes.append((THROUGH, lay.route(0.0)))
        else:
            k += 1
            routes.append((f"onramp{k}", lay.route(pos)))
    return routes


def types_file(spec: RunSpec, directory: Path, lc_assertive: float = 1.0) -> Path:
    """``directory/types.rou.xml``: the vTypes "human" and "cav" (lcAssertive
    ``lc_assertive``; with idm.v0_spread > 0 their maxSpeed is the largest desired speed,
    v0 (1 + 2 v0_spread), so that a vehicle's speedFactor sets its own), the route
    "through" along the main road, one from each on-ramp (:func:`entrance_routes`), and
    the incident vehicles of spec.incident.all with their vTypes and routes
    (backends.sumo.incidents.route_lines; :func:`vtype_xml`)."""

    cap = spec.idm.v0_max
    lines = ["<routes>",
             vtype_xml(spec, "human", spec.idm.v0, lc_assertive=lc_assertive, speed_cap=cap),
             vtype_xml(spec, "cav", spec.idm.v0, lc_assertive=lc_assertive, speed_cap=cap)]
    routes = dict(entrance_routes(spec))
    routes[THROUGH] = road_layout(spec).route(0.0)
    lines += [f'    <route id="{rid}" edges="{" ".join(edges)}"/>'
              for rid, edges in routes.items()]
    defs, vehicles = route_lines(spec, vtype_xml, THROUGH)
    lines += defs + vehicles
    lines.append("</routes>")
    path = directory / "types.rou.xml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_one(spec: RunSpec, seed: int, *, record: bool = False,
            lc_assertive: float = LC_ASSERTIVE, insertion: str = "engine",
            execution: str = "changeLane") -> dict:
    """One run in SUMO. Each arrival enters at its entrance (Geometry.entrances: a main
    lane at x = 0, or an on-ramp's acceleration lane at its start) on the route from
    there to the road end (:func:`entrance_routes`; a routed vehicle is sent to its
    off-ramp by :class:`NeoController`). insertion: "sumo" (SUMO inserts each arrival at
    its time, departSpeed "max") or "engine" (the engine's per-entrance queues and
    insertion-speed rule computed behind the entrance's leader extrapolated over the
    step, :func:`_engine_insertion`, the vehicle then added with that departSpeed).
    SUMO never teleports (``--time-to-teleport -1``): a vehicle at the end of its lane
    waits there for a gap, as in the engine. lc_assertive: SUMO's lcAssertive
    of the vTypes (the controlled vehicles have laneChangeMode :data:`LANE_CHANGE_MODE_NEO`);
    execution: see :class:`NeoController`. SUMO runs with ``--collision.action warn``
    (collisions are only counted, in the ``GUARD`` column) and
    ``--collision.check-junctions true``.
    Returns {"metrics": raw row [N_METRICS], "controller": the NeoController,
    "inserted": list of (id, time of the state it first appears in, lane (the
    simulation's), class, route),
    "incident_positions": list of x [m] of the first incident vehicle and "fcd": list of
    (t, id, lane, x, v) rows, incident vehicles while on the road (both when ``record``),
    "arrivals": the schedule}.
    Incidents with a lifetime and several incidents: backends.sumo.incidents; the V2X
    reception: :class:`NeoController` with the engine's vehicle ids (arrival k: k + 1,
    incident vehicle k of spec.incident.all: 0, then n_arrivals + k), so the reception
    draws are the engine's."""
    from neolane.backends import sumo_network as net

    s = import_sumo()
    if insertion not in ("sumo", "engine"):
        raise ParamError(f"backend sumo: insertion must be 'sumo' or 'engine', got {insertion!r}")
    if spec.idm.accel_noise > 0.0:
        warnings.warn("backend sumo: acceleration noise is not reproduced in SUMO; the run is "
                      "noise-free (set idm.accel_noise = 0 to silence this)", stacklevel=2)
    network = net.build_network(spec)
    tmp = Path(tempfile.mkdtemp(prefix="neolane-sumo-run-"))
    try:
        types = types_file(spec, tmp, lc_assertive)
        dt = spec.sim.dt
        steps = spec.sim.n_steps
        args = [sumo_binary(), "-n", str(network), "-r", str(types),
                "--step-length", str(dt), "--step-method.ballistic", "true",
                "--time-to-teleport", "-1", "--eager-insert", "true",
                "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
                "--collision.action", "warn", "--collision.check-junctions", "true",
                "--seed", str(int(seed) % (2 ** 31)), "--begin", "0",
                "--end", str(steps * dt + 10 * dt)]
        s.start(args)
        try:
            return _drive(s, spec, seed, steps, record, insertion, execution)
        finally:
            s.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def vehicle_id(k: int) -> str:
    """SUMO id of arrival k (the engine's vehicle id k + 1)."""
    return f"v{k + 1}"


def _entrances(spec: RunSpec) -> list[tuple]:
    """Per entrance (Geometry.entrances): (the simulation's lane, pos [m], the end of that
    lane's stretch there [m] (+inf: to the road end), the SUMO route, edge id, SUMO's lane
    index there, departPos [m], whether it is an on-ramp's)."""

    geo = Geometry.of(spec)
    lay = road_layout(spec)
    out = []
    for (ln, pos), (route, _) in zip(geo.entrances, entrance_routes(spec)):
        e = lay.main[lay.edge_at(pos)]
        out.append((ln, pos, geo.lane_end(ln, pos), route, e.id, ln - e.lane0, pos - e.start,
                    ln < geo.aux))
    return out


def _engine_insertion(s, spec, p, arr, classes, queues, released, state, t_new,
                      entrances) -> int:
    """The engine's insertion rule done here (neolane.accounting: release, insert_head):
    release the arrivals due by t_new into per-entrance FIFO queues (queues: the queue,
    q_head and q_tail arrays and the desired speeds by id) and add the head of each
    queue at its entrance (lane l, pos: :func:`_entrances`) with the engine's insertion
    speed behind its leader, or keep it waiting. The leader is the nearest vehicle of l
    at or ahead of pos, as observed before SUMO's move and extrapolated over the step at
    constant speed (SUMO inserts after its move), when within the stretch holding pos,
    else that stretch's end as a stopped obstacle (where it ends before the road end).
    p: the run record (controller.record). Returns the new released count."""
    queue, q_head, q_tail, v0s = queues
    released = release(arr.times, arr.lanes, released, t_new, queue, q_tail)
    ids, lanes, xs, vs = state
    dt, length = spec.sim.dt, spec.idm.length
    for e, (ln, pos, end, route, _, sumo_lane, depart_pos, _) in enumerate(entrances):
        x_ahead, v_lead = INF, 0.0  # an empty lane: free road
        ahead = (lanes == ln) & (xs + vs * dt >= pos)
        if ahead.any():
            j = int(np.argmin(np.where(ahead, xs, np.inf)))
            x_ahead, v_lead = float(xs[j]) + float(vs[j]) * dt, float(vs[j])
        if x_ahead > end:
            x_ahead, v_lead = end + length, 0.0
        i, speed = insert_head(p, queue, q_head, q_tail, e, x_ahead - length - pos, v_lead,
                               v0s)
        if i < 0:
            continue
        vid = vehicle_id(i - 1)
        s.vehicle.add(vid, route, typeID="cav" if classes[vid][0] == CAV else "human",
                      depart="now", departLane=str(sumo_lane), departPos=repr(depart_pos),
                      departSpeed=repr(float(speed)))
    return released


def _drive(s, spec: RunSpec, seed: int, steps: int, record: bool,
           insertion: str = "sumo", execution: str = "changeLane") -> dict:

    arr = schedule(spec, seed)
    dt = spec.sim.dt
    entrances = _entrances(spec)
    # the engine's ids: arrival k is k + 1, incident vehicle k 0, then n_arrivals + k
    incidents = {vid: 0 if k == 0 else len(arr) + k
                 for k, vid in enumerate(incident_ids(spec))}
    pending = ends(spec)  # incident vehicles to remove at their end
    classes = {}
    for k in range(len(arr)):
        vid = vehicle_id(k)
        cls = int(arr.classes[k])
        routed = int(arr.routes[k]) == RAMP
        classes[vid] = (cls, routed, int(arr.ramps[k]), int(arr.lanes[k]))
        if insertion == "sumo":
            _, _, _, route, _, sumo_lane, depart_pos, _ = entrances[int(arr.lanes[k])]
            s.vehicle.add(vid, route, typeID="cav" if cls == CAV else "human",
                          depart=repr(float(arr.times[k])), departLane=str(sumo_lane),
                          departPos=repr(depart_pos), departSpeed="max")
    ne = len(entrances)
    queues = (np.zeros((ne, len(arr)), np.int64), np.zeros(ne, np.int64),
              np.zeros(ne, np.int64), np.full(len(arr) + 1, spec.idm.v0))
    released = 0
    ctl = NeoController(spec, incident_id=list(incidents),
                        classify=lambda vid: classes[vid][:3], sumo=s, seed=seed,
                        execution=execution,
                        ids=lambda vid: incidents[vid] if vid in incidents else int(vid[1:]))
    out = ctl.metrics  # the controller counts its columns there, the harness the others
    inserted, incident_positions, fcd = [], [], []
    v0 = spec.idm.v0
    t_end = steps * dt
    incident_exited = False
    collisions = 0

    s.simulationStep()  # SUMO call 0: the initial insertion at t = 0
    for k in range(steps + 1):
        t = k * dt  # the state after the step that ended at t
        collisions += s.simulation.getCollidingVehiclesNumber()
        remove_ended(ctl, pending, t)
        ids, lanes, xs, vs = ctl.observe(t)
        for vid in ctl.arrived:  # at the road end (or an incident vehicle)
            if vid == INCIDENT_ID:
                incident_exited = True
            elif vid not in incidents:
                out[classes[vid][0] * N_PER_CLASS + EXITED_END] += 1.0
        departed = [v for v in ctl.departed if v not in incidents]
        pos = {int(i): j for j, i in enumerate(ids)}
        new = np.zeros(0, np.int64)
        if departed:
            new = np.array([ctl.index[v] for v in departed], np.int64)
            for vid, i in zip(departed, new):
                cls, routed, _, entrance = classes[vid]
                j = pos.get(int(i))
                entered(out, cls, RAMP if routed else MAIN, v0 if j is None else float(vs[j]),
                        v0, entrances[entrance][7])
                inserted.append((vid, t, int(lanes[j]) if j is not None else -1, cls,
                                 RAMP if routed else MAIN))
        if k > 0:
            _step_sums(out, ctl, ids, lanes, xs, vs, new)
        if record:
            for jj in range(ids.shape[0]):
                fcd.append((t, ctl.names[ids[jj]], int(lanes[jj]), float(xs[jj]),
                            float(vs[jj])))
            if 0 in pos and incidents:
                incident_positions.append(float(xs[pos[0]]))
        if incident_exited and spec.sim.stop_when_incident_exits:
            t_end = t
            break
        if k == steps:
            break
        ctl.decide(t)
        if insertion == "engine":
            released = _engine_insertion(s, spec, ctl.p, arr, classes, queues, released,
                                         ctl.state, t + dt, entrances)
        s.simulationStep()
    run_columns(out, t_end, n_due(arr.times, 0, t_end), incident_exited)
    out[GUARD] = collisions
    return {"metrics": out, "controller": ctl, "inserted": inserted,
            "incident_positions": incident_positions, "fcd": fcd, "arrivals": arr}


def _step_sums(out, ctl, ids, lanes, xs, vs, new) -> None:
    """The sums of the step that just ended, over every vehicle on the main road except
    the incident vehicles and the vehicles inserted in that step (incident vehicles are
    never controlled): speeds (accounting.vehicle_steps, add_distance: its speeds
    times dt) and, on a corridor road, the lane-end waits (adapter.end_waits)."""
    cls = ctl.cls[ids]
    keep = ctl.controlled[ids] == 1
    if new.shape[0]:
        keep &= ~np.isin(ids, new)
    for c in (HUMAN, CAV):
        m = keep & (cls == c)
        speed_sum = float(vs[m].sum())
        vehicle_steps(out, c, float(m.sum()), speed_sum, float(np.sum(vs[m] < SLOW_SPEED)),
                      ctl.dt)
        add_distance(out, c, speed_sum * ctl.dt)
    if ctl.geo is not None:
        end_waits(out, ctl.geo, ids, lanes, xs, vs, ctl.cls, keep, ctl.waited,
                  ctl.spec.idm.s0 + END_ZONE, ctl.dt)


def run_sumo(spec: RunSpec, seeds: list[int], *, insertion: str = "engine",
             lc_assertive: float = LC_ASSERTIVE) -> np.ndarray:
    """Simulate ``spec`` in SUMO for each seed; the raw metric matrix [len(seeds),
    layout.N_METRICS] with the engine's column definitions (``metrics.run_metrics`` works
    on each row). Runs one after the other in this process (libsumo: one at a time);
    insertion, lc_assertive: see :func:`run_one`."""
    import_sumo()
    rows = [run_one(spec, int(seed), insertion=insertion, lc_assertive=lc_assertive)["metrics"]
            for seed in seeds]
    return np.asarray(rows, np.float64).reshape(len(rows), N_METRICS)
