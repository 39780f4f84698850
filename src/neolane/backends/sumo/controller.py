"""``NeoController``: neolane's lane-change decisions for the vehicles of a running SUMO
simulation (your own libsumo / TraCI loop, or :func:`harness.run_one`'s), with the metric
columns it observes counted by the engine's rules (neolane.accounting)."""

from __future__ import annotations

import numpy as np

from neolane.accounting import add_failure, fails, lane_change
from neolane.backends.sumo.access import import_sumo
from neolane.backends.sumo.adapter import WISH_WIDTH, decide_step, phase_path
from neolane.backends.sumo.v2x import NO_RECEPTION, Reception, row_dict
from neolane.controller.broadcast import empty_broadcast
from neolane.controller.record import pack_weights, run_record
from neolane.layout import (
    CAV, EXITED_RAMP, FAILED, FAILURES, HUMAN, INCIDENT, LANE_CHANGES, MAIN, N_METRICS,
    N_PER_CLASS, RAMP,
)
from neolane.settings import ParamError, RunSpec
from neolane.settings.geometry import Geometry
from neolane.sumo_names import road_layout

LANE_CHANGE_MODE_NEO = 512
"""laneChangeMode of a vehicle whose lane changes our controller decides: bits 0-7 zero (no
strategic, cooperative, speed-gain or keep-right changes of SUMO's own), bits 9-8 = 10
(SUMO executes a TraCI request only when it respects the speed and brake gaps of others)."""
LANE_CHANGE_MODE_NONE = 0
"""laneChangeMode of the incident vehicle: no lane changes at all."""


class NeoController:
    """Lane changes of SUMO vehicles decided by neolane's controller (MOBIL + NEO).

    Use in your own libsumo (or traci) loop on a straight highway::

        ctl = NeoController(spec, main_edges=[("main", 0.0)], incident_id="inc")
        while ...:
            ctl.step()                 # decide on the state at t, send changeLane requests
            libsumo.simulationStep()   # SUMO moves the vehicles and executes the requests

    spec: the RunSpec whose lane-change parameters (``spec.lc``), IDM table (``spec.idm``,
    used inside the incentive), weights (``spec.human``, ``spec.cav``), road (its lanes,
    on-ramps, off-ramps, closures and ``fail_offset``: settings.geometry.Geometry) and
    broadcast rules (``spec.detection``) are used.
    main_edges: the main road as (edge id, x of its start [m]) in driving order, SUMO's
    lane i being the simulation's lane i on each (lane i of one edge must continue into
    lane i of the next); default: the spec's road as built by
    :func:`neolane.backends.sumo_network.build_network`, whose edges also say which
    simulation lane SUMO's lane 0 is (``Layout.lane_offsets``: on a road with on-ramps
    the acceleration lane is lane 0 and the main lanes 1..n_lanes). ramp_edge: the
    off-ramp edge ("auto": the network's off-ramp edges, one per off-ramp of the
    geometry; None: no ramp). incident_id: the SUMO id of the incident vehicle, or the ids
    of every incident vehicle of spec.incident.all in that order (for the broadcast: none
    without them; their lane changes are switched off; :meth:`remove` takes one off the
    road at its end). ids(vid) -> int: the controller's id of a SUMO vehicle (unique;
    the first incident vehicle's 0), e.g. the engine's ids (:func:`harness.run_one`:
    arrival k is k + 1, so that the V2X reception draws are the engine's); default:
    incident vehicle k is k, the others numbered in the order they depart.
    classify(vid) -> (cls, routed) or (cls,
    routed, ramp) or None: the class (``codes.HUMAN`` / ``codes.CAV``) of a new vehicle,
    whether it is routed to an off-ramp and which (an index of Geometry.offramps, default
    0); None leaves the vehicle to SUMO (it is still seen as a neighbour). The default:
    vType id containing "cav" is a CAV, a route ending on an off-ramp edge is routed to
    that one. sumo: the libsumo or traci module (default libsumo). seed: seeds the
    broadcast noise. execution: "changeLane" (default; SUMO executes the request in its
    lane-change phase, after the move of the step, with its own gap check) or "moveTo"
    (the vehicle is moved to the target lane at once, before SUMO's next move, as in the
    engine; no SUMO check: for validation).

    The decisions are the engine's on the same geometry (Geometry.compiled(): lane-end
    obstacles, changes only into lanes that exist at x, each routed vehicle's own
    off-ramp, the closure as the broadcast's blockage on a road without an incident
    vehicle) and the same broadcast: the shared one (``broadcast``) or, on the reception
    path (several blockages or a V2X reception other than ideal:
    controller.reception.needed), each vehicle's own held rows (``reception``, a
    v2x.Reception: latency, loss, range, max_age, the sidelink PRR, every incident vehicle
    and closure a row of the blockage table, the engine's compiled helpers).
    Routed vehicles: a routed vehicle that is not in its off-ramp's lane q_k at
    r_k - fail_offset has failed (``failed`` counts it) and, when its route ends on the
    off-ramp, is sent to the end of the main road (``setRoute``); a routed vehicle in q_k
    there is committed and, when its route does not already end on its off-ramp, sent to
    it (``setRoute``). ``exited_ramp`` counts routed vehicles seen on their off-ramp's
    edge (``exit_ramps``: the off-ramp index of every vehicle seen on one). Counters
    (``lane_changes``, ``failed``, ``exited_ramp``) are per class [HUMAN, CAV], read from
    ``metrics``, a row of layout.py columns holding those the controller observes
    (LANE_CHANGES, REVERSED, REVERSED_QUICK, EARLY_CHANGES, FAILURES, EXITED_RAMP; the
    rules of neolane.accounting); ``lane_change_log`` lists the executed changes (time, id,
    from, to, x).
    """

    def __init__(self, spec: RunSpec, *, main_edges=None, ramp_edge: str | None = "auto",
                 incident_id=None, classify=None, sumo=None, seed: int = 0,
                 lane_change_mode: int = LANE_CHANGE_MODE_NEO, execution: str = "changeLane",
                 ids=None):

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
        self.geometry = Geometry.of(spec)
        self.geo = None if self.geometry.plain else self.geometry.compiled()
        lay = road_layout(spec)
        # {edge id: (x of its start [m], the simulation's lane of SUMO's lane 0, its lanes)}
        if main_edges is not None:
            nl = self.geometry.n_lanes
            self.edges = {e: (float(x0), 0, nl) for e, x0 in main_edges}
        else:
            self.edges = {e.id: (e.start, e.lane0, e.n_lanes) for e in lay.main}
        self._edge_list = [(e, v[0]) for e, v in self.edges.items()]
        self._edge_pos = {e: k for k, e in enumerate(self.edges)}
        if ramp_edge == "auto":
            self.ramp_edges = {edge: k for k, (edge, _, _) in enumerate(lay.offramps)}
        else:
            self.ramp_edges = {} if ramp_edge is None else {ramp_edge: 0}
        # per off-ramp: (its position r_k [m], the lane q_k it is reached from)
        self.offramps = [(pos, lane) for pos, lane, _ in self.geometry.offramps]
        self.incident_ids = ((incident_id,) if isinstance(incident_id, str)
                             else tuple(incident_id or ()))
        n_inc = len(spec.incident.all)
        if self.incident_ids and len(self.incident_ids) != n_inc:
            raise ParamError(f"incident_id: the spec has {n_inc} incident vehicles "
                             f"(incident.all), got {len(self.incident_ids)} SUMO ids")
        self.incident_id = self.incident_ids[0] if self.incident_ids else None
        self.classify = classify or self._default_classify
        self.seed = int(seed)
        self.lane_change_mode = int(lane_change_mode)
        self.p = run_record(spec)
        self.weights = pack_weights(spec)
        self.path = phase_path(self.p, self.weights)
        # the broadcast's blockages: the incident vehicles (their ids needed), the closures
        self.use_bc = spec.reads_broadcast and (bool(self.incident_ids) or n_inc == 0)
        self.bc = empty_broadcast(self.geometry.n_lanes)
        self.dt = float(spec.sim.dt)
        # per-vehicle state, indexed by an internal id (0: the first incident vehicle)
        self._ids = ids
        self._next_id = max(1, len(self.incident_ids))
        self.index: dict[str, int] = {}
        self.names: list[str] = [""]  # by id ("": none)
        self.reception = None
        self._cap = 64
        self.cls = np.full(self._cap, -1, np.int64)
        self.route = np.zeros(self._cap, np.int64)
        self.ramp = np.zeros(self._cap, np.int64)  # a routed vehicle's off-ramp index
        self.next_lc = np.zeros(self._cap)
        self.wish = np.zeros((self._cap, WISH_WIDTH))
        self.controlled = np.zeros(self._cap, np.int64)
        self.to_ramp = np.zeros(self._cap, np.bool_)
        self.last_lane = np.full(self._cap, -1, np.int64)
        self.last_from = np.full(self._cap, -1, np.int64)  # the lane left with the last change
        self.last_lc = np.zeros(self._cap)  # the time of the last change [s]
        self.done = np.zeros(self._cap, np.bool_)  # left the main road (ramp) or arrived
        self.waited = np.zeros(self._cap, np.int64)  # lane-end causes waited at (end_wait)
        self._incident_index = {vid: self._new_id(vid, k)
                                for k, vid in enumerate(self.incident_ids)}
        if self.incident_ids and self._incident_index[self.incident_id] != 0:
            raise ParamError("ids: the first incident vehicle's id must be 0")
        for i in self._incident_index.values():
            self.cls[i] = INCIDENT  # registered in index when it departs
        if self.use_bc:
            self.reception = Reception.of(spec, self.p, self._cap,
                                          list(self._incident_index.values()))
        self.metrics = np.zeros(N_METRICS)
        self.requests = 0
        self.lane_change_log: list[tuple] = []  # (time, id, from, to, x)
        self.failed_ids: list[str] = []
        self.ramp_ids: list[str] = []
        self.exit_ramps: dict[str, int] = {}
        self.state = None  # (ids, lanes, xs, vs) of the last observation
        self.state_edges = np.zeros(0, np.int64)  # its vehicles' main edges (index in edges)
        self.departed: list[str] = []  # of the last observation (see observe)
        self.arrived: list[str] = []
        self._out_id = np.zeros(0, np.int64)
        self._out_target = np.zeros(0, np.int64)

    @property
    def lane_changes(self) -> np.ndarray:
        """Executed lane changes per class [HUMAN, CAV]."""
        return self._per_class(LANE_CHANGES)

    @property
    def failed(self) -> np.ndarray:
        """Routed vehicles that failed, per class [HUMAN, CAV]."""
        return self._per_class(FAILURES)

    @property
    def exited_ramp(self) -> np.ndarray:
        """Routed vehicles seen on their off-ramp's edge, per class [HUMAN, CAV]."""
        return self._per_class(EXITED_RAMP)

    def _per_class(self, col: int) -> np.ndarray:
        return self.metrics[[c * N_PER_CLASS + col for c in (HUMAN, CAV)]].astype(np.int64)

    # -- registration -------------------------------------------------------------------
    def _default_classify(self, vid: str):
        vtype = self.sumo.vehicle.getTypeID(vid)
        cls = CAV if "cav" in vtype.lower() else HUMAN
        ramp = self.ramp_edges.get(self.sumo.vehicle.getRoute(vid)[-1])
        return cls, ramp is not None, 0 if ramp is None else ramp

    def _grow(self, need: int) -> None:
        if need < self._cap:
            return
        cap = max(need + 1, 2 * self._cap)
        for name, fill in (("cls", -1), ("route", 0), ("ramp", 0), ("next_lc", 0.0),
                           ("controlled", 0), ("to_ramp", False), ("last_lane", -1),
                           ("last_from", -1), ("last_lc", 0.0), ("done", False), ("waited", 0)):
            old = getattr(self, name)
            new = np.full(cap, fill, old.dtype)
            new[: self._cap] = old
            setattr(self, name, new)
        wish = np.zeros((cap, WISH_WIDTH))
        wish[: self._cap] = self.wish
        self.wish = wish
        if self.reception is not None:
            self.reception.grow(cap)
        self._cap = cap

    def _new_id(self, vid: str, k: int | None = None) -> int:
        """The id of a new vehicle (``ids``; without: k for incident vehicle k, else the
        next free one), its arrays grown to hold it."""
        if self._ids is not None:
            i = int(self._ids(vid))
        elif k is not None:
            i = k
        else:
            i = self._next_id
            self._next_id += 1
        self._grow(i)
        self.names.extend([""] * (i + 1 - len(self.names)))
        self.names[i] = vid
        return i

    def add_vehicle(self, vid: str, cls: int | None = None, routed: bool = False,
                    to_ramp: bool | None = None, ramp: int = 0) -> int:
        """Register a vehicle (done automatically for departed vehicles): subscribe to its
        road, lane, position and speed; with ``cls`` (HUMAN / CAV) our controller decides
        its lane changes (laneChangeMode ``lane_change_mode``), with None it is only seen.
        ramp: a routed vehicle's off-ramp (an index of Geometry.offramps)."""
        s = self.sumo
        if vid in self.index:
            return self.index[vid]
        s.vehicle.subscribe(vid, self._vars)
        i = self._incident_index.get(vid)
        if i is not None:
            self.index[vid] = i
            s.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_NONE)
            return i
        i = self._new_id(vid)
        self.index[vid] = i
        if cls is None:
            self.cls[i] = HUMAN
            self.controlled[i] = 0
        else:
            self.cls[i] = int(cls)
            self.controlled[i] = 1
            self.route[i] = RAMP if routed else MAIN
            self.ramp[i] = int(ramp) if routed else 0
            if to_ramp is None:
                to_ramp = bool(routed and self.ramp_edges.get(s.vehicle.getRoute(vid)[-1])
                               == self.ramp[i])
            self.to_ramp[i] = to_ramp
            s.vehicle.setLaneChangeMode(vid, self.lane_change_mode)
        return i

    # -- one step -----------------------------------------------------------------------
    def observe(self, t: float | None = None):
        """Register departed vehicles, read the subscriptions, count executed lane changes,
        handle off-ramp failures; returns (ids, lanes, xs, vs) of the vehicles on the main
        road (internal ids; the simulation's lanes, x [m] along the road, v [m/s]), also
        kept as ``self.state``. Also kept: ``departed``, the SUMO ids that departed in the
        last SUMO step, and ``arrived``, those that arrived in it (left the simulation)
        while registered and still on the main road (not gone by an off-ramp), the
        incident vehicle included."""
        s = self.sumo
        t = s.simulation.getTime() if t is None else float(t)
        self.departed = list(s.simulation.getDepartedIDList())
        arrived = s.simulation.getArrivedIDList()
        index = self.index
        self.arrived = [vid for vid in arrived if vid in index and not self.done[index[vid]]]
        for vid in self.departed:
            if vid in index:
                continue
            kind = None if vid in self._incident_index else self.classify(vid)
            if kind is None:
                self.add_vehicle(vid)
            else:
                self.add_vehicle(vid, kind[0], bool(kind[1]),
                                 ramp=int(kind[2]) if len(kind) > 2 else 0)
                self.next_lc[index[vid]] = t + self.spec.lc.insert_hold
        for vid in arrived:  # self.done: add_vehicle may have grown the arrays
            i = index.get(vid)
            if i is not None:
                self.done[i] = True
        res = s.vehicle.getAllSubscriptionResults()
        c_road, c_lane, c_pos, c_speed = self._vars
        ids, lanes, xs, vs, on_edge = [], [], [], [], []
        index, edges, ramps, edge_pos = self.index, self.edges, self.ramp_edges, self._edge_pos
        for vid, r in res.items():
            i = index.get(vid)
            if i is None or self.done[i]:
                continue
            road = r.get(c_road)
            on = edges.get(road)
            if on is None:
                k = ramps.get(road)
                if k is not None and self.cls[i] != INCIDENT:
                    self.done[i] = True
                    self.exit_ramps[vid] = k
                    if self.route[i] == RAMP and self.controlled[i]:
                        self.metrics[self.cls[i] * N_PER_CLASS + EXITED_RAMP] += 1.0
                        self.ramp_ids.append(vid)
                continue
            ids.append(i)
            on_edge.append(edge_pos[road])
            lanes.append(on[1] + r[c_lane])
            xs.append(on[0] + r[c_pos])
            vs.append(r[c_speed])
        self.state = (np.asarray(ids, np.int64), np.asarray(lanes, np.int64),
                      np.asarray(xs, np.float64), np.asarray(vs, np.float64))
        self.state_edges = np.asarray(on_edge, np.int64)
        self._bookkeeping(t)
        return self.state

    def _bookkeeping(self, t: float) -> None:
        """Executed lane changes (counted, cooldown started) and, with off-ramps, failures
        (not in the off-ramp's lane at its position - fail_offset) and commitment of
        routed vehicles."""
        s = self.sumo
        ids, lanes, xs, _ = self.state
        # the simulation's lane i of one main edge continues as lane i of the next
        prev = self.last_lane[ids]
        for j in np.nonzero((prev >= 0) & (prev != lanes))[0]:
            i = ids[j]
            if not self.controlled[i]:
                continue
            lane_change(self.metrics, self.cls[i], i, t, xs[j], lanes[j], prev[j],
                        self.last_from, self.last_lc)
            self.next_lc[i] = t - self.dt + self.spec.lc.cooldown  # decided one step ago
            self.lane_change_log.append((t, self.names[i], int(prev[j]), int(lanes[j]),
                                         float(xs[j])))
        self.last_lane[ids] = lanes
        if not self.offramps:
            return
        off_pos = np.array([pos for pos, _ in self.offramps])
        x_fail = off_pos[self.ramp[ids]] - self.spec.road.fail_offset
        for j in np.nonzero((self.route[ids] == RAMP) & (xs >= x_fail))[0]:
            i = ids[j]
            if not self.controlled[i]:
                continue
            vid = self.names[i]
            k = int(self.ramp[i])
            if fails(self.route[i], lanes[j], xs[j], x_fail[j], self.offramps[k][1]):
                self.route[i] = FAILED
                add_failure(self.metrics, self.cls[i])
                self.failed_ids.append(vid)
                if self.to_ramp[i]:
                    s.vehicle.setRoute(vid, self._main_from(self.state_edges[j]))
                    self.to_ramp[i] = False
            elif not self.to_ramp[i] and self._ramp_edge(k) is not None:
                # setRoute, not changeTarget: this close to the diverge SUMO reroutes from
                # the next edge (it can no longer brake before it), whence the ramp is
                # unreachable
                s.vehicle.setRoute(vid, self._route_to(self.state_edges[j], k))
                self.to_ramp[i] = True

    def _ramp_edge(self, k: int) -> str | None:
        """The edge of off-ramp k, None when the network has none."""
        return next((e for e, j in self.ramp_edges.items() if j == k), None)

    def _main_from(self, edge: int) -> list[str]:
        """The main-road edges from the one of index ``edge`` to the road end."""
        return [e for e, _ in self._edge_list[edge:]]

    def _route_to(self, edge: int, k: int) -> list[str]:
        """The main-road edges from the one of index ``edge`` to off-ramp k's diverge
        (those starting before it), then its edge."""
        pos = self.offramps[k][0]
        return [e for e, x0 in self._edge_list[edge:] if x0 < pos] + [self._ramp_edge(k)]

    def _request_edge(self, edge: int, x_next: float) -> int:
        """The main edge (index) a vehicle now on the edge of index ``edge`` is on after
        SUMO's move, when it is then at x_next [m]: the next one when x_next is beyond
        this one's end (a vehicle standing at an edge's very end stays on it)."""
        nxt = edge + 1
        if nxt < len(self._edge_list) and x_next > self._edge_list[nxt][1]:
            return nxt
        return edge

    def _sumo_index(self, lane: int, edge: int) -> int:
        """SUMO's lane index of the simulation's lane ``lane`` on the main edge of index
        ``edge`` (-1 where that edge does not have it)."""
        x0, lane0, n = self.edges[self._edge_list[edge][0]]
        idx = lane - lane0
        return idx if 0 <= idx < n else -1

    def decide(self, t: float | None = None) -> int:
        """Update the broadcast, decide on the last observed state (time t [s]) and send
        the lane-change requests; returns how many were sent. A changeLane request is
        executed after SUMO's move: its lane index is that of the edge the vehicle is
        expected on then (at x + v dt; :meth:`_request_edge`), or of its edge now where
        the target lane does not exist on that one."""
        s = self.sumo
        t = s.simulation.getTime() if t is None else float(t)
        step = int(round(t / self.dt))
        ids, lanes, xs, vs = self.state
        n = ids.shape[0]
        if self._out_id.shape[0] < n:
            self._out_id = np.zeros(2 * n + 16, np.int64)
            self._out_target = np.zeros(2 * n + 16, np.int64)
        rx = self.reception
        n_out = decide_step(self.p, self.weights, self.use_bc, ids, lanes, xs, vs, self.cls,
                            self.route, self.next_lc, t, step, self.seed, self.bc,
                            self.controlled, self._out_id, self._out_target, self.wish,
                            self.ramp, self.geo, self.path, None if rx is None else rx.v2x,
                            NO_RECEPTION if rx is None else rx.arrays)
        if n_out:
            pos = {int(i): j for j, i in enumerate(ids)}
        for c in range(n_out):
            i = int(self._out_id[c])
            target = int(self._out_target[c])
            j = pos[i]
            x = float(xs[j])
            edge = int(self.state_edges[j])
            if self.execution == "changeLane":
                idx = self._sumo_index(target, self._request_edge(edge, x + float(vs[j])
                                                                  * self.dt))
                if idx < 0:
                    idx = self._sumo_index(target, edge)
                s.vehicle.changeLane(self.names[i], idx, self.dt)
            else:  # "moveTo": at once, before SUMO's next move (as the engine; no SUMO check)
                name, x0 = self._edge_list[edge]
                s.vehicle.moveTo(self.names[i], f"{name}_{self._sumo_index(target, edge)}",
                                 x - x0)
        self.requests += n_out
        return n_out

    def step(self, t: float | None = None) -> int:
        """observe() then decide(): call it between two ``simulationStep()`` calls.
        Returns the number of lane-change requests sent."""
        t = self.sumo.simulation.getTime() if t is None else float(t)
        self.observe(t)
        return self.decide(t)

    def remove(self, vid: str) -> None:
        """Take vehicle vid off the road, or out of SUMO's insertion queue, now
        (``vehicle.remove``; an incident vehicle at its end): it is no longer observed,
        nor counted as arrived."""
        i = self.index.get(vid)
        if i is not None:
            self.sumo.vehicle.unsubscribe(vid)  # libsumo fails on a removed one's
        self.sumo.vehicle.remove(vid)
        if i is None:  # not seen yet (waiting to appear, or departed in the last step)
            i = self._incident_index.get(vid)
            i = self._new_id(vid) if i is None else i
            self.index[vid] = i
        self.done[i] = True

    def broadcast(self) -> dict:
        """The current shared broadcast: valid, x_h, x_t [m], v_avg per lane [m/s] (on the
        reception path: scratch; see ``reception``: v2x.Reception.rows, held_rows)."""
        return row_dict(self.bc)
