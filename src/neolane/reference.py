"""A slow, plain-Python reference stepper of the model in docs/model.md.

It exists to check the fast engine (``neolane.engine``): it is written from the model
text, with one small scalar function per rule, a dataclass per vehicle and plain lists
per lane, and shares no code with the compiled kernel or ``neolane.controller``. Both take
the same arrivals (``neolane.arrivals.schedule``) and the same counter-based noise
(``neolane.rng``), so for the same spec and seed they must produce the same
trajectories, lane changes and counters.

Units are SI throughout: positions and gaps [m], speeds [m/s], accelerations [m/s2],
times [s].

One step of length dt (docs/model.md, "order within a step"):
0. incidents: those whose end has come are removed, those whose start has come appear
   where their place is free;
1. broadcast update (every ``detection.period`` s, when some class reads it) and, on the
   per-vehicle reception path (V2X: latency, loss, range, several blockages), the
   delivery of the update computed ``latency`` ago to each reading vehicle;
2. lane-change decisions of every eligible vehicle on the state at t, then their
   application front to back, each re-checked for safety on the lanes as changed;
3. IDM + noise, ballistic update front to back in each lane, overlap guard, waiting at
   lane ends;
4. exits at the road end and the off-ramps (completed trips and their travel times),
   off-ramp failures;
5. insertion of the head of each entrance's waiting queue, entrances in index order;
6. metrics (the speed sum and the virtual loop detectors are taken in 3) and recording.

Every road, the paper's and a corridor (docs/model.md, "Corridor roads"), runs through
the same code: its lanes, their stretches, entrances and off-ramps are asked of
``settings.geometry.Geometry``. On the paper's road every lane is one stretch from 0 to
the road end, so the corridor rules reduce to the paper's, bit for bit. Where the model's
text leaves a choice open, the reading taken is stated in the docstring of the function
that makes it.

The public entry point is :func:`run_reference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from neolane.arrivals import schedule
from neolane.recording import Recording
from neolane.layout import (
    CAV, CLOSURE_STOPS, DELAY_SUM, DET_COUNT, DET_INV_SPEED_SUM, DET_OCCUPIED, DET_SPEED_SUM,
    DISTANCE, DRAIN_VEH_STEPS, EARLY_CHANGES, EARLY_DISTANCE, END_WAIT_TIME, END_ZONE, ENTERED,
    EXITED_END, EXITED_RAMP, FAILED, FAILURES, FCD_COLUMNS, GUARD, HUMAN, INCIDENT,
    INCIDENT_EXIT, LANE_CHANGES, LC_COLUMNS, MAIN, N_METRICS, N_PER_CLASS, ONRAMP_ENTERED,
    ONRAMP_STOPS, RAMP, REASON_DOWNSTREAM, REASON_MANDATORY, REASON_SPEED, REDUCED_INSERT,
    RELEASED, REVERSAL_WINDOW, REVERSED, REVERSED_QUICK, ROUTED, SLOW_SPEED, SLOW_TIME,
    SPEED_SUM, T_DRAIN, T_END, TRIP_QUANTILES, TRIPS, TT_P50, TT_P50_ALL, TT_P90, TT_P90_ALL,
    TT_SUM, VEH_STEPS, WAITING,
)
from neolane.settings import IDMParams, RunSpec, Weights
from neolane.settings.geometry import CLOSURE_START, ONRAMP_END, Closure, Geometry
from neolane.settings.spec import ExtraIncident
from neolane.controller.reception import SIDELINK_PRR
from neolane.rng import STREAM_ACCEL, STREAM_DETECTION, STREAM_V2X, normal_py, uniform_py

GAP_MIN = 0.01
"""IDM gaps below this [m] are evaluated at this value."""
INSERT_SPEED_STEP = 0.5
"""Resolution of the insertion-speed grid [m/s]."""
TARGET_LANE = 0
"""The paper's off-ramp (road.ramp_pos) is reached from lane 0 (the rightmost lane)."""
LET_PASS_MARGIN = 1.0
"""A blocking follower at most this much slower than a merging routed vehicle, or faster,
is let pass [m/s]."""
ARRIVAL_EPS = 1e-9
"""Tolerance [s] when comparing an arrival time with the clock."""
REACT_TO_STOPPED = 100.0
"""A change away from a stopped leader (the incident vehicle, a lane-end obstacle) whose
front is less than this far ahead of the ego's is strategic [m] (LC2013's
REACT_TO_STOPPED_DISTANCE)."""
OBSTACLE = -1
"""The class of a lane-end obstacle: a stopped virtual vehicle, never on a lane list."""
TIME_EPS = 1e-9
"""Tolerance [s] when comparing an incident's start or end, or an age, with the clock."""


@dataclass(eq=False)
class Vehicle:
    """One vehicle. x: front-bumper position [m]; v: speed [m/s]; accel: the acceleration
    applied in the last step, noise included [m/s2]; next_change: earliest time of its next
    lane change [s]; last_from, last_change: the lane left with its last change and when
    [s]; wish, wish_since, wish_gain: the direction wanted at the last decisions, since when
    [s] and its accumulated relative gain [s] (:func:`hold`); entered: its insertion time
    [s]; v0: its desired speed [m/s] (an incident vehicle's: idm.v0, its own speed is
    its incident's); cls: HUMAN / CAV / INCIDENT; route: MAIN / RAMP / FAILED; incident:
    an incident vehicle's settings (settings.ExtraIncident: kind, speed, start, end);
    held: the broadcast rows it has received, blockage index -> (row, step it was
    computed at), and bad: its Gilbert-Elliott reception state (V2X reception).
    Compared by identity (eq=False), so list look-ups find this very vehicle."""

    vid: int
    cls: int
    route: int
    lane: int = 0
    x: float = 0.0
    v: float = 0.0
    accel: float = 0.0
    next_change: float = 0.0
    last_from: int = -1
    last_change: float = 0.0
    wish: int = 0
    wish_since: float = 0.0
    wish_gain: float = 0.0
    entered: float = 0.0
    v0: float = math.nan
    entrance_pos: float = 0.0
    ramp_pos: float = math.inf
    ramp_lane: int = TARGET_LANE
    waited: set = field(default_factory=set)
    incident: ExtraIncident | None = None
    held: dict = field(default_factory=dict)
    bad: bool = False


# ---------------------------------------------------------------------------------------
# Car following
# ---------------------------------------------------------------------------------------

def idm(gap: float, v: float, v_lead: float, p: IDMParams, v0: float | None = None) -> float:
    """IDM acceleration [m/s2] of a vehicle at speed v [m/s] behind a leader at v_lead [m/s]
    with bumper-to-bumper gap [m]; gap = +inf means no leader (free road).

    f = a [1 - (v/v0)^delta - (s*/s)^2], s* = s0 + max(0, v T + v (v - v_l) / (2 sqrt(a b))).
    v0 [m/s] overrides p.v0 (the slow incident vehicle's desired speed).
    """
    v0 = p.v0 if v0 is None else v0
    r = v / v0
    # delta = 4 as a product of squares (also what the engine does): bit-identical results
    free = (r * r) * (r * r) if p.delta == 4.0 else r ** p.delta
    if gap == math.inf:
        return p.a * (1.0 - free)
    dynamic = v * p.T + v * (v - v_lead) / (2.0 * math.sqrt(p.a * p.b))
    s_star = max(0.0, dynamic) + p.s0
    s = max(gap, GAP_MIN)
    q = s_star / s
    return p.a * (1.0 - free - q * q)


def gap_between(leader: Vehicle | None, x: float, length: float) -> float:
    """Bumper-to-bumper gap [m] from a front bumper at x [m] to ``leader``; +inf if none."""
    if leader is None:
        return math.inf
    return leader.x - length - x


def accel_behind(leader: Vehicle | None, veh: Vehicle, p: IDMParams) -> float:
    """Noise-free IDM acceleration [m/s2] of ``veh`` (its x, v, desired speed) behind
    ``leader`` (or free)."""
    if leader is None:
        return idm(math.inf, veh.v, 0.0, p, veh.v0)
    return idm(leader.x - p.length - veh.x, veh.v, leader.v, p, veh.v0)


def ballistic(x: float, v: float, acc: float, dt: float) -> tuple[float, float]:
    """Ballistic update over dt [s]: v' = v + a dt, x' = x + (v + v') dt / 2; when v' < 0
    the vehicle stops inside the step at x - v^2 / (2 a) with v' = 0. Returns (x', v')."""
    v_new = v + acc * dt
    if v_new < 0.0:
        return x - v * v / (2.0 * acc), 0.0
    return x + 0.5 * (v + v_new) * dt, v_new


# ---------------------------------------------------------------------------------------
# Lanes
# ---------------------------------------------------------------------------------------

def sort_lane(lane: list[Vehicle]) -> None:
    """Order a lane front to back (decreasing position)."""
    lane.sort(key=lambda veh: -veh.x)


def leader_follower(lane: list[Vehicle], x: float, start: float = -math.inf,
                    end: float = math.inf):
    """(leader, follower) of position x [m] in a lane (sorted front to back) that the ego
    is not in, among its vehicles in [start, end] [m] (a stretch, closed at its end): the
    leader is the nearest vehicle with x < position <= end, the follower the nearest with
    start <= position <= x; None where there is none."""
    leader = None
    follower = None
    for veh in lane:
        if veh.x > x:
            if veh.x <= end:
                leader = veh
        else:
            if veh.x >= start:
                follower = veh
            break
    return leader, follower


def own_leader_follower(lane: list[Vehicle], ego: Vehicle):
    """(leader, follower) of ``ego`` in its own lane: the vehicles just ahead and behind."""
    k = next(i for i, veh in enumerate(lane) if veh is ego)
    leader = lane[k - 1] if k > 0 else None
    follower = lane[k + 1] if k + 1 < len(lane) else None
    return leader, follower


def obstacle(end: float, length: float) -> Vehicle:
    """The lane-end obstacle of a stretch ending at ``end`` [m]: a stopped virtual vehicle
    whose rear is at the end (front at end + length [m], the vehicle length)."""
    return Vehicle(-1, OBSTACLE, MAIN, x=end + length, v=0.0)


class Lanes(list):
    """The vehicles of every simulated lane (one list per lane, each sorted front to back)
    and the road's lanes (``geo``, a settings.geometry.Geometry); ``length``: the vehicle
    length [m].

    A vehicle's stretch is the one of its lane with start <= x <= end (closed at the end,
    where the overlap guard may leave it; a stretch to the road end: start <= x); of two
    touching stretches of one lane, the first. Its neighbours in a lane are searched only
    within the stretch (docs/model.md, "neighbours"): a leader counts only at x <= the
    stretch's end, a follower only at x >= its start. Where a stretch ends before the road
    end, its lane-end obstacle replaces a missing leader; a real leader in the stretch is
    always nearer than the obstacle."""

    def __init__(self, geo: Geometry, length: float):
        super().__init__([] for _ in range(geo.n_lanes))
        self.geo = geo
        self.length = length

    def stretch_of(self, lane: int, x: float) -> tuple:
        """The (lane, start, end) stretch of a vehicle of ``lane`` at x [m]."""
        for s in self.geo.stretches:
            if s[0] == lane and s[1] <= x and (x <= s[2] or s[2] >= self.geo.length):
                return s
        raise ValueError(f"no stretch of lane {lane} holds x = {x!r} m")

    def end_of(self, stretch: tuple) -> float:
        """Where a stretch ends [m]: +inf when it runs to the road end (an exit, not an
        obstacle)."""
        return math.inf if stretch[2] >= self.geo.length else stretch[2]

    def own_end(self, veh: Vehicle) -> float:
        """end(o, x) [m]: where the stretch of veh's lane holding it ends (+inf: the road
        end)."""
        return self.end_of(self.stretch_of(veh.lane, veh.x))

    def effective(self, leader: Vehicle | None, end: float) -> Vehicle | None:
        """The leader in the stretch, else the obstacle of a stretch ending at end [m]
        before the road end, else None."""
        if leader is None and end < math.inf:
            return obstacle(end, self.length)
        return leader

    def own(self, veh: Vehicle):
        """(effective leader, follower) of ``veh`` in its own lane and stretch."""
        s = self.stretch_of(veh.lane, veh.x)
        end = self.end_of(s)
        leader, follower = own_leader_follower(self[veh.lane], veh)
        if leader is not None and leader.x > end:
            leader = None
        if follower is not None and follower.x < s[1]:
            follower = None
        return self.effective(leader, end), follower

    def beside(self, lane: int, x: float):
        """(leader, follower) of position x [m] in ``lane``, which must exist at x, within
        its stretch holding x: real vehicles only (None where there is none)."""
        s = self.geo.stretch(lane, x)
        return leader_follower(self[lane], x, s[1], self.end_of(s))

    def target(self, lane: int, x: float):
        """(effective leader, follower) of position x [m] in ``lane``, which must exist at
        x: the new leader and follower of a change into it (the obstacle of its stretch
        replacing a missing leader)."""
        leader, follower = self.beside(lane, x)
        return self.effective(leader, self.geo.lane_end(lane, x)), follower


# ---------------------------------------------------------------------------------------
# MOBIL terms and safety
# ---------------------------------------------------------------------------------------

def ego_accel(ego: Vehicle, leader: Vehicle | None, p: IDMParams) -> float:
    """a_c (current lane) or ã_c (target lane): the ego's IDM acceleration [m/s2]."""
    return accel_behind(leader, ego, p)


def old_follower_gain(ego: Vehicle, leader: Vehicle | None, follower: Vehicle | None,
                      p: IDMParams) -> float:
    """ã_o - a_o [m/s2]: the old follower behind the ego before, behind the ego's leader
    after the ego leaves; 0 without an old follower."""
    if follower is None:
        return 0.0
    before = accel_behind(ego, follower, p)
    after = accel_behind(leader, follower, p)
    return after - before


def new_follower_accels(ego: Vehicle, leader: Vehicle | None, follower: Vehicle | None,
                        p: IDMParams) -> tuple[float, float] | None:
    """(a_n, ã_n) [m/s2] of the new follower behind its leader before, behind the ego after
    the ego cuts in; None without a new follower."""
    if follower is None:
        return None
    before = accel_behind(leader, follower, p)
    after = accel_behind(ego, follower, p)
    return before, after


def change_is_safe(ego: Vehicle, leader: Vehicle | None, follower: Vehicle | None,
                   p: IDMParams, b_safe: float, ego_check: bool) -> bool:
    """MOBIL safety of cutting in between ``leader`` and ``follower``: both new gaps > 0 m,
    ã_n >= -b_safe and, with ``ego_check``, ã_c >= -b_safe (b_safe [m/s2] a magnitude)."""
    if gap_between(leader, ego.x, p.length) <= 0.0:
        return False
    if follower is not None and gap_between(ego, follower.x, p.length) <= 0.0:
        return False
    if ego_check and ego_accel(ego, leader, p) < -b_safe:
        return False
    nf = new_follower_accels(ego, leader, follower, p)
    if nf is not None and nf[1] < -b_safe:
        return False
    return True


# ---------------------------------------------------------------------------------------
# NEO terms
# ---------------------------------------------------------------------------------------

@dataclass
class Broadcast:
    """The broadcast of one blockage: x_h, x_t [m], v_avg[lane] [m/s] and the blockage's
    lane (NEO's incident lane); valid False: no broadcast."""

    valid: bool = False
    x_head: float = 0.0
    x_tail: float = 0.0
    v_avg: tuple = ()
    lane: int = -1


def anneal(x: float, ramp_pos: float, distance: float) -> float:
    """Scale of lambda_s for routed vehicles: clip((ramp_pos - x) / distance, 0, 1) [-]
    (x, ramp_pos, distance [m]); a step at ramp_pos when distance is 0."""
    if distance <= 0.0:
        return 1.0 if x < ramp_pos else 0.0
    return min(1.0, max(0.0, (ramp_pos - x) / distance))


def mandatory_headway(x: float, lane: int, ramp_pos: float, ramp_lane: int,
                      x_safe: float) -> float:
    """h_route(l) [m]: distance from x [m] to the stopped virtual vehicle of ``lane`` for an
    off-ramp at ramp_pos [m] reached from ramp_lane, ramp_pos - x - (|l - q| - 1) x_safe;
    +inf in ramp_lane (the paper's h_{m,l}, with q = 0)."""
    if lane == ramp_lane:
        return math.inf
    return ramp_pos - x - (abs(lane - ramp_lane) - 1) * x_safe


def lane_end_headway(geo: Geometry, x: float, lane: int, end: float, x_safe: float) -> float:
    """h_end(l) [m] of a vehicle at x [m] for ``lane``, whose stretch holding x ends at
    ``end`` [m]: end - x - (d_l - 1) x_safe, d_l the lanes from l to the nearest lane that
    exists at the end; +inf when the stretch runs to the road end."""
    if end == math.inf:
        return math.inf
    return end - x - (geo.exit_distance(lane, end) - 1) * x_safe


def overtaking_point(x: float, x_head: float, v_old: float, v_new: float) -> float:
    """x_int [m] = x + v_n (x - x_h) / (v_o - v_n); +inf when v_n <= v_o [m/s]."""
    if v_new <= v_old:
        return math.inf
    return x + v_new * (x - x_head) / (v_old - v_new)


def realign(h: float, ramp_pos: float, x_tail: float, x_int: float, x_safe: float) -> float:
    """h'_{m,l} [m]: the virtual vehicle moved to the jam tail (h - x_end + x_t) when the
    head cannot be overtaken before the ramp (x_int + x_safe > ramp_pos), else h."""
    if x_int + x_safe > ramp_pos:
        return h - ramp_pos + x_tail
    return h


def mandatory_gain(h_old: float, h_new: float, v: float, p: IDMParams, v0: float) -> float:
    """g_mandatory = f(h_new, v, 0) - f(h_old, v, 0) [m/s2] (stopped virtual vehicles; v0
    [m/s]: the ego's desired speed)."""
    return idm(h_new, v, 0.0, p, v0) - idm(h_old, v, 0.0, p, v0)


def downstream_gain(x: float, v: float, bc: Broadcast, lane: int, target: int,
                    p: IDMParams, v0: float) -> float:
    """g_downstream = f(h_d, v, v_avg[n]) - f(h_d, v, v_avg[o]) [m/s2], h_d = x_t - x;
    0 at or past the tail (v0 [m/s]: the ego's desired speed)."""
    h_d = bc.x_tail - x
    if h_d <= 0.0:
        return 0.0
    return idm(h_d, v, bc.v_avg[target], p, v0) - idm(h_d, v, bc.v_avg[lane], p, v0)


def blockages(spec: RunSpec, incidents: list[Vehicle]) -> list:
    """The blockages a run broadcasts, in row order: its incident vehicles (Incident.all's
    order, i.e. by id) and then every closure of road.closures (Road's sorted order)."""
    return list(incidents) + list(spec.road.closures)


def detect(spec: RunSpec, lanes: Lanes, blockage: Vehicle | Closure) -> Broadcast:
    """The true broadcast of a blockage from the current state: an incident vehicle
    (invalid while it is not on the road), or a closure, whose head x_h is its start.

    The queue is walked upstream from the head in the blockage lane, as docs/model.md
    states for the incident vehicle: a vehicle belongs to it while slower than
    queue_speed with a gap x_ahead - length - x below queue_gap to the one ahead, the head
    counting as a vehicle at x_h. Behind a closure's head are the vehicles of its lane at
    x <= x_h (one the overlap guard stopped at the lane end included); those beyond the
    closure are ahead of it. In v_avg the closure's head counts as a stopped vehicle of its
    lane at x_h, as the incident vehicle counts in its own (so a closed lane nobody queues
    in does not look free)."""
    det = spec.detection
    if isinstance(blockage, Vehicle):
        if blockage not in lanes[blockage.lane]:
            return Broadcast(valid=False)
        lane = blockage.lane
        queue_lane = lanes[lane]
        x_head = blockage.x
        behind = queue_lane[queue_lane.index(blockage) + 1:]
        closed_lane = -1
    else:
        lane, x_head = blockage.lane, blockage.start
        behind = [veh for veh in lanes[lane] if veh.x <= x_head]
        closed_lane = lane  # a closure: its head is a stopped vehicle
    x_tail = x_head
    x_ahead = x_head
    for veh in behind:
        if veh.v < det.queue_speed and x_ahead - spec.idm.length - veh.x < det.queue_gap:
            x_tail = veh.x
            x_ahead = veh.x
        else:
            break
    v_avg = []
    for index, vehicles in enumerate(lanes):
        near = [veh.v for veh in vehicles if abs(veh.x - x_tail) <= det.window]
        if index == closed_lane and abs(x_head - x_tail) <= det.window:
            near.append(0.0)  # the closure's head, standing in for a stopped incident vehicle
        total = 0.0
        for s in near:
            total += s
        v_avg.append(total / len(near) if near else spec.idm.v0)
    return Broadcast(True, x_head, x_tail, tuple(v_avg), lane)


def with_noise(bc: Broadcast, spec: RunSpec, seed: int, update: int, row: int = 0
               ) -> Broadcast:
    """Broadcast update number ``update`` of blockage ``row`` with detection noise:
    N(0, sigma_x) on x_h and x_t (quantities 32 row + 0, 1), N(0, sigma_v) on v_avg[l]
    (quantity 32 row + 2 + l) clipped at 0."""
    if not bc.valid:
        return bc
    sx, sv = spec.detection.sigma_x, spec.detection.sigma_v
    x_head, x_tail, v_avg = bc.x_head, bc.x_tail, list(bc.v_avg)
    q = 32 * row
    if sx > 0.0:
        x_head += sx * normal_py(seed, STREAM_DETECTION, q + 0, update)
        x_tail += sx * normal_py(seed, STREAM_DETECTION, q + 1, update)
    if sv > 0.0:
        v_avg = [max(0.0, s + sv * normal_py(seed, STREAM_DETECTION, q + 2 + lane, update))
                 for lane, s in enumerate(v_avg)]
    return Broadcast(True, x_head, x_tail, tuple(v_avg), bc.lane)


# ---------------------------------------------------------------------------------------
# V2X reception (the per-vehicle path)
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Reception:
    """The reception parameters of a run on the per-vehicle path: delay [steps]
    D = ceil(latency / dt) (to 1e-9), loss [-], burst [updates] (inf: independent losses),
    range [m] and max_age [s] (inf: none), sidelink: the distance reception of
    SIDELINK_PRR applies, readers: the classes that read the broadcast."""

    delay: int
    loss: float
    burst: float
    range: float
    max_age: float
    sidelink: bool
    readers: frozenset

    @classmethod
    def of(cls, spec: RunSpec) -> "Reception":
        d = spec.detection
        inf = math.inf
        return cls(max(0, math.ceil(d.latency / spec.sim.dt - 1e-9)), d.loss,
                   inf if d.burst is None else d.burst, inf if d.range is None else d.range,
                   inf if d.max_age is None else d.max_age, d.profile == "sidelink",
                   frozenset(c for c, w in ((HUMAN, spec.human), (CAV, spec.cav))
                             if w.uses_broadcast))


def sidelink_prr(d: float) -> float:
    """Packet reception ratio [-] of the sidelink profile at distance d >= 0 [m]: linear
    between the points of SIDELINK_PRR, held at the last one beyond it."""
    for (d0, p0), (d1, p1) in zip(SIDELINK_PRR, SIDELINK_PRR[1:]):
        if d <= d1:
            return p0 + (p1 - p0) * (d - d0) / (d1 - d0)
    return SIDELINK_PRR[-1][1]


def update_lost(veh: Vehicle, r: Reception, u1: float) -> bool:
    """Whether ``veh`` misses the update whose loss draw is u1 [0, 1): independently
    (burst inf) when u1 < loss; else by its Gilbert-Elliott state, advanced first (good
    -> bad when u1 < loss / (burst (1 - loss)), bad stays bad when u1 < 1 - 1 / burst):
    lost while bad."""
    if r.burst == math.inf:
        return u1 < r.loss
    if veh.bad:
        veh.bad = u1 < 1.0 - 1.0 / r.burst
    else:
        veh.bad = u1 < r.loss / (r.burst * (1.0 - r.loss))
    return veh.bad


def receive(veh: Vehicle, rows: list[Broadcast], k_u: int, u: int, r: Reception,
            seed: int) -> None:
    """Deliver update number u, computed at step k_u, to the reading vehicle ``veh``: one
    loss outcome for all rows (update_lost, draw U1 = uniform(seed, STREAM_V2X, id, 64 u));
    an invalid row is then received; a valid one only within range (x_t - x <= range) and,
    sidelink, when U2(b) = uniform(seed, STREAM_V2X, id, 64 u + 1 + b) < PRR(max(0,
    x_t - x)). A received row replaces the one held of its blockage."""
    if update_lost(veh, r, uniform_py(seed, STREAM_V2X, veh.vid, 64 * u)):
        return
    for b, row in enumerate(rows):
        if row.valid:
            if r.range < math.inf and row.x_tail - veh.x > r.range:
                continue
            if r.sidelink and not (uniform_py(seed, STREAM_V2X, veh.vid, 64 * u + 1 + b)
                                   < sidelink_prr(max(0.0, row.x_tail - veh.x))):
                continue
        veh.held[b] = (row, k_u)


def usable_rows(held: dict, k: int, dt: float, max_age: float) -> list[int]:
    """The blockages whose held row is usable at step k: valid and computed at most
    max_age [s] (to 1e-9 s) ago (dt [s]); in blockage order."""
    return [b for b in sorted(held) if held[b][0].valid
            and (k - held[b][1]) * dt <= max_age + TIME_EPS]


def read_row(held: dict, x: float, k: int, dt: float, max_age: float) -> int | None:
    """The blockage whose held row a vehicle at x [m] reads at step k: among the usable
    rows (usable_rows), the one with the smallest head x_h > x, else the one with the
    largest x_h; on equal heads the lower blockage index; None when none is usable."""
    usable = usable_rows(held, k, dt, max_age)
    ahead = [b for b in usable if held[b][0].x_head > x]
    if ahead:
        return min(ahead, key=lambda b: (held[b][0].x_head, b))
    if usable:
        return max(usable, key=lambda b: (held[b][0].x_head, -b))
    return None


def information_age(held: dict, k: int, dt: float, max_age: float) -> float:
    """Age [s] at step k of a vehicle's information: since the newest computation among
    its usable rows (usable_rows); +inf when none is usable."""
    usable = usable_rows(held, k, dt, max_age)
    if not usable:
        return math.inf
    return (k - max(held[b][1] for b in usable)) * dt


# ---------------------------------------------------------------------------------------
# The generalised incentive
# ---------------------------------------------------------------------------------------

def weights_of(spec: RunSpec, veh: Vehicle) -> Weights:
    """The incentive weights of a vehicle's class."""
    return spec.cav if veh.cls == CAV else spec.human


def incentive(spec: RunSpec, lanes: Lanes, ego: Vehicle, target: int, cur_leader,
              cur_follower, new_leader, new_follower, bc: Broadcast):
    """The weighted incentive [m/s2] of ``ego`` moving to lane ``target``, as
    (total, reason), or None when the change is unsafe.

    total = lambda_s' g_ego + lambda_p g_neighbors + lambda_m g_mandatory
    + lambda_d g_downstream; reason: which weighted term dominates. The mandatory headway
    of a lane is min(h_end, h_route) for every vehicle (h_route: routed vehicles only;
    realignment moves h_route alone); lambda_s is annealed towards the nearer of the
    ego's own lane end and, routed, its off-ramp.
    """
    p, lc, geo = spec.idm, spec.lc, lanes.geo
    if not change_is_safe(ego, new_leader, new_follower, p, b_safe_of(spec, lanes, ego),
                          lc.ego_check):
        return None
    w = weights_of(spec, ego)
    g_ego = ego_accel(ego, new_leader, p) - ego_accel(ego, cur_leader, p)
    nf = new_follower_accels(ego, new_leader, new_follower, p)
    g_new_follower = 0.0 if nf is None else nf[1] - nf[0]
    g_neighbors = g_new_follower + old_follower_gain(ego, cur_leader, cur_follower, p)
    routed = ego.route == RAMP
    own_end = lanes.own_end(ego)
    lambda_s = w.lambda_s
    mandatory_point = min(own_end, ego.ramp_pos if routed else math.inf)
    if mandatory_point < math.inf:
        lambda_s = lambda_s * anneal(ego.x, mandatory_point, lc.anneal_distance)
    h_old = h_new = math.inf
    if routed:
        ramp, ramp_lane = ego.ramp_pos, ego.ramp_lane
        h_old = mandatory_headway(ego.x, ego.lane, ramp, ramp_lane, lc.x_safe)
        h_new = mandatory_headway(ego.x, target, ramp, ramp_lane, lc.x_safe)
        behind_queue = ego.x < bc.x_tail or (ego.lane == ramp_lane and ego.x < bc.x_head)
        if w.realign and bc.valid and behind_queue and bc.x_head < ramp:
            inc_lane = bc.lane
            side = inc_lane + 1 if inc_lane + 1 < geo.n_lanes else inc_lane - 1
            x_int = overtaking_point(ego.x, bc.x_head, bc.v_avg[inc_lane], bc.v_avg[side])
            h_old = realign(h_old, ramp, bc.x_tail, x_int, lc.x_safe)
            h_new = realign(h_new, ramp, bc.x_tail, x_int, lc.x_safe)
    h_old = min(lane_end_headway(geo, ego.x, ego.lane, own_end, lc.x_safe), h_old)
    h_new = min(lane_end_headway(geo, ego.x, target, geo.lane_end(target, ego.x), lc.x_safe),
                h_new)
    term_m = 0.0  # f(+inf, v, 0) - f(+inf, v, 0) without a mandatory point in either lane
    if h_old < math.inf or h_new < math.inf:
        term_m = w.lambda_m * mandatory_gain(h_old, h_new, ego.v, p, ego.v0)
    if w.lc_model == "mobil-keep-right":
        term_s = keep_right_gain(spec, ego, target, cur_leader, cur_follower, new_leader,
                                 new_follower, lambda_s)
    else:
        term_s = lambda_s * g_ego + w.lambda_p * g_neighbors
    lambda_d = w.lambda_d
    if ego.route == RAMP and w.lambda_d_routed is not None:
        lambda_d = w.lambda_d_routed
    term_d = 0.0
    if lambda_d > 0.0 and bc.valid and downstream_applies(w, ego.lane, target, bc.lane):
        term_d = lambda_d * downstream_gain(ego.x, ego.v, bc, ego.lane, target, p, ego.v0)
    return term_s + term_m + term_d, change_reason(term_s, term_m, term_d)


def downstream_applies(w: Weights, lane: int, target: int, incident_lane: int) -> bool:
    """The downstream term acts on lane -> target under the class's scope: 'all' pairs,
    'incident-lane' (pairs with the incident lane), 'leaving' (out of the incident lane)."""
    if w.downstream_scope == "all":
        return True
    if w.downstream_scope == "incident-lane":
        return incident_lane in (lane, target)
    return lane == incident_lane


def merge_goal(spec: RunSpec, lanes: Lanes, veh: Vehicle) -> tuple[int, float, bool] | None:
    """The gap-seeking goal of ``veh`` as (direction -1 / +1, failure point [m], whether
    that point is the end of its own lane), or None:
    the nearer of (a routed vehicle outside its ramp lane q_k: towards q_k, failure point
    r_k - fail_offset) and (its own lane ends at e = end(o, x) < +inf: towards the nearest
    lane that exists at e, the right on a tie, failure point e); on equal failure points
    the routed goal. The lane-end goal holds while the vehicle is in the ending stretch,
    also when the guard has stopped it right at e."""
    goals = []
    end = lanes.own_end(veh)
    if veh.route == RAMP and veh.lane != veh.ramp_lane:
        toward = 1 if veh.ramp_lane > veh.lane else -1
        fail = veh.ramp_pos - spec.road.fail_offset
        goals.append((toward, fail, fail == end))
    if end < math.inf:
        goals.append((exit_side(lanes.geo, veh.lane, end), end, True))
    if not goals:
        return None
    return min(goals, key=lambda goal: goal[1])


def exit_side(geo: Geometry, lane: int, pos: float) -> int:
    """The direction (-1 right, +1 left) from ``lane`` towards the nearest lane that
    exists at pos [m]; the right when both sides are as near."""
    for distance in range(1, geo.n_lanes):
        if lane - distance >= 0 and geo.exists(lane - distance, pos):
            return -1
        if lane + distance < geo.n_lanes and geo.exists(lane + distance, pos):
            return 1
    raise ValueError(f"no lane exists at x = {pos!r} m")


def b_safe_of(spec: RunSpec, lanes: Lanes, veh: Vehicle) -> float:
    """The safe deceleration [m/s2] a vehicle's change may impose on its new follower:
    lc.b_safe, rising for a vehicle with a gap-seeking goal (:func:`merge_goal`: a routed
    vehicle outside its ramp lane, a vehicle whose lane ends; with merging on) linearly to
    lc.b_safe_urgent over the last merge_distance before the goal's failure point."""
    lc = spec.lc
    goal = merge_goal(spec, lanes, veh) if lc.merge_distance > 0.0 else None
    if goal is None:
        return lc.b_safe
    fail_pos = goal[1]
    frac = min(1.0, max(0.0, 1.0 - (fail_pos - veh.x) / lc.merge_distance))
    return lc.b_safe + frac * (lc.b_safe_urgent - lc.b_safe)


def merging_advice(spec: RunSpec, lanes: Lanes, veh: Vehicle, lane: int) -> float:
    """The acceleration cap [m/s2] of a vehicle whose change towards its goal lane
    ``lane`` (:func:`merge_goal`) is blocked: brake at merge_decel to let a blocking
    follower in that lane pass when it drives alongside (less than a vehicle length
    behind) and is not slower than the ego by LET_PASS_MARGIN or more, unless followers
    yield (lc.yield_decel > 0); else follow that lane's leader (IDM, braking at most
    merge_decel). The leader and follower are the real vehicles of the lane's stretch
    holding the ego's x: docs/model.md lets the lane-end obstacle act in car following
    and MOBIL's terms only, so not here."""
    p, lc = spec.idm, spec.lc
    leader, follower = lanes.beside(lane, veh.x)
    if follower is not None:
        gap_back = veh.x - p.length - follower.x
        blocks = (gap_back <= 0.0 or idm(gap_back, follower.v, veh.v, p, follower.v0)
                  < -b_safe_of(spec, lanes, veh))
        if (lc.yield_decel == 0.0 and gap_back < p.length and blocks
                and follower.v >= veh.v - LET_PASS_MARGIN):
            return -lc.merge_decel
    return max(-lc.merge_decel, accel_behind(leader, veh, p))


def keep_right_gain(spec: RunSpec, ego: Vehicle, target: int, cur_leader, cur_follower,
                    new_leader, new_follower, lambda_s: float) -> float:
    """The local gain [m/s2] of MOBIL's asymmetric ('European') rules (Kesting, Treiber,
    Helbing 2007), lane 0 the rightmost:
    to the right: lambda_s (a~_c^eur - a_c) + lambda_p (a~_o - a_o) + bias,
    to the left:  lambda_s (a~_c - a_c^eur) + lambda_p (a~_n - a_n) - bias,
    where the ego's acceleration in the right lane of the pair is capped by the one behind
    the left lane's leader when that leader is slower than the ego and faster than v_crit
    (no passing on the right)."""
    p, w = spec.idm, weights_of(spec, ego)
    a_current = ego_accel(ego, cur_leader, p)
    a_target = ego_accel(ego, new_leader, p)
    if target < ego.lane:  # right: the current lane is the left lane of the pair
        left_leader = cur_leader
        if left_leader is not None and ego.v > left_leader.v > w.v_crit:
            a_target = min(a_target, a_current)
        follower_gain = old_follower_gain(ego, cur_leader, cur_follower, p)
        return lambda_s * (a_target - a_current) + w.lambda_p * follower_gain + w.bias_right
    left_leader = new_leader
    if left_leader is not None and ego.v > left_leader.v > w.v_crit:
        a_current = min(a_current, a_target)
    nf = new_follower_accels(ego, new_leader, new_follower, p)
    follower_gain = 0.0 if nf is None else nf[1] - nf[0]
    return lambda_s * (a_target - a_current) + w.lambda_p * follower_gain - w.bias_right


def change_reason(term_s: float, term_m: float, term_d: float) -> int:
    """The logged reason: mandatory if its weighted term is the largest in magnitude
    (ties with downstream go to mandatory, with speed to speed), else downstream if larger
    than the speed term, else speed."""
    if abs(term_m) > abs(term_s) and abs(term_m) >= abs(term_d):
        return REASON_MANDATORY
    if abs(term_d) > abs(term_s):
        return REASON_DOWNSTREAM
    return REASON_SPEED


def may_change(spec: RunSpec, veh: Vehicle, t: float) -> bool:
    """Eligible for a lane change at time t [s]: not the incident vehicle, cooldown
    elapsed, and not a routed vehicle past its r_k - fail_offset (committed)."""
    if veh.cls == INCIDENT or t < veh.next_change - 1e-9:
        return False
    if veh.route == RAMP and veh.x >= veh.ramp_pos - spec.road.fail_offset:
        return False
    return True


def wanted_direction(spec: RunSpec, lanes: Lanes, veh: Vehicle,
                     bc: Broadcast) -> tuple[int, float]:
    """Wanted direction of ``veh`` on the state at t, -1 (right), +1 (left) or 0 (stay),
    and its incentive [m/s2]. Only a lane that exists at the ego's x is considered; a
    direction qualifies when safe with incentive > threshold; the larger incentive wins,
    an exact tie goes to the right (lower) lane."""
    cur_leader, cur_follower = lanes.own(veh)
    best_dir, best = 0, spec.lc.threshold
    for direction in (-1, +1):
        target = veh.lane + direction
        if not 0 <= target < lanes.geo.n_lanes or not lanes.geo.exists(target, veh.x):
            continue
        new_leader, new_follower = lanes.target(target, veh.x)
        result = incentive(spec, lanes, veh, target, cur_leader, cur_follower, new_leader,
                           new_follower, bc)
        if result is not None and result[0] > best:
            best_dir, best = direction, result[0]
    return best_dir, best


def hold(spec: RunSpec, veh: Vehicle, direction: int, g: float, t: float,
         strategic: bool) -> int:
    """The direction veh may change to at time t [s], given its wanted direction (the best
    safe one above the threshold; 0: none) and its incentive g [m/s2]; 0 while the change
    must wait.

    Every change waits until its direction has been wanted at every decision for
    lc.persistence [s] (the timer restarts when the wanted direction changes). A keep-right
    change (to the right, above the threshold only thanks to the bias, of a mobil-keep-right
    driver) also waits keep_right_time. Any other change that is not strategic (towards the
    ramp, or away from a stopped leader within 100 m) also waits until the relative gain
    accumulated in its direction (signed, + left) reaches lc.speed_gain_threshold
    [s]: a decision with a wanted direction adds dt * g * 1 s / max(v, 10 m/s) in it
    (from 0 when the sum pointed the other way), one without (or with a keep-right change)
    halves it per second. The sum is spent when a change is decided."""
    if direction == 0 or direction != veh.wish:
        veh.wish, veh.wish_since = direction, t
    w = weights_of(spec, veh)
    keep_right = (direction < 0 and w.lc_model == "mobil-keep-right"
                  and g - w.bias_right <= spec.lc.threshold)
    need, gain_need = spec.lc.persistence, 0.0
    if direction == 0 or keep_right:
        veh.wish_gain *= 0.5 ** spec.sim.dt
    else:
        if veh.wish_gain * direction < 0.0:
            veh.wish_gain = 0.0
        veh.wish_gain += direction * spec.sim.dt * g * 1.0 / max(veh.v, 10.0)
        if not strategic:
            gain_need = spec.lc.speed_gain_threshold
    if direction == 0:
        return 0
    if keep_right:
        need = max(need, w.keep_right_time)
    if t - veh.wish_since < need - 1e-9 or veh.wish_gain * direction < gain_need - 1e-12:
        return 0
    veh.wish_gain = 0.0
    return direction


def strategic_change(geo: Geometry, veh: Vehicle, direction: int, leader: Vehicle | None,
                     own_end: float) -> bool:
    """A change LC2013 makes for its route or to avoid getting stuck (no accumulated gain
    needed): a routed vehicle's change to the right (towards the ramp); a change into a
    lane nearer to a lane that exists where the ego's own lane ends (own_end [m], +inf:
    it does not) than its own lane; any change away from a stopped leader (the incident
    vehicle, the lane-end obstacle) whose front is less than REACT_TO_STOPPED ahead of
    the ego's (the obstacle's front: the lane end + length)."""
    if veh.route == RAMP and direction < 0:
        return True
    if own_end < math.inf and (geo.exit_distance(veh.lane + direction, own_end)
                               < geo.exit_distance(veh.lane, own_end)):
        return True
    return (leader is not None and leader.cls in (INCIDENT, OBSTACLE) and leader.v == 0.0
            and leader.x - veh.x < REACT_TO_STOPPED)


def covered_time(x: float, x_new: float, pos: float, length: float, dt: float) -> float:
    """Time [s] of a step dt [s] in which a vehicle whose front moves linearly from x to
    x_new [m] covers the point pos [m] with its body (pos <= front < pos + length)."""
    if x_new == x:
        return dt if pos <= x < pos + length else 0.0
    start, end = max(x, pos), min(x_new, pos + length)
    return dt * (end - start) / (x_new - x) if end > start else 0.0


# ---------------------------------------------------------------------------------------
# Insertion
# ---------------------------------------------------------------------------------------

def insertion_speed(leader: Vehicle | None, pos: float, p: IDMParams,
                    v0: float) -> float | None:
    """Speed [m/s] at which a vehicle of desired speed v0 [m/s] enters at x = pos [m]
    behind ``leader`` (a vehicle or a lane-end obstacle; None: none): v0 without a leader,
    else the largest of v0, v0 - 0.5, ..., 0 at which IDM behind the leader gives an
    acceleration >= -insert_decel (none: -b); None (wait) when the gap
    x_lead - length - pos is below s0 or no speed qualifies."""
    limit = p.b if p.insert_decel is None else p.insert_decel
    if leader is None:
        return v0
    gap = leader.x - p.length - pos
    if gap < p.s0:
        return None
    m = 0
    while True:
        speed = max(0.0, v0 - m * INSERT_SPEED_STEP)
        if idm(gap, speed, leader.v, p, v0) >= -limit:
            return speed
        if speed == 0.0:
            return None
        m += 1


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------

class _Run:
    """The state of one reference run and its step phases. per_vehicle: force the
    per-vehicle reception path (True) or the shared broadcast (False); None: the path the
    spec needs (per-vehicle unless detection.ideal with at most one blockage)."""

    def __init__(self, spec: RunSpec, seed: int, record_every: int, detectors=None,
                 per_vehicle: bool | None = None):
        self.spec = spec
        self.seed = seed
        self.record_every = record_every
        self.arrivals = schedule(spec, seed)
        self.dt = spec.sim.dt
        self.n_steps = int(round(spec.sim.horizon / self.dt))
        self.geo = Geometry.of(spec)
        nl = self.geo.n_lanes
        self.lanes = Lanes(self.geo, spec.idm.length)
        self.queues: list[list[Vehicle]] = [[] for _ in self.geo.entrances]
        self.released = 0
        self.metrics = np.zeros(N_METRICS)
        self.fcd: list[tuple] = []
        self.log: list[tuple] = []
        self.step = -1
        self.incidents = self.incident_vehicles()
        self.incident_exited = False
        self.to_appear = [veh for veh in self.incidents if veh.incident.start > 0.0]
        for veh in self.incidents:
            if veh.incident.start == 0.0:
                self.place(veh)
        self.blockages = blockages(spec, self.incidents)
        if per_vehicle is None:
            per_vehicle = not spec.detection.ideal or len(self.blockages) > 1
        self.reception = Reception.of(spec) if per_vehicle else None
        self.sent: dict[int, tuple[int, list[Broadcast]]] = {}  # step -> (update, rows)
        self.bc = Broadcast(valid=False)
        self.bc_every = max(1, int(round(spec.detection.period / self.dt)))
        self.uses_bc = spec.reads_broadcast
        self.advice: dict[int, float] = {}  # vehicle id -> acceleration cap [m/s2]
        self.draining = False
        self.drain_metrics = np.zeros(N_METRICS)
        self.acc = self.metrics  # where counts go: metrics, or drain_metrics while draining
        self.trips: list[tuple[int, float]] = []  # (class, travel time [s]) by the end
        self.detectors = detectors
        self.det = None
        if detectors is not None:
            n_int = max(1, math.ceil(spec.sim.horizon / detectors.interval - 1e-9))
            self.det = np.zeros((n_int, len(detectors.positions), nl, 4))

    def incident_vehicles(self) -> list[Vehicle]:
        """The incident vehicles of Incident.all, not yet on the road: the first has id 0,
        the k-th further one id n_arrivals + k (after the arrivals' ids 1..n_arrivals);
        stopped ones at speed 0, slow ones at their speed."""
        n = len(self.arrivals)
        out = []
        for k, inc in enumerate(self.spec.incident.all):
            speed = 0.0 if inc.kind == "stopped" else inc.speed
            out.append(Vehicle(0 if k == 0 else n + k, INCIDENT, MAIN, inc.lane, inc.pos,
                               speed, v0=self.spec.idm.v0, incident=inc))
        return out

    def place(self, veh: Vehicle) -> None:
        """Put an incident vehicle on its lane at its place: behind every vehicle at
        x >= its position, with acceleration 0."""
        lane = self.lanes[veh.lane]
        veh.accel = 0.0
        lane.insert(sum(1 for other in lane if other.x >= veh.x), veh)

    def count(self, cls: int, column: int, amount: float = 1.0) -> None:
        """Add to a per-class metric column (of the drain's scratch while draining)."""
        self.acc[cls * N_PER_CLASS + column] += amount

    # 0 ---------------------------------------------------------------------------------
    def update_incidents(self, t: float) -> None:
        """At t [s]: remove every incident vehicle on the road whose end has come
        (end <= t, to 1e-9 s); then every one not yet appeared whose start has come
        appears at its place (stopped, or at its speed) if no vehicle of its lane is less
        than a vehicle length from it, else it tries again at the next step. Each appears
        once (one that left by the road end, or was removed, is gone for good); the
        appearance does not look at the end (one blocked until after its end appears and
        is removed at the next step)."""
        for veh in self.incidents:
            end = veh.incident.end
            lane = self.lanes[veh.lane]
            if end is not None and end <= t + TIME_EPS and veh in lane:
                lane.remove(veh)
        for veh in list(self.to_appear):
            inc = veh.incident
            if inc.start > t + TIME_EPS or any(abs(other.x - inc.pos) < self.spec.idm.length
                                               for other in self.lanes[veh.lane]):
                continue
            self.to_appear.remove(veh)
            self.place(veh)

    # 1 ---------------------------------------------------------------------------------
    def update_broadcast(self, step: int) -> None:
        """Every period (update number u = step // period steps): the broadcast of the
        blockage, with noise, shared by every vehicle and held in between; on the
        per-vehicle path the noisy row of every blockage (:func:`blockages`), and at each
        step the delivery (:func:`receive`) of the update computed ``delay`` steps ago to
        every reading vehicle on the road."""
        if not self.uses_bc:
            return
        if self.reception is None:
            if step % self.bc_every == 0 and self.blockages:
                self.bc = with_noise(detect(self.spec, self.lanes, self.blockages[0]),
                                     self.spec, self.seed, step // self.bc_every)
            return
        if step % self.bc_every == 0:
            u = step // self.bc_every
            self.sent[step] = (u, [with_noise(detect(self.spec, self.lanes, blk), self.spec,
                                              self.seed, u, b)
                                   for b, blk in enumerate(self.blockages)])
        k_u = step - self.reception.delay
        if k_u not in self.sent:
            return
        u, rows = self.sent.pop(k_u)
        for lane in self.lanes:
            for veh in lane:
                if veh.cls in self.reception.readers:
                    receive(veh, rows, k_u, u, self.reception, self.seed)

    def broadcast_of(self, veh: Vehicle) -> Broadcast:
        """The broadcast ``veh`` reads at the current step: the shared one, or on the
        per-vehicle path the held row :func:`read_row` picks (invalid when none, or for a
        class that does not read the broadcast)."""
        r = self.reception
        if r is None:
            return self.bc
        if veh.cls not in r.readers:
            return Broadcast(valid=False)
        b = read_row(veh.held, veh.x, self.step, self.dt, r.max_age)
        return Broadcast(valid=False) if b is None else veh.held[b][0]

    # 2 ---------------------------------------------------------------------------------
    def decide(self, t: float) -> list[tuple[Vehicle, int]]:
        """Every eligible vehicle's wanted direction on the state at t, front to back
        (equal positions: lower lane first). A vehicle in its gap-seeking zone (within
        merge_distance of its goal's failure point, :func:`merge_goal`) that does not
        change towards its goal gets its merging advice, and the follower in the goal lane
        its yielding advice (not a follower less than s0 behind the rear of a vehicle whose
        lane ends: it passes, as it could never open a gap the merger accepts); neither
        when the goal lane does not exist at its x."""
        spec, lc, lanes = self.spec, self.spec.lc, self.lanes
        wanted = []
        for lane in lanes:
            for veh in lane:
                if may_change(spec, veh, t):
                    d, g = wanted_direction(spec, lanes, veh, self.broadcast_of(veh))
                    leader, _ = lanes.own(veh)
                    d = hold(spec, veh, d, g, t, strategic_change(
                        self.geo, veh, d, leader, lanes.own_end(veh)))
                    if d != 0:
                        wanted.append((veh, d))
                    goal = merge_goal(spec, lanes, veh) if lc.merge_distance > 0.0 else None
                    if goal is None or d == goal[0] or veh.x < goal[1] - lc.merge_distance:
                        continue
                    goal_lane = veh.lane + goal[0]
                    if not self.geo.exists(goal_lane, veh.x):
                        continue
                    self.advise(veh, merging_advice(spec, lanes, veh, goal_lane))
                    _, follower = lanes.beside(goal_lane, veh.x)
                    if lc.yield_decel > 0.0 and follower is not None \
                            and follower.cls != INCIDENT and not (
                                goal[2] and veh.x - spec.idm.length - follower.x
                                < spec.idm.s0):
                        self.advise(follower, max(-lc.yield_decel, accel_behind(
                            veh, follower, spec.idm)))
        wanted.sort(key=lambda item: (-item[0].x, item[0].lane))
        return wanted

    def advise(self, veh: Vehicle, accel: float) -> None:
        """Cap veh's next IDM acceleration at ``accel`` [m/s2] (the lowest advice wins)."""
        self.advice[veh.vid] = min(self.advice.get(veh.vid, math.inf), accel)

    def apply(self, wanted: list[tuple[Vehicle, int]], t: float) -> None:
        """Apply the wanted changes in order, each re-checked for safety on the lanes as
        already changed."""
        spec, p = self.spec, self.spec.idm
        for veh, d in wanted:
            origin, target = veh.lane, veh.lane + d
            new_leader, new_follower = self.lanes.target(target, veh.x)
            if not change_is_safe(veh, new_leader, new_follower, p,
                                  b_safe_of(spec, self.lanes, veh), spec.lc.ego_check):
                continue
            cur_leader, cur_follower = self.lanes.own(veh)
            _, reason = incentive(spec, self.lanes, veh, target, cur_leader, cur_follower,
                                  new_leader, new_follower, self.broadcast_of(veh))
            self.lanes[origin].remove(veh)
            veh.lane = target
            self.lanes[target].append(veh)
            sort_lane(self.lanes[target])
            veh.next_change = t + spec.lc.cooldown
            self.count(veh.cls, LANE_CHANGES)
            if target == veh.last_from:
                self.count(veh.cls, REVERSED)
                if t - veh.last_change <= REVERSAL_WINDOW + 1e-9:
                    self.count(veh.cls, REVERSED_QUICK)
            if veh.x < EARLY_DISTANCE:
                self.count(veh.cls, EARLY_CHANGES)
            veh.last_from, veh.last_change = origin, t
            self.log.append((t, veh.vid, origin, target, veh.x, reason))

    # 3 ---------------------------------------------------------------------------------
    def move(self, step: int) -> None:
        """Synchronous IDM + noise, ballistic update, overlap guard (front to back), then
        the waiting at lane ends. A vehicle's leader is the one ahead of it at t when in
        its stretch, else its stretch's lane-end obstacle (gap x_lead - length - x with
        x_lead = end + length, speed 0), which the guard enforces as x' <= end, v' = 0."""
        p, dt = self.spec.idm, self.dt
        for lane_index, lane in enumerate(self.lanes):
            ahead_old: tuple[float, float] | None = None  # (x, v) at t of the one ahead
            ahead_new: tuple[float, float] | None = None  # (x, v) at t + dt
            for veh in lane:
                x, v = veh.x, veh.v
                end = self.lanes.end_of(self.lanes.stretch_of(lane_index, x))
                in_stretch = ahead_old is not None and ahead_old[0] <= end
                leader_old = ahead_old if in_stretch else None
                leader_new = ahead_new if in_stretch else None
                if leader_old is None and end < math.inf:  # the lane-end obstacle
                    leader_old = (end + p.length, 0.0)
                if veh.cls == INCIDENT and veh.incident.kind == "stopped":
                    acc, x_new, v_new = 0.0, x, 0.0
                else:
                    v0 = veh.incident.speed if veh.cls == INCIDENT else veh.v0
                    if leader_old is None:
                        acc = idm(math.inf, v, 0.0, p, v0)
                    else:
                        acc = idm(leader_old[0] - p.length - x, v, leader_old[1], p, v0)
                    if veh.vid in self.advice:
                        acc = min(acc, self.advice.pop(veh.vid))
                    if veh.cls != INCIDENT and p.accel_noise > 0.0:
                        scale = math.sqrt(dt) if p.noise_scaling == "sqrt-dt" else 1.0
                        acc += (scale * p.accel_noise
                                * normal_py(self.seed, STREAM_ACCEL, veh.vid, step))
                    x_new, v_new = ballistic(x, v, acc, dt)
                    if leader_new is not None and x_new > leader_new[0] - p.length:
                        x_new = leader_new[0] - p.length
                        v_new = min(v_new, leader_new[1])
                        self.acc[GUARD] += 1.0
                    elif leader_new is None and x_new > end:
                        x_new, v_new = end, 0.0
                        self.acc[GUARD] += 1.0
                if veh.cls != INCIDENT:
                    self.count(veh.cls, SPEED_SUM, v_new)
                    self.count(veh.cls, VEH_STEPS)
                    if v_new < SLOW_SPEED:
                        self.count(veh.cls, SLOW_TIME, dt)
                    self.wait_at_end(veh, lane_index, end, x_new, v_new)
                if self.det is not None and not self.draining:
                    self.detect_passages(lane_index, x, x_new, step * dt)
                ahead_old = (x, v)
                ahead_new = (x_new, v_new)
                veh.x, veh.v, veh.accel = x_new, v_new, acc

    def wait_at_end(self, veh: Vehicle, lane: int, end: float, x_new: float,
                    v_new: float) -> None:
        """A vehicle of ``lane`` whose stretch ends at end [m] (+inf: the road end; x_new
        stays in that stretch) waits there when its front x_new [m] is within
        s0 + END_ZONE of the end at v_new < SLOW_SPEED [m/s]: END_WAIT_TIME += dt, and the
        first time per vehicle and cause ONRAMP_STOPS (an acceleration lane) or
        CLOSURE_STOPS (a closure, a lane drop) += 1."""
        if end == math.inf or x_new < end - (self.spec.idm.s0 + END_ZONE) \
                or v_new >= SLOW_SPEED:
            return
        self.count(veh.cls, END_WAIT_TIME, self.dt)
        cause = ONRAMP_END if lane < self.geo.aux else CLOSURE_START
        if cause not in veh.waited:
            veh.waited.add(cause)
            self.count(veh.cls, ONRAMP_STOPS if cause == ONRAMP_END else CLOSURE_STOPS)

    def detect_passages(self, lane_index: int, x: float, x_new: float, t: float) -> None:
        """Count a move from x to x_new [m] in the step from t [s] at every detector it
        passes (x < position <= x_new): in the interval of the crossing time (linear in
        the step), with the step's mean speed (x_new - x) / dt; and the time the body
        (front - length to front) covers each detector, in the interval of t."""
        dt, det, length = self.dt, self.det, self.spec.idm.length
        k_step = min(int(t / self.detectors.interval), det.shape[0] - 1)
        for d, pos in enumerate(self.detectors.positions):
            det[k_step, d, lane_index, DET_OCCUPIED] += covered_time(x, x_new, pos, length, dt)
            if x < pos <= x_new:
                speed = (x_new - x) / dt
                t_cross = t + dt * (pos - x) / (x_new - x)
                k = min(int(t_cross / self.detectors.interval), det.shape[0] - 1)
                det[k, d, lane_index, DET_COUNT] += 1.0
                det[k, d, lane_index, DET_SPEED_SUM] += speed
                det[k, d, lane_index, DET_INV_SPEED_SUM] += 1.0 / speed

    # 4 ---------------------------------------------------------------------------------
    def exits(self, t_new: float) -> None:
        """Road end, off-ramp exits (routed, in the lane q_k of its off-ramp, x >= r_k)
        and failures (routed, not in q_k, x >= r_k - fail_offset); the road end first; an
        exit completes a trip, its distance counted from the entrance."""
        road = self.spec.road
        for lane_index, lane in enumerate(self.lanes):
            kept = []
            for veh in lane:
                if veh.x >= road.length:
                    if veh.cls == INCIDENT:
                        if veh.vid == 0:  # stop_when_incident_exits looks at id 0 only
                            self.incident_exited = True
                    else:
                        self.count(veh.cls, EXITED_END)
                        self.count(veh.cls, DISTANCE, veh.x - veh.entrance_pos)
                        self.trip(veh, t_new, road.length)
                    continue
                if veh.route == RAMP:
                    if lane_index == veh.ramp_lane and veh.x >= veh.ramp_pos:
                        self.count(veh.cls, EXITED_RAMP)
                        self.count(veh.cls, DISTANCE, veh.x - veh.entrance_pos)
                        self.trip(veh, t_new, veh.ramp_pos)
                        continue
                    if (lane_index != veh.ramp_lane
                            and veh.x >= veh.ramp_pos - road.fail_offset):
                        veh.route = FAILED
                        self.count(veh.cls, FAILURES)
                kept.append(veh)
            self.lanes[lane_index] = kept

    def trip(self, veh: Vehicle, t_exit: float, exit_pos: float) -> None:
        """A trip to exit_pos [m] completed at t_exit [s]: its travel time, and its delay
        against the free-flow time (exit_pos - entrance position) / (its v0) (only trips
        done by the end)."""
        if self.draining:
            return
        travel = t_exit - veh.entered
        self.count(veh.cls, TRIPS)
        self.count(veh.cls, TT_SUM, travel)
        self.count(veh.cls, DELAY_SUM, travel - (exit_pos - veh.entrance_pos) / veh.v0)
        self.trips.append((veh.cls, travel))

    # 5 ---------------------------------------------------------------------------------
    def insert(self, t_new: float) -> None:
        """Release the arrivals due by t_new into their entrances' queues, then let the
        head of each queue (entrances in index order) enter when an insertion speed
        exists: at the entrance (lane l, pos), behind the nearest vehicle of l at x >= pos
        if it is in the stretch holding pos, else behind that stretch's lane-end obstacle
        (when it ends before the road end); it joins l after every vehicle at x >= pos."""
        if self.draining:
            return
        arr, geo = self.arrivals, self.geo
        while self.released < len(arr) and arr.times[self.released] <= t_new + ARRIVAL_EPS:
            i = self.released
            self.queues[int(arr.lanes[i])].append(self.arrival(i))
            self.released += 1
        p = self.spec.idm
        n_main = len(geo.entrances) - len(geo.onramps)
        for entrance, queue in enumerate(self.queues):
            if not queue:
                continue
            lane_index, pos = geo.entrances[entrance]
            lane = self.lanes[lane_index]
            k = sum(1 for veh in lane if veh.x >= pos)  # the vehicles at or ahead of pos
            end = self.lanes.end_of(geo.stretch(lane_index, pos))
            leader = lane[k - 1] if k > 0 and lane[k - 1].x <= end else None
            speed = insertion_speed(self.lanes.effective(leader, end), pos, p, queue[0].v0)
            if speed is None:
                continue
            veh = queue.pop(0)
            veh.x, veh.v, veh.accel = pos, speed, 0.0
            veh.next_change = t_new + self.spec.lc.insert_hold
            veh.entered = t_new
            lane.insert(k, veh)
            self.count(veh.cls, ENTERED)
            if veh.route == RAMP:
                self.count(veh.cls, ROUTED)
            if entrance >= n_main:
                self.count(veh.cls, ONRAMP_ENTERED)
            if speed < veh.v0:
                self.acc[REDUCED_INSERT] += 1.0

    def arrival(self, i: int) -> Vehicle:
        """The vehicle of arrival i, waiting at its entrance: on the paper's road a routed
        vehicle's off-ramp is road.ramp_pos from lane 0, on any other the off-ramp
        Arrivals.ramps picks among Geometry.offramps."""
        arr, geo = self.arrivals, self.geo
        lane, pos = geo.entrances[int(arr.lanes[i])]
        veh = Vehicle(i + 1, int(arr.classes[i]), int(arr.routes[i]), lane,
                      v0=float(arr.desired_speeds[i]), entrance_pos=pos)
        if veh.route == RAMP:
            if geo.plain:
                veh.ramp_pos, veh.ramp_lane = self.spec.road.ramp_pos, TARGET_LANE
            else:
                veh.ramp_pos, veh.ramp_lane, _ = geo.offramps[int(arr.ramps[i])]
        return veh

    # 6 ---------------------------------------------------------------------------------
    def routed_on_road(self) -> int:
        """Routed vehicles on the road (entered, neither left by the ramp nor failed)."""
        return sum(1 for lane in self.lanes for veh in lane if veh.route == RAMP)

    def record(self, t_new: float) -> None:
        """FCD rows at t_new: lane by lane, front to back."""
        for lane_index, lane in enumerate(self.lanes):
            for veh in lane:
                self.fcd.append((t_new, veh.vid, lane_index, veh.x, veh.v, veh.accel,
                                 veh.cls, veh.route))

    def run(self) -> Recording:
        """Step to the horizon (or until the slow incident vehicle of id 0 leaves)."""
        t_end = t_last = self.n_steps * self.dt
        for step in range(-1, self.n_steps + self.spec.sim.drain_steps):  # -1: t = 0
            t = step * self.dt
            t_new = (step + 1) * self.dt
            self.step = step
            if step >= 0:
                self.update_incidents(t)
                self.update_broadcast(step)
                self.apply(self.decide(t), t)
                self.move(step)
                self.exits(t_new)
            self.insert(t_new)
            if (step + 1) % self.record_every == 0:
                self.record(t_new)
            t_last = t_new
            if not self.draining and (step + 1 >= self.n_steps or (
                    self.incident_exited and self.spec.sim.stop_when_incident_exits)):
                t_end = t_new
                for lane in self.lanes:  # the distance driven so far by those on the road
                    for veh in lane:
                        if veh.cls != INCIDENT:
                            self.count(veh.cls, DISTANCE, veh.x - veh.entrance_pos)
                if not self.spec.sim.drain:
                    break
                self.draining, self.acc = True, self.drain_metrics
            if self.draining and self.routed_on_road() == 0:
                break
        m = self.metrics
        if self.draining:  # only the routed vehicles' outcomes after the end count
            for c in (HUMAN, CAV):
                for column in (EXITED_RAMP, FAILURES):
                    m[c * N_PER_CLASS + column] += self.drain_metrics[c * N_PER_CLASS + column]
            m[T_DRAIN] = t_last - t_end
            m[DRAIN_VEH_STEPS] = sum(self.drain_metrics[c * N_PER_CLASS + VEH_STEPS]
                                     for c in (HUMAN, CAV))
        m[T_END] = t_end
        m[RELEASED] = self.released
        m[WAITING] = sum(len(q) for q in self.queues)
        m[INCIDENT_EXIT] = 1.0 if self.incident_exited else 0.0
        for cls, columns in ((HUMAN, (HUMAN * N_PER_CLASS + TT_P50, HUMAN * N_PER_CLASS + TT_P90)),
                             (CAV, (CAV * N_PER_CLASS + TT_P50, CAV * N_PER_CLASS + TT_P90)),
                             (None, (TT_P50_ALL, TT_P90_ALL))):
            times = [tt for c, tt in self.trips if cls is None or c == cls]
            for q, column in zip(TRIP_QUANTILES, columns):
                m[column] = np.percentile(times, 100.0 * q) if times else 0.0
        return Recording(_table(self.fcd, FCD_COLUMNS, ("time", "pos", "speed", "accel")),
                         _table(self.log, LC_COLUMNS, ("time", "pos")), m, self.arrivals,
                         self.detectors, self.det)


def _table(rows: list[tuple], names: tuple, float_cols: tuple) -> dict:
    """Columns (numpy arrays; float64 for float_cols, int64 otherwise) of a row list."""
    cols = list(zip(*rows)) if rows else [() for _ in names]
    return {name: np.asarray(col, np.float64 if name in float_cols else np.int64)
            for name, col in zip(names, cols)}


def run_reference(spec: RunSpec, seed: int, record_every: int = 4,
                  detectors=None) -> Recording:
    """Simulate one run with the reference stepper; same output as
    ``neolane.engine.simulate_recorded(spec, seed, record_every, detectors)``
    (detectors: a neolane.detectors.Detectors or None)."""
    if record_every < 1:
        raise ValueError("record_every: must be an integer >= 1")
    return _Run(spec, seed, record_every, detectors).run()


__all__ = ["run_reference", "Vehicle", "Broadcast", "idm"]
