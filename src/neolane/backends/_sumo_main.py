

# =======================================================================================
# SUMO access (imported lazily)
# =======================================================================================

LANE_CHANGE_MODE_NEO = 512
"""laneChangeMode of a vehicle whose lane changes our controller decides: bits 0-7 zero (no
strategic, cooperative, speed-gain or keep-right changes of SUMO's own), bits 9-8 = 10
(SUMO executes a TraCI request only when it respects the speed and brake gaps of others)."""
LANE_CHANGE_MODE_NONE = 0
"""laneChangeMode of the incident vehicle: no lane changes at all."""

_VARS = None  # the subscribed variables, filled on the first import of libsumo


def import_sumo():
    """``libsumo`` (one simulation per process), or ParamError without the sumo extra."""
    global _VARS
    try:
        import libsumo
        import sumolib  # noqa: F401  (part of the extra; the network tools need it)
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ParamError("backend sumo: needs the sumo extra: pip install 'neolane[sumo]'") from exc
    if _VARS is None:
        c = libsumo.constants
        _VARS = (c.VAR_ROAD_ID, c.VAR_LANE_INDEX, c.VAR_LANEPOSITION, c.VAR_SPEED)
    return libsumo


def sumo_binary() -> str:
    """Path of the ``sumo`` binary (for libsumo.start's argument list)."""
    try:
        import sumo

        cand = Path(sumo.SUMO_HOME) / "bin" / "sumo"
        if cand.exists():
            return str(cand)
    except ImportError:
        pass
    return shutil.which("sumo") or "sumo"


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

    Routed vehicles: a routed vehicle that is not in lane 0 at ramp_pos - fail_offset has
    failed (``failed`` counts it) and, when its route ends on the off-ramp, is sent to the
    end of the main road (``changeTarget``); a routed vehicle in lane 0 there is committed
    and, when its route does not already end on the off-ramp, sent to it. ``exited_ramp``
    counts routed vehicles seen on the off-ramp edge.
    """

    def __init__(self, spec: RunSpec, *, main_edges=None, ramp_edge: str | None = "auto",
                 incident_id: str | None = None, classify=None, sumo=None, seed: int = 0,
                 lane_change_mode: int = LANE_CHANGE_MODE_NEO):
        from neolane.backends import sumo_network as net

        self.sumo = sumo if sumo is not None else import_sumo()
        if _VARS is None:
            import_sumo()
        self.spec = spec
        self.edges = dict(main_edges if main_edges is not None else net.main_edges(spec))
        self.last_edge = list(self.edges)[-1]
        if ramp_edge == "auto":
            ramp_edge = net.RAMP_EDGE if net.has_ramp_edge(spec) else None
        self.ramp_edge = ramp_edge
        self.incident_id = incident_id
        self.classify = classify or self._default_classify
        self.seed = int(seed)
        self.lane_change_mode = int(lane_change_mode)
        self.p = pack_run(spec)[()]
        cp = pack_classes(spec)
        self.weights = np.zeros((N_CLASSES, 5))
        for c in range(N_CLASSES):
            self.weights[c] = (cp[c]["ls"], cp[c]["lp"], cp[c]["ld"], cp[c]["lm"],
                               cp[c]["realign"])
        self.use_bc = (spec.incident.kind != "none" and incident_id is not None
                       and (spec.human.uses_broadcast or spec.cav.uses_broadcast))
        self.bc = empty_broadcast(spec.road.n_lanes)
        self.dt = float(spec.sim.dt)
        # per-vehicle state, indexed by an internal id (0: the incident vehicle)
        self.index: dict[str, int] = {}
        self.names: list[str] = ["" if incident_id is None else incident_id]
        self._cap = 64
        self.cls = np.full(self._cap, -1, np.int64)
        self.route = np.zeros(self._cap, np.int64)
        self.next_lc = np.zeros(self._cap)
        self.controlled = np.zeros(self._cap, np.int64)
        self.to_ramp = np.zeros(self._cap, np.bool_)
        self.last_lane = np.full(self._cap, -1, np.int64)
        self.done = np.zeros(self._cap, np.bool_)  # left the main road (ramp) or arrived
        if incident_id is not None:
            self.index[incident_id] = 0
            self.cls[0] = INCIDENT
        # counters (per class: HUMAN, CAV)
        self.lane_changes = np.zeros(2, np.int64)
        self.requests = 0
        self.failed = np.zeros(2, np.int64)
        self.exited_ramp = np.zeros(2, np.int64)
        self.lane_change_log: list[tuple] = []  # (time, id, from, to, x)
        self.failed_ids: list[str] = []
        self.ramp_ids: list[str] = []
        self.state = None  # (ids, lanes, xs, vs) of the last observation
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
        self._cap = cap

    def add_vehicle(self, vid: str, cls: int | None = None, routed: bool = False,
                    to_ramp: bool | None = None) -> int:
        """Register a vehicle (done automatically for departed vehicles): subscribe to its
        road, lane, position and speed; with ``cls`` (HUMAN / CAV) our controller decides
        its lane changes (laneChangeMode ``lane_change_mode``), with None it is only seen."""
        s = self.sumo
        if vid in self.index and vid != self.incident_id:
            return self.index[vid]
        s.vehicle.subscribe(vid, _VARS)
        if vid == self.incident_id:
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
    def observe(self):
        """Register departed vehicles, read the subscriptions: (ids, lanes, xs, vs) of the
        vehicles on the main road (internal ids; x [m] along the road, v [m/s])."""
        s = self.sumo
        for vid in s.simulation.getDepartedIDList():
            if vid in self.index and vid != self.incident_id:
                continue
            if vid == self.incident_id:
                self.add_vehicle(vid)
                continue
            kind = self.classify(vid)
            if kind is None:
                self.add_vehicle(vid, None)
            else:
                self.add_vehicle(vid, kind[0], bool(kind[1]))
        for vid in s.simulation.getArrivedIDList():
            i = self.index.get(vid)
            if i is not None:
                self.done[i] = True
        res = s.vehicle.getAllSubscriptionResults()
        c_road, c_lane, c_pos, c_speed = _VARS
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
        return self.state

    def step(self, t: float | None = None) -> int:
        """Observe, count executed lane changes, handle off-ramp failures/commitment,
        update the broadcast, decide and send the lane-change requests of this step.
        Returns the number of requests sent."""
        s = self.sumo
        t = s.simulation.getTime() if t is None else float(t)
        step = int(round(t / self.dt))
        ids, lanes, xs, vs = self.observe()
        # executed lane changes (lane i of one main edge continues as lane i of the next)
        prev = self.last_lane[ids]
        changed = (prev >= 0) & (prev != lanes)
        for j in np.nonzero(changed)[0]:
            i = ids[j]
            if i == 0:
                continue
            self.lane_changes[self.cls[i]] += 1
            self.next_lc[i] = t - self.dt + self.spec.lc.cooldown  # decided one step ago
            self.lane_change_log.append((t, self.names[i], int(prev[j]), int(lanes[j]),
                                         float(xs[j])))
        self.last_lane[ids] = lanes
        # off-ramp: failures (not in lane 0 at ramp_pos - fail_offset) and commitment
        road = self.spec.road
        if road.ramp_pos is not None:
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
                        s.vehicle.changeTarget(vid, self.last_edge)
                        self.to_ramp[i] = False
                elif not self.to_ramp[i] and self.ramp_edge is not None:
                    s.vehicle.changeTarget(vid, self.ramp_edge)
                    self.to_ramp[i] = True
        # decisions
        n = ids.shape[0]
        if self._out_id.shape[0] < n:
            self._out_id = np.zeros(2 * n + 16, np.int64)
            self._out_target = np.zeros(2 * n + 16, np.int64)
        n_out = decide_step(self.p, self.weights, self.use_bc, ids, lanes, xs, vs, self.cls,
                            self.route, self.next_lc, t, step, self.seed, self.bc,
                            self.controlled, self._out_id, self._out_target)
        for c in range(n_out):
            s.vehicle.changeLane(self.names[self._out_id[c]], int(self._out_target[c]),
                                 self.dt)
        self.requests += n_out
        return n_out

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
    ``neolane.incidents.empty_broadcast`` updated in place (None: no broadcast).
    Returns a list of (id, target lane), already re-checked front to back."""
    ids = np.asarray(ids, np.int64)
    classes = np.asarray(classes, np.int64)
    n_ids = classes.shape[0]
    ctrl = (np.ones(n_ids, np.int64) if controlled is None
            else np.asarray(controlled, np.int64))
    use_bc = broadcast is not None and spec.incident.kind != "none"
    bc = broadcast if broadcast is not None else empty_broadcast(spec.road.n_lanes)
    cp = pack_classes(spec)
    weights = np.array([[cp[c]["ls"], cp[c]["lp"], cp[c]["ld"], cp[c]["lm"], cp[c]["realign"]]
                        for c in range(N_CLASSES)], np.float64)
    out_id = np.zeros(ids.shape[0] + 1, np.int64)
    out_t = np.zeros(ids.shape[0] + 1, np.int64)
    n = decide_step(pack_run(spec)[()], weights, use_bc, ids, np.asarray(lanes, np.int64),
                    np.asarray(xs, np.float64), np.asarray(vs, np.float64), classes,
                    np.asarray(routes, np.int64), np.asarray(next_change, np.float64),
                    float(t), int(step), int(seed), bc, ctrl, out_id, out_t)
    return [(int(out_id[k]), int(out_t[k])) for k in range(n)]


# =======================================================================================
# run_sumo: the engine's runs inside SUMO
# =======================================================================================

def vtype_xml(spec: RunSpec, vid: str, max_speed: float, emergency_decel: float = 9.0) -> str:
    """A vType with SUMO's IDM set to the spec's table (speedFactor 1, no speed deviation)."""
    p = spec.idm
    return (f'    <vType id="{vid}" carFollowModel="IDM" accel="{p.a}" decel="{p.b}" '
            f'emergencyDecel="{max(emergency_decel, p.b)}" tau="{p.T}" minGap="{p.s0}" '
            f'maxSpeed="{max_speed}" desiredMaxSpeed="{max_speed}" delta="{p.delta}" '
            f'stepping="{spec.sim.dt}" length="{p.length}" speedFactor="1" speedDev="0" '
            f'sigma="0" laneChangeModel="LC2013"/>')


def _types_file(spec: RunSpec, directory: Path) -> Path:
    from neolane.backends import sumo_network as net

    inc = spec.incident
    lines = ["<routes>", vtype_xml(spec, "human", spec.idm.v0), vtype_xml(spec, "cav", spec.idm.v0)]
    if inc.kind == "slow":
        lines.append(vtype_xml(spec, "incident", inc.speed))
    elif inc.kind == "stopped":
        lines.append(vtype_xml(spec, "incident", spec.idm.v0))
    edges = [e for e, _ in net.main_edges(spec)]
    lines.append(f'    <route id="through" edges="{" ".join(edges)}"/>')
    if net.has_ramp_edge(spec):
        lines.append(f'    <route id="to_ramp" edges="{edges[0]} {net.RAMP_EDGE}"/>')
    lines.append("</routes>")
    path = directory / "types.rou.xml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _edge_at(spec: RunSpec, x: float) -> tuple[str, float]:
    from neolane.backends import sumo_network as net

    edges = net.main_edges(spec)
    for k in range(len(edges) - 1, -1, -1):
        if x >= edges[k][1]:
            return edges[k][0], x - edges[k][1]
    return edges[0][0], x


def run_one(spec: RunSpec, seed: int, *, record: bool = False, gui: bool = False) -> dict:
    """One run in SUMO. Returns {"metrics": raw row [N_METRICS], "controller": the
    NeoController, "inserted": list of (id, depart time, lane, class, route),
    "incident_positions": list of x [m] (recorded when ``record``), "fcd": list of
    (t, id, lane, x, v) rows when ``record``}."""
    from neolane.backends import sumo_network as net

    s = import_sumo()
    if spec.idm.accel_noise > 0.0:
        warnings.warn("backend sumo: acceleration noise is not reproduced in SUMO; the run is "
                      "noise-free (set idm.accel_noise = 0 to silence this)", stacklevel=2)
    network = net.build_network(spec)
    tmp = Path(tempfile.mkdtemp(prefix="neolane-sumo-run-"))
    try:
        types = _types_file(spec, tmp)
        dt = spec.sim.dt
        steps = n_steps(spec)
        args = [sumo_binary(), "-n", str(network), "-r", str(types),
                "--step-length", str(dt), "--step-method.ballistic", "true",
                "--time-to-teleport", "-1", "--eager-insert", "true",
                "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
                "--collision.action", "warn", "--collision.check-junctions", "true",
                "--seed", str(int(seed) % (2 ** 31)), "--begin", "0",
                "--end", str(steps * dt + 10 * dt)]
        s.start(args)
        try:
            return _drive(s, spec, seed, steps, record)
        finally:
            s.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


INCIDENT_ID = "incident"


def _vid(k: int) -> str:
    """SUMO id of arrival k (the engine's vehicle id k + 1)."""
    return f"v{k + 1}"


def _drive(s, spec: RunSpec, seed: int, steps: int, record: bool) -> dict:
    arr = schedule(spec, seed)
    inc = spec.incident
    dt = spec.sim.dt
    if inc.kind != "none":
        edge, pos = _edge_at(spec, inc.pos)
        speed = 0.0 if inc.kind == "stopped" else inc.speed
        s.vehicle.add(INCIDENT_ID, "through", typeID="incident", depart="0",
                      departLane=str(inc.lane), departPos=repr(pos), departSpeed=repr(speed))
        if inc.kind == "stopped":
            s.vehicle.setStop(INCIDENT_ID, edge, pos=pos, laneIndex=inc.lane,
                              duration=1e9, startPos=max(0.0, pos - 1.0))
    classes = {}
    for k in range(len(arr)):
        vid = _vid(k)
        cls = int(arr.classes[k])
        routed = int(arr.routes[k]) == RAMP
        classes[vid] = (cls, routed)
        s.vehicle.add(vid, "through", typeID="cav" if cls == CAV else "human",
                      depart=repr(float(arr.times[k])), departLane=str(int(arr.lanes[k])),
                      departPos="0", departSpeed="max")
    ctl = NeoController(spec, incident_id=INCIDENT_ID if inc.kind != "none" else None,
                        classify=lambda vid: classes[vid], sumo=s, seed=seed)
    out = np.zeros(N_METRICS)
    inserted = []
    incident_positions = []
    fcd = []
    v0 = spec.idm.v0
    t_end = steps * dt
    incident_exited = False
    collisions = 0

    def count(cls, col, amount=1.0):
        out[cls * N_PER_CLASS + col] += amount

    def after_sim_step(t_now, first):
        nonlocal incident_exited, collisions
        departed = set(s.simulation.getDepartedIDList())
        for vid in s.simulation.getArrivedIDList():
            if vid == INCIDENT_ID:
                incident_exited = True
            elif vid in classes and vid not in ctl.ramp_ids:
                i = ctl.index.get(vid)
                if i is not None and not ctl.done[i]:
                    count(classes[vid][0], EXITED_END)
        collisions += s.simulation.getCollidingVehiclesNumber()
        return departed

    # call 0: the initial insertion at t = 0
    s.simulationStep()
    departed = after_sim_step(0.0, True)
    for k_step in range(steps):
        t = k_step * dt
        # perception + decisions on the state at t (also registers the departed vehicles)
        ctl.step(t)
        ids, lanes, xs, vs = ctl.state
        if k_step == 0 or departed:
            for vid in departed:
                i = ctl.index.get(vid)
                if i is None or vid == INCIDENT_ID:
                    continue
                cls, routed = classes[vid]
                count(cls, ENTERED)
                if routed:
                    count(cls, ROUTED)
                j = np.nonzero(ids == i)[0]
                v_ins = float(vs[j[0]]) if j.size else v0
                if v_ins < v0 - 1e-6:
                    out[REDUCED_INSERT] += 1.0
                inserted.append((vid, t, int(lanes[j[0]]) if j.size else -1, cls,
                                 RAMP if routed else MAIN))
        # speed metrics of the step that ended at t (vehicles inserted in it excluded)
        if k_step > 0:
            _speed_sums(out, ctl, ids, vs, departed_now)
        if record:
            for jj in range(ids.shape[0]):
                fcd.append((t, ctl.names[ids[jj]], int(lanes[jj]), float(xs[jj]), float(vs[jj])))
            if inc.kind != "none":
                j = np.nonzero(ids == 0)[0]
                if j.size:
                    incident_positions.append(float(xs[j[0]]))
        if incident_exited and spec.sim.stop_when_incident_exits:
            t_end = t
            break
        s.simulationStep()
        departed = after_sim_step(t + dt, False)
        departed_now = {ctl.index[v] for v in departed if v in ctl.index}
    else:
        # the last step: observe once more for its metrics
        t = steps * dt
        ctl.observe()
        ids, lanes, xs, vs = ctl.state
        departed_now = {ctl.index[v] for v in departed if v in ctl.index}
        for vid in departed:
            i = ctl.index.get(vid)
            if i is None or vid == INCIDENT_ID:
                continue
            cls, routed = classes[vid]
            count(cls, ENTERED)
            if routed:
                count(cls, ROUTED)
        _speed_sums(out, ctl, ids, vs, departed_now)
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


def _speed_sums(out, ctl, ids, vs, departed_now) -> None:
    cls = ctl.cls[ids]
    keep = (ids != 0) & (cls >= 0)
    if departed_now:
        keep &= ~np.isin(ids, np.fromiter(departed_now, np.int64))
    for c in (HUMAN, CAV):
        m = keep & (cls == c)
        out[c * N_PER_CLASS + SPEED_SUM] += float(vs[m].sum())
        out[c * N_PER_CLASS + VEH_STEPS] += float(m.sum())


def run_sumo(spec: RunSpec, seeds: list[int]) -> np.ndarray:
    """Simulate ``spec`` in SUMO for each seed; the raw metric matrix [len(seeds),
    layout.N_METRICS] with the engine's column definitions (``metrics.run_metrics`` works
    on each row). Runs one after the other in this process (libsumo: one at a time)."""
    import_sumo()
    rows = [run_one(spec, int(seed))["metrics"] for seed in seeds]
    return np.asarray(rows, np.float64).reshape(len(rows), N_METRICS)
