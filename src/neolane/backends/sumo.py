"""SUMO backend: neolane's lane-change controllers inside Eclipse SUMO.

- :func:`run_sumo` (``run_sumo(spec, seeds) -> ndarray [len(seeds), layout.N_METRICS]``):
  the engine's runs in SUMO with the same arrivals (``arrivals.schedule``), the same
  controller and the same metric columns, so ``metrics.run_metrics`` works on each row.
- :class:`NeoController`: the controller in your own libsumo / TraCI loop.
- :func:`decide_lane_changes`: one step's decisions on a state you give it.

SUMO settings: SUMO's IDM (``carFollowModel="IDM"``, the spec's a, b, T, s0 as minGap, v0 as
maxSpeed and desiredMaxSpeed, delta, length, speedFactor 1, no speed deviation; IDM
``stepping`` = dt, i.e. one integration step per simulation step), ``--step-length dt``,
``--step-method.ballistic``, ``--time-to-teleport -1``, ``--eager-insert`` (a blocked
lane does not block the other lanes' insertions: per-lane queues, like the engine).
Every lane change of a counted vehicle is decided by our controller (the engine's own
compiled lane-change phase, ``controller.phase.lane_change_phase``, called from
:func:`decide_step`) on the state read from variable subscriptions, and
requested with ``changeLane``; SUMO's own lane changing is off
(:data:`LANE_CHANGE_MODE_NEO`). The broadcast is the engine's
(``controller.broadcast.update_broadcast``) on the engine's lane layout. Acceleration noise is *not*
reproduced (runs are noise-free; a warning is issued when ``idm.accel_noise > 0``).
See docs/validation.md for the measured differences with the engine.

libsumo is imported lazily (inside the functions), so importing this module needs only
numpy and numba.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
from numba import njit

from neolane.arrivals import schedule
from neolane.controller.insertion import insert_speed
from neolane.controller.phase import TARGET_LANE, lane_change_phase
from neolane.controller.record import pack_run, pack_weights
from neolane.layout import (
    CAV, DISTANCE, EARLY_CHANGES, EARLY_DISTANCE, ENTERED, EXITED_END, EXITED_RAMP, FAILED,
    FAILURES, GUARD, HUMAN, INCIDENT, INCIDENT_EXIT, LANE_CHANGES, MAIN, N_METRICS, N_PER_CLASS,
    RAMP, REDUCED_INSERT, RELEASED, REVERSAL_WINDOW, REVERSED, REVERSED_QUICK, ROUTED, SLOW_SPEED,
    SLOW_TIME, SPEED_SUM, T_END, VEH_STEPS, WAITING,
)
from neolane.controller.broadcast import (
    BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID, empty_broadcast, update_broadcast,
)
from neolane.settings import ParamError, RunSpec

INF = math.inf

__all__ = ["run_sumo", "run_one", "NeoController", "decide_lane_changes", "decide_step",
           "LANE_CHANGE_MODE_NEO", "LC_ASSERTIVE", "INCIDENT_ID", "import_sumo", "sumo_binary",
           "vtype_xml", "types_file", "vehicle_id"]


@njit(cache=True)
def decide_step(p, weights, use_bc, ids, lanes, xs, vs, cls, route, next_lc, t, step, seed,
                bc, controlled, out_id, out_target, wish):
    """Lane-change requests of one step.

    p: the run record (controller.record.pack_run); weights: the per-class matrix; use_bc:
    update the broadcast (``controller.broadcast.update_broadcast``: at every
    round(detection.period / dt)-th step; its
    own ``p.use_bc`` is not read); ids, lanes, xs [m], vs [m/s]: the
    vehicles on the main road (id 0 is the incident vehicle when present); cls, route,
    next_lc [s], controlled: per-id arrays (size >= max id + 1); t [s], step: the time and
    index of this step; bc: the broadcast vector (updated in place, held between updates);
    wish [ids, 3]: the wanted directions, since when and their accumulated gains
    (controller.phase.wish_hold), held between steps.
    Writes the accepted requests (id, target lane) to out_id/out_target; returns their count.
    """
    n = ids.shape[0]
    nl = p.road_n_lanes
    cap = cls.shape[0]
    front = cap
    back = cap + 1
    x = np.full(cap + 2, -INF)  # x[back] stays -INF
    v = np.zeros(cap + 2)
    x[front] = INF
    lane = np.zeros(cap, np.int64)
    for j in range(n):
        x[ids[j]] = xs[j]
        v[ids[j]] = vs[j]
        lane[ids[j]] = lanes[j]
    # lanes front to back (decreasing x; equal x: in the order given, the sort is stable)
    srt = np.argsort(-xs, kind="mergesort")
    order = np.empty((nl, n + 2), np.int64)
    order[:, 0] = front
    cnt = np.zeros(nl, np.int64)
    for jj in range(n):
        j = srt[jj]
        ln = lanes[j]
        cnt[ln] += 1
        order[ln, cnt[ln]] = ids[j]
    for ln in range(nl):
        order[ln, cnt[ln] + 1] = back
    # 1. broadcast (the engine's: invalid while id 0 is not on the road)
    if use_bc:
        update_broadcast(p, order, cnt, x, v, step, seed, bc)
    # 2. the engine's lane-change phase (decisions, then application with re-check)
    want = np.zeros(cap, np.int64)
    cands = np.empty(n, np.int64)
    out_from = np.empty(n, np.int64)
    out_reason = np.empty(n, np.int64)
    advice = np.full(cap, INF)  # never set: merging is refused in this backend
    v0 = np.full(cap + 2, p.idm_v0)  # idm.v0_spread is refused in this backend
    n_out = lane_change_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                              controlled, t, bc, want, cands, out_id, out_from, out_reason,
                              advice, wish, np.zeros(0, np.int64))
    for c in range(n_out):
        out_target[c] = lane[out_id[c]]
    return n_out


# =======================================================================================
# SUMO access (imported lazily)
# =======================================================================================

LANE_CHANGE_MODE_NEO = 512
"""laneChangeMode of a vehicle whose lane changes our controller decides: bits 0-7 zero (no
strategic, cooperative, speed-gain or keep-right changes of SUMO's own), bits 9-8 = 10
(SUMO executes a TraCI request only when it respects the speed and brake gaps of others)."""
LC_ASSERTIVE = 100.0
"""lcAssertive of the vTypes in :func:`run_sumo`: SUMO divides its own required lane-change
gaps (IDM's v T + v dv / (2 sqrt(a b)), 24 m at 20 m/s) by this, so its check is only a
backstop (it still refuses a change closer than minGap to the new leader or follower)
and our controller's MOBIL criterion (b_safe) decides. With SUMO's default 1, SUMO refused
36-46% of the requests at 800 veh/h/lane and speeds fell 1.8-5.6% below the engine's
(docs/validation.md, Table 3: full runs, 10 seeds, the engine's insertion); with 100 it
refuses 0.2-0.3% in free flow (Table 2)."""
LANE_CHANGE_MODE_NONE = 0
"""laneChangeMode of the incident vehicle: no lane changes at all."""


def import_sumo():
    """``libsumo`` (one simulation per process), or ParamError without the sumo extra."""
    try:
        # libsumo prints a pyarrow-version warning on stdout at import: keep stdout clean
        # (e.g. for JSON output) by sending it to stderr
        with contextlib.redirect_stdout(sys.stderr):
            import libsumo
        import sumolib  # noqa: F401  (part of the extra; the network tools need it)
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ParamError("backend sumo: needs the sumo extra: pip install 'neolane[sumo]'") from exc
    return libsumo


def _edge_index(edges, x: float) -> int:
    """Index in ``edges`` (the main road as (edge id, x of its start [m]) in driving order)
    of the edge holding position x [m]: the last one starting at or before x (the first
    when none does)."""
    k = 0
    for n, (_, start) in enumerate(edges):
        if x >= start:
            k = n
    return k


def sumo_binary() -> str:
    """Path of the ``sumo`` binary (for libsumo.start's argument list)."""
    from neolane.backends.sumo_network import sumo_tool

    return sumo_tool("sumo")


# =======================================================================================
# The controller inside a TraCI / libsumo loop
# =======================================================================================

class NeoController:
    """Lane changes of SUMO vehicles decided by neolane's controller (MOBIL + NEO).

    Use in your own libsumo (or traci) loop on a straight highway::

        ctl = NeoController(spec, main_edges=[("main", 0.0)], incident_id="inc")
        while ...:
            ctl.step()                 # decide on the state at t, send changeLane requests
            libsumo.simulationStep()   # SUMO moves the vehicles and executes the requests

    spec: the RunSpec whose lane-change parameters (``spec.lc``), IDM table (``spec.idm``,
    used inside the incentive), weights (``spec.human``, ``spec.cav``), road (``n_lanes``,
    ``ramp_pos``, ``fail_offset``) and broadcast rules (``spec.detection``) are used.
    main_edges: the main road as (edge id, x of its start [m]) in driving order (lane i of
    one edge must continue into lane i of the next); default from the spec's road as built
    by :func:`neolane.backends.sumo_network.build_network`. ramp_edge: the off-ramp edge
    (None: no ramp). incident_id: the SUMO id of the incident vehicle (for the broadcast;
    its lane changes are switched off). classify(vid) -> (cls, routed) or None: the class
    (``codes.HUMAN`` / ``codes.CAV``) of a new vehicle and whether it heads for the off-ramp;
    None leaves the vehicle to SUMO (it is still seen as a neighbour). The default:
    vType id containing "cav" is a CAV, a route ending on ``ramp_edge`` is routed.
    sumo: the libsumo or traci module (default libsumo). seed: seeds the broadcast noise.
    execution: "changeLane" (default; SUMO executes the request in its lane-change phase,
    after the move of the step, with its own gap check) or "moveTo" (the vehicle is moved
    to the target lane at once, before SUMO's next move, as in the engine; no SUMO check:
    for validation).

    Routed vehicles: a routed vehicle that is not in lane 0 at ramp_pos - fail_offset has
    failed (``failed`` counts it) and, when its route ends on the off-ramp, is sent to the
    end of the main road (``setRoute``); a routed vehicle in lane 0 there is committed
    and, when its route does not already end on the off-ramp, sent to it (``setRoute``).
    ``exited_ramp`` counts routed vehicles seen on the off-ramp edge. Counters
    (``lane_changes``, ``failed``, ``exited_ramp``) are per class [HUMAN, CAV];
    ``lane_change_log`` lists the executed changes (time, id, from, to, x).
    """

    def __init__(self, spec: RunSpec, *, main_edges=None, ramp_edge: str | None = "auto",
                 incident_id: str | None = None, classify=None, sumo=None, seed: int = 0,
                 lane_change_mode: int = LANE_CHANGE_MODE_NEO, execution: str = "changeLane"):
        from neolane.backends import sumo_network as net

        if execution not in ("changeLane", "moveTo"):
            raise ParamError(f"execution: must be 'changeLane' or 'moveTo', got {execution!r}")
        for name in ("merge_distance", "yield_decel"):
            if getattr(spec.lc, name) > 0.0:
                raise ParamError(f"lc.{name}: the SUMO backend does not apply the merging "
                                 "speed advice (controller.merging); must be 0 there")
        if spec.sim.drain:
            raise ParamError("sim.drain: not supported by the SUMO backend; must be false")
        if spec.idm.v0_spread > 0.0:
            raise ParamError("idm.v0_spread: the SUMO backend drives every vehicle at idm.v0 "
                             "(speedFactor 1); must be 0 there")
        self.execution = execution

        self.sumo = sumo if sumo is not None else import_sumo()
        c = self.sumo.constants  # libsumo's and traci's are the same numbers
        self._vars = (c.VAR_ROAD_ID, c.VAR_LANE_INDEX, c.VAR_LANEPOSITION, c.VAR_SPEED)
        self.spec = spec
        self.edges = dict(main_edges if main_edges is not None else net.main_edges(spec))
        if ramp_edge == "auto":
            ramp_edge = net.RAMP_EDGE if net.has_ramp_edge(spec) else None
        self.ramp_edge = ramp_edge
        self.incident_id = incident_id
        self.classify = classify or self._default_classify
        self.seed = int(seed)
        self.lane_change_mode = int(lane_change_mode)
        self.p = pack_run(spec)[()]
        self.weights = pack_weights(spec)
        self.use_bc = spec.reads_broadcast and incident_id is not None
        self.bc = empty_broadcast(spec.road.n_lanes)
        self.dt = float(spec.sim.dt)
        # per-vehicle state, indexed by an internal id (0: the incident vehicle)
        self.index: dict[str, int] = {}
        self.names: list[str] = ["" if incident_id is None else incident_id]
        self._cap = 64
        self.cls = np.full(self._cap, -1, np.int64)
        self.route = np.zeros(self._cap, np.int64)
        self.next_lc = np.zeros(self._cap)
        self.wish = np.zeros((self._cap, 3))  # wanted direction, since when [s], gain [s]
        self.controlled = np.zeros(self._cap, np.int64)
        self.to_ramp = np.zeros(self._cap, np.bool_)
        self.last_lane = np.full(self._cap, -1, np.int64)
        self.done = np.zeros(self._cap, np.bool_)  # left the main road (ramp) or arrived
        if incident_id is not None:
            self.cls[0] = INCIDENT  # registered in index as 0 when it departs
        # counters (per class: HUMAN, CAV)
        self.lane_changes = np.zeros(2, np.int64)
        self.requests = 0
        self.failed = np.zeros(2, np.int64)
        self.exited_ramp = np.zeros(2, np.int64)
        self.lane_change_log: list[tuple] = []  # (time, id, from, to, x)
        self.failed_ids: list[str] = []
        self.ramp_ids: list[str] = []
        self.state = None  # (ids, lanes, xs, vs) of the last observation
        self.departed: list[str] = []  # of the last observation (see observe)
        self.arrived: list[str] = []
        self._out_id = np.zeros(0, np.int64)
        self._out_target = np.zeros(0, np.int64)

    # -- registration -------------------------------------------------------------------
    def _default_classify(self, vid: str):
        vtype = self.sumo.vehicle.getTypeID(vid)
        cls = CAV if "cav" in vtype.lower() else HUMAN
        routed = (self.ramp_edge is not None
                  and self.sumo.vehicle.getRoute(vid)[-1] == self.ramp_edge)
        return cls, routed

    def _grow(self, need: int) -> None:
        if need < self._cap:
            return
        cap = max(need + 1, 2 * self._cap)
        for name, fill in (("cls", -1), ("route", 0), ("next_lc", 0.0), ("controlled", 0),
                           ("to_ramp", False), ("last_lane", -1), ("done", False)):
            old = getattr(self, name)
            new = np.full(cap, fill, old.dtype)
            new[: self._cap] = old
            setattr(self, name, new)
        wish = np.zeros((cap, 3))
        wish[: self._cap] = self.wish
        self.wish = wish
        self._cap = cap

    def add_vehicle(self, vid: str, cls: int | None = None, routed: bool = False,
                    to_ramp: bool | None = None) -> int:
        """Register a vehicle (done automatically for departed vehicles): subscribe to its
        road, lane, position and speed; with ``cls`` (HUMAN / CAV) our controller decides
        its lane changes (laneChangeMode ``lane_change_mode``), with None it is only seen."""
        s = self.sumo
        if vid in self.index:
            return self.index[vid]
        s.vehicle.subscribe(vid, self._vars)
        if vid == self.incident_id:
            self.index[vid] = 0
            s.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_NONE)
            return 0
        i = len(self.names)
        self._grow(i)
        self.names.append(vid)
        self.index[vid] = i
        if cls is None:
            self.cls[i] = HUMAN
            self.controlled[i] = 0
        else:
            self.cls[i] = int(cls)
            self.controlled[i] = 1
            self.route[i] = RAMP if routed else MAIN
            if to_ramp is None:
                to_ramp = bool(routed and self.ramp_edge is not None
                               and s.vehicle.getRoute(vid)[-1] == self.ramp_edge)
            self.to_ramp[i] = to_ramp
            s.vehicle.setLaneChangeMode(vid, self.lane_change_mode)
        return i

    # -- one step -----------------------------------------------------------------------
    def observe(self, t: float | None = None):
        """Register departed vehicles, read the subscriptions, count executed lane changes,
        handle off-ramp failures; returns (ids, lanes, xs, vs) of the vehicles on the main
        road (internal ids; x [m] along the road, v [m/s]), also kept as ``self.state``.
        Also kept: ``departed``, the SUMO ids that departed in the last SUMO step, and
        ``arrived``, those that arrived in it (left the simulation) while registered and
        still on the main road (not gone by the off-ramp), the incident vehicle included."""
        s = self.sumo
        t = s.simulation.getTime() if t is None else float(t)
        self.departed = list(s.simulation.getDepartedIDList())
        arrived = s.simulation.getArrivedIDList()
        index = self.index
        self.arrived = [vid for vid in arrived if vid in index and not self.done[index[vid]]]
        for vid in self.departed:
            if vid in index:
                continue
            kind = None if vid == self.incident_id else self.classify(vid)
            if kind is None:
                self.add_vehicle(vid)
            else:
                self.add_vehicle(vid, kind[0], bool(kind[1]))
                self.next_lc[index[vid]] = t + self.spec.lc.insert_hold
        for vid in arrived:  # self.done: add_vehicle may have grown the arrays
            i = index.get(vid)
            if i is not None:
                self.done[i] = True
        res = s.vehicle.getAllSubscriptionResults()
        c_road, c_lane, c_pos, c_speed = self._vars
        ids, lanes, xs, vs = [], [], [], []
        index, edges, ramp = self.index, self.edges, self.ramp_edge
        for vid, r in res.items():
            i = index.get(vid)
            if i is None or self.done[i]:
                continue
            road = r.get(c_road)
            off = edges.get(road)
            if off is None:
                if road == ramp and ramp is not None and i != 0:
                    self.done[i] = True
                    if self.route[i] == RAMP and self.controlled[i]:
                        self.exited_ramp[self.cls[i]] += 1
                        self.ramp_ids.append(vid)
                continue
            ids.append(i)
            lanes.append(r[c_lane])
            xs.append(off + r[c_pos])
            vs.append(r[c_speed])
        self.state = (np.asarray(ids, np.int64), np.asarray(lanes, np.int64),
                      np.asarray(xs, np.float64), np.asarray(vs, np.float64))
        self._bookkeeping(t)
        return self.state

    def _bookkeeping(self, t: float) -> None:
        """Executed lane changes (counted, cooldown started) and, with an off-ramp, failures
        (not in lane 0 at ramp_pos - fail_offset) and commitment of routed vehicles."""
        s = self.sumo
        ids, lanes, xs, _ = self.state
        # lane i of one main edge continues as lane i of the next
        prev = self.last_lane[ids]
        for j in np.nonzero((prev >= 0) & (prev != lanes))[0]:
            i = ids[j]
            if i == 0 or not self.controlled[i]:
                continue
            self.lane_changes[self.cls[i]] += 1
            self.next_lc[i] = t - self.dt + self.spec.lc.cooldown  # decided one step ago
            self.lane_change_log.append((t, self.names[i], int(prev[j]), int(lanes[j]),
                                         float(xs[j])))
        self.last_lane[ids] = lanes
        road = self.spec.road
        if road.ramp_pos is None:
            return
        x_fail = road.ramp_pos - road.fail_offset
        for j in np.nonzero((self.route[ids] == RAMP) & (xs >= x_fail))[0]:
            i = ids[j]
            if not self.controlled[i]:
                continue
            vid = self.names[i]
            if lanes[j] != TARGET_LANE:
                self.route[i] = FAILED
                self.failed[self.cls[i]] += 1
                self.failed_ids.append(vid)
                if self.to_ramp[i]:
                    s.vehicle.setRoute(vid, self._main_from(xs[j]))
                    self.to_ramp[i] = False
            elif not self.to_ramp[i] and self.ramp_edge is not None:
                # setRoute, not changeTarget: this close to the diverge SUMO reroutes from
                # the next edge (it can no longer brake before it), whence the ramp is
                # unreachable
                s.vehicle.setRoute(vid, [self._main_from(xs[j])[0], self.ramp_edge])
                self.to_ramp[i] = True

    def _main_from(self, x: float) -> list[str]:
        """The main-road edges from the one holding position x [m] to the road end."""
        names = list(self.edges)
        return names[_edge_index(list(self.edges.items()), x):]

    def decide(self, t: float | None = None) -> int:
        """Update the broadcast, decide on the last observed state (time t [s]) and send
        the lane-change requests; returns how many were sent."""
        s = self.sumo
        t = s.simulation.getTime() if t is None else float(t)
        step = int(round(t / self.dt))
        ids, lanes, xs, vs = self.state
        n = ids.shape[0]
        if self._out_id.shape[0] < n:
            self._out_id = np.zeros(2 * n + 16, np.int64)
            self._out_target = np.zeros(2 * n + 16, np.int64)
        n_out = decide_step(self.p, self.weights, self.use_bc, ids, lanes, xs, vs, self.cls,
                            self.route, self.next_lc, t, step, self.seed, self.bc,
                            self.controlled, self._out_id, self._out_target, self.wish)
        if self.execution == "changeLane":
            for c in range(n_out):
                s.vehicle.changeLane(self.names[self._out_id[c]], int(self._out_target[c]),
                                     self.dt)
        else:  # "moveTo": at once, before SUMO's next move (as the engine; no SUMO check)
            pos = {int(i): j for j, i in enumerate(ids)}
            edges = list(self.edges.items())
            for c in range(n_out):
                i = int(self._out_id[c])
                x = float(xs[pos[i]])
                edge, start = edges[_edge_index(edges, x)]
                s.vehicle.moveTo(self.names[i], f"{edge}_{int(self._out_target[c])}",
                                 x - start)
        self.requests += n_out
        return n_out

    def step(self, t: float | None = None) -> int:
        """observe() then decide(): call it between two ``simulationStep()`` calls.
        Returns the number of lane-change requests sent."""
        t = self.sumo.simulation.getTime() if t is None else float(t)
        self.observe(t)
        return self.decide(t)

    def broadcast(self) -> dict:
        """The current broadcast: valid, x_h, x_t [m], v_avg per lane [m/s]."""
        return {"valid": bool(self.bc[BC_VALID]), "x_head": float(self.bc[BC_HEAD]),
                "x_tail": float(self.bc[BC_TAIL]), "v_avg": self.bc[BC_SPEEDS:].tolist()}


def decide_lane_changes(spec: RunSpec, ids, lanes, xs, vs, classes, routes, next_change,
                        t: float, step: int = 0, seed: int = 0, broadcast=None,
                        controlled=None):
    """One step's lane-change requests of neolane's controller on a state you give it
    (no SUMO needed): ids (int, 0 = the incident vehicle), lanes, xs [m], vs [m/s] of the
    vehicles on the road; classes/routes/next_change [s]: arrays indexed by id (codes
    HUMAN / CAV / INCIDENT, MAIN / RAMP / FAILED). broadcast: a vector from
    ``neolane.controller.broadcast.empty_broadcast`` updated in place (None: no broadcast).
    Returns a list of (id, target lane), already re-checked front to back."""
    ids = np.asarray(ids, np.int64)
    classes = np.asarray(classes, np.int64)
    n_ids = classes.shape[0]
    ctrl = (np.ones(n_ids, np.int64) if controlled is None
            else np.asarray(controlled, np.int64))
    use_bc = broadcast is not None and spec.incident.kind != "none"
    bc = broadcast if broadcast is not None else empty_broadcast(spec.road.n_lanes)
    weights = pack_weights(spec)
    out_id = np.zeros(ids.shape[0] + 1, np.int64)
    out_t = np.zeros(ids.shape[0] + 1, np.int64)
    n = decide_step(pack_run(spec)[()], weights, use_bc, ids, np.asarray(lanes, np.int64),
                    np.asarray(xs, np.float64), np.asarray(vs, np.float64), classes,
                    np.asarray(routes, np.int64), np.asarray(next_change, np.float64),
                    float(t), int(step), int(seed), bc, ctrl, out_id, out_t,
                    np.zeros((n_ids, 2)))
    return [(int(out_id[k]), int(out_t[k])) for k in range(n)]


# =======================================================================================
# run_sumo: the engine's runs inside SUMO
# =======================================================================================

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


def types_file(spec: RunSpec, directory: Path, lc_assertive: float = 1.0) -> Path:
    """``directory/types.rou.xml``: the vTypes "human" and "cav" (lcAssertive
    ``lc_assertive``; with idm.v0_spread > 0 their maxSpeed is the largest desired speed,
    v0 (1 + 2 v0_spread), so that a vehicle's speedFactor sets its own), "incident" when
    the spec has one (slow: maxSpeed = its speed), and the route "through" along the main
    road (:func:`vtype_xml`)."""
    from neolane.backends import sumo_network as net

    inc = spec.incident
    cap = spec.idm.v0_max
    lines = ["<routes>",
             vtype_xml(spec, "human", spec.idm.v0, lc_assertive=lc_assertive, speed_cap=cap),
             vtype_xml(spec, "cav", spec.idm.v0, lc_assertive=lc_assertive, speed_cap=cap)]
    if inc.kind == "slow":
        lines.append(vtype_xml(spec, "incident", inc.speed))
    elif inc.kind == "stopped":
        lines.append(vtype_xml(spec, "incident", spec.idm.v0))
    edges = [e for e, _ in net.main_edges(spec)]
    lines.append(f'    <route id="through" edges="{" ".join(edges)}"/>')
    lines.append("</routes>")
    path = directory / "types.rou.xml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_one(spec: RunSpec, seed: int, *, record: bool = False,
            lc_assertive: float = LC_ASSERTIVE, insertion: str = "engine",
            execution: str = "changeLane") -> dict:
    """One run in SUMO. insertion: "sumo" (SUMO inserts each arrival at its time with
    departPos 0, departSpeed "max") or "engine" (the engine's per-lane queues and
    insertion-speed rule computed behind the lane's last vehicle extrapolated over the
    step, the vehicle then added with that departSpeed). lc_assertive: SUMO's lcAssertive
    of the vTypes (the controlled vehicles have laneChangeMode :data:`LANE_CHANGE_MODE_NEO`);
    execution: see :class:`NeoController`. SUMO runs with ``--collision.action warn``
    (collisions are only counted, in the ``GUARD`` column) and
    ``--collision.check-junctions true``.
    Returns {"metrics": raw row [N_METRICS], "controller": the NeoController,
    "inserted": list of (id, time of the state it first appears in, lane, class, route),
    "incident_positions": list of x [m] and "fcd": list of (t, id, lane, x, v) rows (both
    when ``record``), "arrivals": the schedule}."""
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


INCIDENT_ID = "incident"
"""SUMO id (and vType) of the incident vehicle in :func:`run_one`."""


def vehicle_id(k: int) -> str:
    """SUMO id of arrival k (the engine's vehicle id k + 1)."""
    return f"v{k + 1}"


def _engine_insertion(s, spec, p, arr, classes, queues, released, state, t_new) -> int:
    """The engine's insertion rule done here: release the arrivals due by t_new into
    per-lane FIFO queues and add the head of each queue at x = 0 with the engine's
    insertion speed (``controller.insertion.insert_speed`` behind the lane's last vehicle,
    as observed before SUMO's move), or keep it waiting. p: the run record
    (controller.record). Returns the new
    released count."""
    while released < len(arr) and arr.times[released] <= t_new + 1e-9:
        queues[int(arr.lanes[released])].append(released)
        released += 1
    ids, lanes, xs, vs = state
    for ln, queue in enumerate(queues):
        if not queue:
            continue
        m = lanes == ln
        if m.any():
            j = int(np.argmin(np.where(m, xs, np.inf)))
            # SUMO inserts after its move: the last vehicle extrapolated at constant speed
            x_last = float(xs[j]) + float(vs[j]) * spec.sim.dt
            speed = insert_speed(x_last - spec.idm.length, float(vs[j]), p, spec.idm.v0)
        else:
            speed = spec.idm.v0
        if speed < 0.0:
            continue
        k = queue.pop(0)
        vid = vehicle_id(k)
        s.vehicle.add(vid, "through", typeID="cav" if classes[vid][0] == CAV else "human",
                      depart="now", departLane=str(ln), departPos="0",
                      departSpeed=repr(float(speed)))
    return released


def _drive(s, spec: RunSpec, seed: int, steps: int, record: bool,
           insertion: str = "sumo", execution: str = "changeLane") -> dict:
    from neolane.backends import sumo_network as net

    arr = schedule(spec, seed)
    inc = spec.incident
    dt = spec.sim.dt
    if inc.kind != "none":
        edges = net.main_edges(spec)
        edge, start = edges[_edge_index(edges, inc.pos)]
        pos = inc.pos - start
        speed = 0.0 if inc.kind == "stopped" else inc.speed
        s.vehicle.add(INCIDENT_ID, "through", typeID="incident", depart="0",
                      departLane=str(inc.lane), departPos=repr(pos), departSpeed=repr(speed))
        if inc.kind == "stopped":
            s.vehicle.setStop(INCIDENT_ID, edge, pos=pos, laneIndex=inc.lane,
                              duration=1e9, startPos=max(0.0, pos - 1.0))
    classes = {}
    for k in range(len(arr)):
        vid = vehicle_id(k)
        cls = int(arr.classes[k])
        routed = int(arr.routes[k]) == RAMP
        classes[vid] = (cls, routed)
        if insertion == "sumo":
            s.vehicle.add(vid, "through", typeID="cav" if cls == CAV else "human",
                          depart=repr(float(arr.times[k])), departLane=str(int(arr.lanes[k])),
                          departPos="0", departSpeed="max")
    queues = [[] for _ in range(spec.road.n_lanes)]
    released = 0
    ctl = NeoController(spec, incident_id=INCIDENT_ID if inc.kind != "none" else None,
                        classify=lambda vid: classes[vid], sumo=s, seed=seed,
                        execution=execution)
    out = np.zeros(N_METRICS)
    inserted, incident_positions, fcd = [], [], []
    v0 = spec.idm.v0
    t_end = steps * dt
    incident_exited = False
    collisions = 0

    def count(cls, col, amount=1.0):
        out[cls * N_PER_CLASS + col] += amount

    s.simulationStep()  # SUMO call 0: the initial insertion at t = 0
    for k in range(steps + 1):
        t = k * dt  # the state after the step that ended at t
        collisions += s.simulation.getCollidingVehiclesNumber()
        ids, lanes, xs, vs = ctl.observe(t)
        for vid in ctl.arrived:  # at the road end (or the incident vehicle)
            if vid == INCIDENT_ID:
                incident_exited = True
            else:
                count(classes[vid][0], EXITED_END)
        departed = [v for v in ctl.departed if v != INCIDENT_ID]
        pos = {int(i): j for j, i in enumerate(ids)}
        new = np.zeros(0, np.int64)
        if departed:
            new = np.array([ctl.index[v] for v in departed], np.int64)
            for vid, i in zip(departed, new):
                cls, routed = classes[vid]
                count(cls, ENTERED)
                if routed:
                    count(cls, ROUTED)
                j = pos.get(int(i))
                if j is not None and vs[j] < v0 - 1e-6:
                    out[REDUCED_INSERT] += 1.0
                inserted.append((vid, t, int(lanes[j]) if j is not None else -1, cls,
                                 RAMP if routed else MAIN))
        if k > 0:
            _speed_sums(out, ctl, ids, vs, new)
        if record:
            for jj in range(ids.shape[0]):
                fcd.append((t, ctl.names[ids[jj]], int(lanes[jj]), float(xs[jj]),
                            float(vs[jj])))
            if 0 in pos and inc.kind != "none":
                incident_positions.append(float(xs[pos[0]]))
        if incident_exited and spec.sim.stop_when_incident_exits:
            t_end = t
            break
        if k == steps:
            break
        ctl.decide(t)
        if insertion == "engine":
            released = _engine_insertion(s, spec, ctl.p, arr, classes, queues, released,
                                         ctl.state, t + dt)
        s.simulationStep()
    _change_diagnostics(out, [r for r in ctl.lane_change_log if r[1] in classes], classes)
    for c in (HUMAN, CAV):
        out[c * N_PER_CLASS + LANE_CHANGES] = ctl.lane_changes[c]
        out[c * N_PER_CLASS + FAILURES] = ctl.failed[c]
        out[c * N_PER_CLASS + EXITED_RAMP] = ctl.exited_ramp[c]
    released = int(np.sum(arr.times <= t_end + 1e-9))
    entered = out[HUMAN * N_PER_CLASS + ENTERED] + out[CAV * N_PER_CLASS + ENTERED]
    out[T_END] = t_end
    out[RELEASED] = released
    out[WAITING] = released - entered
    out[GUARD] = collisions
    out[INCIDENT_EXIT] = 1.0 if incident_exited else 0.0
    return {"metrics": out, "controller": ctl, "inserted": inserted,
            "incident_positions": incident_positions, "fcd": fcd, "arrivals": arr}


def _speed_sums(out, ctl, ids, vs, new) -> None:
    """Speed sums of the step that just ended: every vehicle on the main road except the
    incident vehicle and the vehicles inserted in that step (the incident vehicle, id 0, is
    never controlled); its distance as speed x dt, and the time below SLOW_SPEED."""
    cls = ctl.cls[ids]
    keep = ctl.controlled[ids] == 1
    if new.shape[0]:
        keep &= ~np.isin(ids, new)
    for c in (HUMAN, CAV):
        m = keep & (cls == c)
        out[c * N_PER_CLASS + SPEED_SUM] += float(vs[m].sum())
        out[c * N_PER_CLASS + VEH_STEPS] += float(m.sum())
        out[c * N_PER_CLASS + DISTANCE] += float(vs[m].sum()) * ctl.dt
        out[c * N_PER_CLASS + SLOW_TIME] += float(np.sum(vs[m] < SLOW_SPEED)) * ctl.dt


def _change_diagnostics(out, log, classes) -> None:
    """REVERSED, REVERSED_QUICK and EARLY_CHANGES of the lane-change log (t, id, from, to,
    x) of the controlled vehicles (layout.py's definitions, as in the engine)."""
    last = {}
    for t, vid, origin, target, x in log:
        col = classes[vid][0] * N_PER_CLASS
        prev = last.get(vid)
        if prev is not None and target == prev[1]:
            out[col + REVERSED] += 1.0
            if t - prev[0] <= REVERSAL_WINDOW + 1e-9:
                out[col + REVERSED_QUICK] += 1.0
        if x < EARLY_DISTANCE:
            out[col + EARLY_CHANGES] += 1.0
        last[vid] = (t, origin)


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
