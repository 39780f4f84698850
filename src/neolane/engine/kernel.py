"""The compiled step loop: one call simulates a whole run.

Per run, vehicles live in flat arrays indexed by vehicle id (0 is the incident vehicle,
arrival i has id i + 1, further incident vehicles follow the arrivals: engine.incidents).
Each lane keeps ``order[lane, 1:cnt[lane] + 1]``, its vehicle ids sorted by decreasing
position, between two sentinels; the order is kept incrementally (vehicles never pass each
other within a lane; lane changes and insertions insert at the sorted place), so every
neighbour query is a pointer walk or a binary search, never O(N^2). Helpers called per
vehicle take scalars and tuples, or are small enough for LLVM to inline
(neolane.accounting's, which write the metric columns): passing arrays to a function that
stays a call costs atomic reference counting in every call.

One step of length dt is a sequence of named phases, the methods of the reference stepper
(neolane.reference._Run) one to one, so the two can be read side by side (the rules are in
docs/model.md):

=================  ==========================================  ======================
phase              what                                        reference
=================  ==========================================  ======================
incidents          incidents removed at their end, appearing   _Run.incidents
                   at their start (engine.incidents; only
                   with an incident table)
update_broadcast   every ``detection.period`` s, when a class  _Run.update_broadcast
                   reads it (controller.broadcast)
decide, apply      lane-change decisions on the state at t,    _Run.decide, _Run.apply
                   then their application front to back, each
                   re-checked (controller.phase)
move               IDM + noise, ballistic update, overlap      _Run.move
                   guard, front to back in each lane
exits              road end, off-ramp exits and failures       _Run.exits
insert             arrivals due enter at their entrances       _Run.insert
record             FCD rows, when asked                        _Run.record
=================  ==========================================  ======================

The controller's phases are functions; the engine's own (move, exits, insert, record) are
blocks of ``run_steps`` headed by their names, with move and exits in one pass over the
lanes: moving them into functions called once per step costs 4-6% of the throughput (the
array arguments' reference counting; measured A/B, docs/performance.md).

A corridor road (docs/model.md, "Corridor roads") reaches the kernel as ``geo``, the
array of settings.geometry.Geometry.compiled() read through controller.lanes; a plain
road (the paper's) as None, which numba compiles without any of the corridor rules (every
one sits behind ``geo is not None``, pruned as ``det``'s are). There the move sees the
lane-end obstacle and the guard keeps x' <= end, waiting at lane ends is counted after the
move (accounting.end_wait), each routed vehicle leaves or fails at its own off-ramp, trips
and distances start at the vehicle's entrance, and vehicles enter at each entrance's
position, one queue per entrance (on a plain road the entrance is the lane).

The run is resumable: its state is a ``State`` of arrays (new_state, init_state),
``run_steps`` advances it by any number of steps, ``finish_run`` writes the run-level
accumulators. ``simulate_run`` calls run_steps once for all the steps; neolane.gym calls it
a step at a time, with the lane-change phase's per-vehicle override (controller.phase).
"""

import math
from collections import namedtuple

import numpy as np
from numba import njit

from neolane.accounting import (
    add_distance, add_failure, add_trip, end_wait, entered, fails, insert_head, lane_change,
    release, run_columns, trip_quantiles, vehicle_step,
)
from neolane.codes import FAILED, INCIDENT, INCIDENT_KINDS, RAMP
from neolane.controller import lanes, reception
from neolane.controller.broadcast import BC_SPEEDS, update_broadcast
from neolane.controller.idm import idm_accel
from neolane.controller.phase import ANY_PATH, TARGET_LANE, lane_change_on
from neolane.engine import incidents
from neolane.layout import (
    CAV, DET_COUNT, DET_INV_SPEED_SUM, DET_OCCUPIED, DET_SPEED_SUM, DRAIN_VEH_STEPS, END_ZONE,
    EXITED_END, EXITED_RAMP, FAILURES, GUARD, HUMAN, N_PER_CLASS, ROUTED, SLOW_SPEED, T_DRAIN,
    VEH_STEPS,
)
from neolane.settings.geometry import ONRAMP_END
from neolane.rng import STREAM_ACCEL, normal_at, stream_key

INF = math.inf
INCIDENT_NONE = INCIDENT_KINDS.index("none")
INCIDENT_STOPPED = INCIDENT_KINDS.index("stopped")


State = namedtuple("State", (
    "x", "v", "v0", "acc", "lane", "cls", "route", "next_lc", "last_from", "last_lc", "advice",
    "wish", "want", "order", "cnt", "queue", "q_head", "q_tail", "cands", "controlled",
    "lc_id", "lc_from", "lc_reason", "bc", "noise_key", "at_end", "t_in", "trip_tt",
    "trip_cls", "det_next", "det_watch", "ctr", "clock", "ramp", "x_in", "waited", "inc_on",
    "ring", "ring_k", "held", "held_at", "ge_bad"))
"""The state of one run between steps (arrays only, so a batch stacks them): vehicles by id
(cap ids: the arrivals and the incident vehicles, at least one; then the front and back
sentinels), the lanes' order lists, the desired speeds v0 [m/s] (the arrivals'; the incident
vehicle and the sentinels idm.v0), the insertion queues, the broadcast, scratch arrays of
the lane-change phase, the accumulators at the end (a drain's snapshot), the insertion times
and completed trips, each vehicle's next detector (det_next, an index in det_x) and the
front position [m] from which it needs the detectors (det_watch: its next detector, -inf
while its body covers one), ``ctr`` (CTR_* counters) and ``clock`` (CLOCK_* times [s]); on a
corridor road each vehicle's off-ramp (ramp: an index of the geometry's off-ramps), its
entrance position x_in [m] and the causes of lane ends it has waited at (waited: one bit
each, accounting.end_wait). The insertion queues are per entrance. With an incident table
(engine.incidents) each incident's status (inc_on); on the reception path (v2x,
controller.reception) the ring of updates (ring, the steps they were computed at ring_k),
each vehicle's held rows (held, held_at: the step each was computed at, -1: none) and its
Gilbert-Elliott state (ge_bad); without them these have one unused entry each."""
CTR_STEP, CTR_RELEASED, CTR_INCIDENT_EXITED, CTR_DRAINING, CTR_DONE, CTR_N_TRIPS = range(6)
CLOCK_T_END, CLOCK_T_LAST = range(2)


@njit(cache=True)
def step_index(s):
    """The step that run_steps runs next on the run in State s (-1: the insertion at
    t = 0)."""
    return s.ctr[CTR_STEP]


@njit(cache=True)
def has_ended(s):
    """Whether the run in State s has ended."""
    return s.ctr[CTR_DONE] != 0


def batch_steps(b) -> np.ndarray:
    """step_index of every run of a batch (batch_of)."""
    return b.ctr[:, CTR_STEP].copy()


def batch_of(template, n: int) -> State:
    """A State of n runs (each field stacked on a leading axis, zeroed) shaped like the
    State ``template`` (from new_state); state_at(batch, r) is run r's view of it."""
    return State(*[np.zeros((n,) + a.shape, a.dtype) for a in template])


@njit(cache=True)
def state_at(b, r):
    """The State of run r of a batch made by batch_of (views, every field)."""
    return State(b.x[r], b.v[r], b.v0[r], b.acc[r], b.lane[r], b.cls[r], b.route[r], b.next_lc[r],
                 b.last_from[r], b.last_lc[r], b.advice[r], b.wish[r], b.want[r], b.order[r],
                 b.cnt[r], b.queue[r], b.q_head[r], b.q_tail[r], b.cands[r], b.controlled[r],
                 b.lc_id[r], b.lc_from[r], b.lc_reason[r], b.bc[r], b.noise_key[r],
                 b.at_end[r], b.t_in[r], b.trip_tt[r], b.trip_cls[r], b.det_next[r],
                 b.det_watch[r], b.ctr[r], b.clock[r], b.ramp[r], b.x_in[r], b.waited[r],
                 b.inc_on[r], b.ring[r], b.ring_k[r], b.held[r], b.held_at[r], b.ge_bad[r])


@njit(cache=True, nogil=True)
def simulate_run(p, weights, arr_t, arr_lane, arr_cls, arr_route, arr_v0, arr_ramp, seed, out,
                 rec_every, rec, rec_n, lcl, lcl_n, det_x, det_interval, det, geo, path=ANY_PATH,
                 incs=None, v2x=None):
    """Simulate one run; accumulate its metrics into ``out`` (layout.py columns).

    p: the run record (controller.record); weights: the per-class matrix
    (controller.record.WEIGHT_COLUMNS); arr_*: the arrival schedule (time [s], entrance,
    class, route, desired speed [m/s], off-ramp) sorted by time; seed: the noise seed. rec_every > 0 records
    the FCD rows (layout.FCD_COLUMNS) every rec_every steps into rec[rec_n[0]:] and the
    lane-change log (layout.LC_COLUMNS) into lcl[lcl_n[0]:]. With a drain (p.drain_steps >
    0) the run goes on after its end until no routed vehicle is left; the accumulators are
    those at the end, except the routed vehicles' ramp exits and failures.

    Trips (TRIPS, TT_SUM, DELAY_SUM, TT_P50, TT_P90) are those completed by the end: travel
    time = exit step's end - insertion step's end [s], delay = travel time - free-flow time
    ((road length - entrance position) / v0 at the road end, (ramp position - entrance
    position) / v0 at an off-ramp; v0 the vehicle's own).
    Virtual loop detectors at det_x (sorted positions [m] followed by +inf; every lane)
    accumulate into det[k, d, lane, :] (layout.DET_*) each vehicle (the incident vehicle
    included) whose front bumper passes det_x[d] (x < det_x[d] <= x') in a step before the
    end, k the det_interval [s] it passes in (the crossing time interpolated linearly in the
    step), its speed the step's mean (x' - x) / dt, and the time its body covers det_x[d]
    (front in [det_x[d], det_x[d] + length), the motion linear in the step) into the
    interval of the step's start. det_x and det None: no detectors (a specialisation
    compiled without the detector code: numba prunes ``if det is not None`` branches).
    path: the lane-change phase's compilation (controller.phase.Path; the run's own,
    phase.run_path: only it is compiled). geo: the corridor road's geometry
    (controller.lanes), None on a plain road. incs: the incident table
    (engine.incidents; None: the run record's incident, the paper's); v2x: the reception
    path (controller.reception; None: the shared broadcast).

    Lane ``ln`` holds its vehicles in order[ln, 1:cnt[ln] + 1]; order[ln, 0] is the front
    sentinel (id FRONT, x = +inf) and order[ln, cnt[ln] + 1] the back sentinel (id BACK,
    x = -inf, v = 0), so every neighbour is a plain array read: a missing leader is at
    +inf, a missing follower at -inf, the encoding the MOBIL terms expect.
    """
    n_inc = 1
    if incs is not None:
        n_inc = incs.shape[0]
    s = new_state(p, arr_t.shape[0] + n_inc, out.shape[0], geo, incs, v2x)
    init_state(p, arr_cls, arr_route, arr_v0, arr_ramp, seed, det_x, s, incs)
    run_steps(p, weights, arr_t, arr_lane, seed, out, rec_every, rec, rec_n, lcl, lcl_n,
              det_x, det_interval, det, s, p.n_steps + p.drain_steps + 1, np.zeros(0, np.int64),
              lanes.borrowed(geo), path, incs, v2x)
    finish_run(p, s, out)


@njit(cache=True)
def new_state(p, cap, n_metrics, geo, incs=None, v2x=None):
    """An uninitialised State for cap ids (init_state fills it: the arrivals and the
    incident vehicles, one id at least) on the road of geo (controller.lanes; None:
    plain), with the incident table incs and the reception path v2x (None: none)."""
    nl = lanes.n_lanes(p, geo)
    ne = lanes.n_entrances(p, geo)
    m = 1  # without incs and v2x their fields have one entry each (unused)
    if incs is not None:
        m = incs.shape[0]
    n_ring, n_blk, cap_rx = 1, 1, 1
    if v2x is not None:
        n_ring, n_blk, cap_rx = reception.ring_size(p), v2x[reception.V2X_BLK].shape[0], cap
    return State(np.empty(cap + 2), np.empty(cap + 2), np.empty(cap + 2), np.empty(cap),
                 np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64),
                 np.empty(cap), np.empty(cap, np.int64), np.empty(cap), np.empty(cap),
                 np.empty((cap, 3)), np.empty(cap, np.int64), np.empty((nl, cap + 2), np.int64),
                 np.empty(nl, np.int64), np.empty((ne, cap), np.int64), np.empty(ne, np.int64),
                 np.empty(ne, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64),
                 np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64),
                 np.empty(BC_SPEEDS + nl), np.empty(cap, np.uint64), np.empty(n_metrics),
                 np.empty(cap), np.empty(cap), np.empty(cap, np.int64), np.empty(cap, np.int64),
                 np.empty(cap), np.empty(6, np.int64), np.empty(2), np.empty(cap, np.int64),
                 np.empty(cap), np.empty(cap, np.int64), np.empty(m, np.int64),
                 np.empty((n_ring, n_blk, BC_SPEEDS + nl)), np.empty(n_ring, np.int64),
                 np.empty((cap_rx, n_blk, BC_SPEEDS + nl)), np.empty((cap_rx, n_blk), np.int64),
                 np.empty(cap_rx, np.int64))


@njit(cache=True)
def init_state(p, arr_cls, arr_route, arr_v0, arr_ramp, seed, det_x, s, incs=None):
    """Reset the State s to t = 0 before the first insertion (step -1): empty lanes but
    the incident vehicle (id 0; with an incident table incs, engine.incidents, those with
    start 0), arrivals i with class arr_cls[i], route arr_route[i], desired speed
    arr_v0[i] [m/s] and off-ramp arr_ramp[i] (None: a plain road's, all 0) as ids i + 1,
    the per-vehicle noise streams of ``seed``, the detectors det_x (simulate_run) ahead of
    every vehicle, no vehicle holding a broadcast row."""
    cap = s.x.shape[0] - 2
    front = cap
    back = cap + 1
    s.x[:] = 0.0
    s.v[:] = 0.0
    s.v0[:] = p.idm_v0
    s.x[front] = INF
    s.x[back] = -INF
    s.acc[:] = 0.0
    s.lane[:] = 0
    s.cls[:] = 0
    s.route[:] = 0
    s.next_lc[:] = 0.0
    s.last_from[:] = -1  # the lane left with the last change
    s.last_lc[:] = 0.0  # the time of the last change [s]
    s.advice[:] = INF  # acceleration caps from the lane-change phase [m/s2]
    s.wish[:] = 0.0  # wanted direction, since when [s], accumulated gain [s] (wish_hold)
    s.want[:] = 0
    s.order[:, 0] = front
    s.order[:, 1] = back
    s.cnt[:] = 0
    s.q_head[:] = 0
    s.q_tail[:] = 0
    s.controlled[:] = 1
    s.bc[:] = 0.0
    for i in range(cap):  # per-vehicle noise stream (rng.py)
        s.noise_key[i] = stream_key(seed, STREAM_ACCEL, i)
    s.at_end[:] = 0.0  # the accumulators at the end, kept through a drain
    s.t_in[:] = 0.0  # insertion time [s]
    s.ramp[:] = 0  # the off-ramp of a routed vehicle
    s.x_in[:] = 0.0  # the entrance position [m]
    s.waited[:] = 0  # the lane-end causes waited at (accounting.end_wait)
    s.det_next[:] = 0  # the index in det_x of each vehicle's next detector
    s.det_watch[:] = INF  # no detectors: never needed
    if det_x is not None:
        s.det_watch[:] = det_x[0]
    for i in range(arr_cls.shape[0]):
        s.cls[i + 1] = arr_cls[i]
        s.route[i + 1] = arr_route[i]
        s.v0[i + 1] = arr_v0[i]
        if arr_ramp is not None:
            s.ramp[i + 1] = arr_ramp[i]
    reception.clear(s.ring_k, s.held_at, s.ge_bad)
    if incs is not None:
        incidents.place_initial(incs, s.inc_on, s.cls, s.order, s.cnt, s.x, s.v, s.acc, s.lane,
                                det_x, s.det_next, s.det_watch)
    elif p.incident_kind != INCIDENT_NONE:
        s.cls[0] = INCIDENT
        s.lane[0] = p.incident_lane
        s.x[0] = p.incident_pos
        s.v[0] = 0.0 if p.incident_kind == INCIDENT_STOPPED else p.incident_speed
        s.order[p.incident_lane, 1] = 0
        s.order[p.incident_lane, 2] = back
        s.cnt[p.incident_lane] = 1
        if det_x is not None:
            while det_x[s.det_next[0]] <= s.x[0]:
                s.det_next[0] += 1
            s.det_watch[0] = -INF  # its body may cover a detector
    s.ctr[:] = 0
    s.ctr[CTR_STEP] = -1
    s.clock[CLOCK_T_END] = p.n_steps * p.sim_dt
    s.clock[CLOCK_T_LAST] = s.clock[CLOCK_T_END]


@njit(cache=True)
def run_steps(p, weights, arr_t, arr_lane, seed, out, rec_every, rec, rec_n, lcl, lcl_n, det_x,
              det_interval, det, s, n_run, override, geo, path=ANY_PATH, incs=None, v2x=None):
    """Advance the run in State s by up to n_run steps (fewer when it ends); returns True
    once the run has ended. Arguments as in simulate_run; override: the lane-change
    phase's per-vehicle override (controller.phase; length 0: none), path its compilation
    (controller.phase.lane_change_on). With incs, the incident phase
    (engine.incidents.incident_phase) opens each step; with v2x, the broadcast rows and
    their delivery (controller.reception) replace the shared broadcast."""
    if s.ctr[CTR_DONE] != 0:
        return True
    x, v, v0s, acc, lane, cls, route = s.x, s.v, s.v0, s.acc, s.lane, s.cls, s.route
    next_lc, last_from, last_lc, advice, wish, want = (s.next_lc, s.last_from, s.last_lc,
                                                       s.advice, s.wish, s.want)
    order, cnt, queue, q_head, q_tail, cands = s.order, s.cnt, s.queue, s.q_head, s.q_tail, s.cands
    controlled, lc_id, lc_from, lc_reason, bc = (s.controlled, s.lc_id, s.lc_from, s.lc_reason,
                                                 s.bc)
    noise_key, at_end, ctr = s.noise_key, s.at_end, s.ctr
    t_in, trip_tt, trip_cls = s.t_in, s.trip_tt, s.trip_cls
    det_next, det_watch = s.det_next, s.det_watch
    ramp, x_in, waited = s.ramp, s.x_in, s.waited
    nl = lanes.n_lanes(p, geo)
    back = x.shape[0] - 1
    cap = back - 1
    L = p.idm_length
    dt = p.sim_dt
    # parameters read in the step loop, as loop-invariant locals
    T, a, b, delta, s0 = p.idm_T, p.idm_a, p.idm_b, p.idm_delta, p.idm_s0
    stopped_incident = p.incident_kind == INCIDENT_STOPPED
    v0_incident = p.incident_speed
    road_end = p.road_length
    ramp_pos = p.road_ramp_pos
    fail_pos = p.road_ramp_pos - p.road_fail_offset
    fail_offset = p.road_fail_offset
    wait_zone = s0 + END_ZONE  # waiting at a lane end: the front this close to it [m]
    # the noise is sqrt(dt) * sigma * N(0, 1), or sigma * N(0, 1) (idm.noise_scaling)
    noise_scale = (math.sqrt(dt) if p.idm_noise_scaling == 0 else 1.0) * p.idm_accel_noise
    merging = p.lc_merge_distance > 0.0  # only then is any advice given
    released = ctr[CTR_RELEASED]
    n_trips = ctr[CTR_N_TRIPS]
    incident_exited = ctr[CTR_INCIDENT_EXITED] != 0
    draining = ctr[CTR_DRAINING] != 0
    t_end = s.clock[CLOCK_T_END]
    t_last = s.clock[CLOCK_T_LAST]
    total = p.n_steps + p.drain_steps
    rx = reception.reading(p, v2x, s.held, s.held_at)  # what the lane changes read (None)
    stop = min(ctr[CTR_STEP] + n_run, total)
    done = stop == total

    for step in range(ctr[CTR_STEP], stop):  # step -1: the insertion at t = 0
        t = step * dt  # time at the start of this step
        t_new = (step + 1) * dt
        if step >= 0:
            if incs is not None:  # incidents removed at their end, appearing at their start
                incidents.incident_phase(incs, s.inc_on, order, cnt, x, v, acc, lane, t, L,
                                         det_x, det_next, det_watch)
            # update_broadcast (invalid once the incident vehicle has left the road); on
            # the reception path the rows of every blockage and their delivery
            if p.use_bc:
                if v2x is None:
                    update_broadcast(p, order, cnt, x, v, step, seed, bc, geo)
                else:
                    reception.reception_step(p, v2x, s.ring, s.ring_k, s.held, s.held_at,
                                             s.ge_bad, order, cnt, x, v, cls, step, seed)
            # decide, apply; then the applied changes' cooldowns, counts and log rows
            n_lc = lane_change_on(path, p, weights, order, cnt, x, v, v0s, lane, cls, route,
                                  next_lc, controlled, t, bc, want, cands, lc_id, lc_from,
                                  lc_reason, advice, wish, override,
                                  lanes.ramps(geo, ramp), geo, rx)
            for c in range(n_lc):
                i = lc_id[c]
                next_lc[i] = t + p.lc_cooldown
                lane_change(out, cls[i], i, t, x[i], lane[i], lc_from[c], last_from, last_lc)
                if rec_every > 0:
                    r = lcl_n[0]
                    lcl[r, 0] = t
                    lcl[r, 1] = i
                    lcl[r, 2] = lc_from[c]
                    lcl[r, 3] = lane[i]
                    lcl[r, 4] = x[i]
                    lcl[r, 5] = lc_reason[c]
                    lcl_n[0] = r + 1
            # move, front to back in each lane; exits on the new positions in the same
            # pass (compacting the lane list in place)
            for ln in range(nl):
                x_lead_old = INF
                v_lead_old = 0.0
                x_lead_new = INF
                v_lead_new = 0.0
                kept = 0
                for k in range(1, cnt[ln] + 1):
                    i = order[ln, k]
                    xi = x[i]
                    vi = v[i]
                    # the leader (its old and new state), or the lane-end obstacle
                    x_ahead, v_ahead = x_lead_old, v_lead_old
                    limit, v_limit = x_lead_new - L, v_lead_new
                    end = INF
                    if geo is not None:
                        end, cause = lanes.lane_end(geo, ln, xi)
                        if x_lead_old > end:
                            x_ahead, v_ahead = end + L, 0.0
                            limit, v_limit = end, 0.0
                    if cls[i] == INCIDENT and incidents.is_stopped(incs, i, cap,
                                                                   stopped_incident):
                        ai = 0.0
                        xn = xi
                        vn = 0.0
                    else:
                        v0i = (incidents.desired_speed(incs, i, cap, v0_incident)
                               if cls[i] == INCIDENT else v0s[i])
                        ai = idm_accel(x_ahead - L - xi, vi, v_ahead, v0i, T, a, b, delta, s0)
                        if cls[i] != INCIDENT:
                            if merging and advice[i] < INF:  # a cap from the lane changes
                                ai = min(ai, advice[i])
                                advice[i] = INF
                            if noise_scale > 0.0:
                                ai += noise_scale * normal_at(noise_key[i], step)
                        vn = vi + ai * dt
                        if vn < 0.0:
                            xn = xi - vi * vi / (2.0 * ai)
                            vn = 0.0
                        else:
                            xn = xi + 0.5 * (vi + vn) * dt
                        if xn > limit:
                            xn = limit
                            vn = min(vn, v_limit)
                            out[GUARD] += 1.0
                    if cls[i] != INCIDENT:
                        vehicle_step(out, cls[i], vn, dt)
                        if geo is not None:
                            if (end < INF and xn >= end - wait_zone and vn < SLOW_SPEED
                                    and not draining):
                                end_wait(out, cls[i], cause, waited, i, dt)
                    if det is not None:
                        if xn >= det_watch[i]:
                            if not draining and xn >= det_x[det_next[i]]:
                                vs = (xn - xi) / dt
                                while xn >= det_x[det_next[i]]:
                                    d = det_next[i]
                                    tc = t + dt * (det_x[d] - xi) / (xn - xi)  # crossing time
                                    iv = min(int(tc / det_interval), det.shape[0] - 1)
                                    det[iv, d, ln, DET_COUNT] += 1.0
                                    det[iv, d, ln, DET_SPEED_SUM] += vs
                                    det[iv, d, ln, DET_INV_SPEED_SUM] += 1.0 / vs
                                    det_next[i] = d + 1
                            d = det_next[i] - 1  # the detectors passed that the body may cover
                            while d >= 0 and det_x[d] + L > xi and not draining:
                                det[min(int(t / det_interval), det.shape[0] - 1), d, ln,
                                    DET_OCCUPIED] += occupied(xi, xn, det_x[d], L, dt)
                                d -= 1
                            d = det_next[i] - 1
                            det_watch[i] = -INF if d >= 0 and det_x[d] + L > xn else det_x[d + 1]
                    x_lead_old = xi
                    v_lead_old = vi
                    x_lead_new = xn
                    v_lead_new = vn
                    x[i] = xn
                    v[i] = vn
                    acc[i] = ai
                    # exits (distances and free-flow times from the entrance, x0)
                    x0 = 0.0
                    if geo is not None:
                        x0 = x_in[i]
                    if xn >= road_end:
                        if cls[i] == INCIDENT:
                            if i == 0:  # sim.stop_when_incident_exits: the first incident
                                incident_exited = True
                        else:
                            out[cls[i] * N_PER_CLASS + EXITED_END] += 1.0
                            add_distance(out, cls[i], xn - x0)
                            if not draining:
                                n_trips = add_trip(out, cls[i], t_new - t_in[i],
                                                   (road_end - x0) / v0s[i], trip_tt, trip_cls,
                                                   n_trips)
                        continue
                    if route[i] == RAMP:
                        r_pos, r_lane, r_fail = ramp_pos, TARGET_LANE, fail_pos
                        if geo is not None:  # its own off-ramp
                            r_pos = lanes.off_pos(geo, ramp[i])
                            r_lane = lanes.off_lane(geo, ramp[i])
                            r_fail = r_pos - fail_offset
                        if ln == r_lane and xn >= r_pos:
                            out[cls[i] * N_PER_CLASS + EXITED_RAMP] += 1.0
                            add_distance(out, cls[i], xn - x0)
                            if not draining:
                                n_trips = add_trip(out, cls[i], t_new - t_in[i],
                                                   (r_pos - x0) / v0s[i], trip_tt, trip_cls,
                                                   n_trips)
                            continue
                        if fails(route[i], ln, xn, r_fail, r_lane):
                            route[i] = FAILED
                            add_failure(out, cls[i])
                    kept += 1
                    order[ln, kept] = i
                cnt[ln] = kept
                order[ln, kept + 1] = back
        # insert at the entrances (a plain road's: each lane at x = 0), behind every
        # vehicle of the lane at or ahead of the entrance (no new arrivals while draining)
        if not draining:
            released = release(arr_t, arr_lane, released, t_new, queue, q_tail)
        for e in range(lanes.n_entrances(p, geo)):
            if draining:
                continue
            ln = e
            pos = 0.0
            onramp = False
            if geo is None:
                pt = cnt[ln] + 1
            else:  # e indexes the entrances, not the lanes
                ln, pos = lanes.entrance(geo, e)
                pt = lanes.first_behind(order, cnt, ln, x, pos)
            j = order[ln, pt - 1]  # the leader, or the front sentinel (free road: v0)
            x_ahead, v_ahead = x[j], v[j]
            if geo is not None:  # within the entrance's stretch, else its obstacle
                end, cause = lanes.lane_end(geo, ln, pos)
                onramp = cause == ONRAMP_END
                if x_ahead > end:
                    x_ahead, v_ahead = end + L, 0.0
            i, vins = insert_head(p, queue, q_head, q_tail, e, x_ahead - L - pos, v_ahead, v0s)
            if i < 0:
                continue
            x[i] = pos
            v[i] = vins
            acc[i] = 0.0
            lane[i] = ln
            for jj in range(cnt[ln] + 1, pt - 1, -1):  # the vehicles behind move back one
                order[ln, jj + 1] = order[ln, jj]
            order[ln, pt] = i
            cnt[ln] += 1
            next_lc[i] = t_new + p.lc_insert_hold
            t_in[i] = t_new
            if geo is not None:
                x_in[i] = pos
                if det is not None:  # the detectors upstream of the entrance are passed
                    while det_x[det_next[i]] <= pos:
                        det_next[i] += 1
                    det_watch[i] = -INF
            entered(out, cls[i], route[i], vins, v0s[i], onramp)
        # record
        if rec_every > 0 and (step + 1) % rec_every == 0:
            r = rec_n[0]
            for ln in range(nl):
                for k in range(1, cnt[ln] + 1):
                    i = order[ln, k]
                    rec[r, 0] = t_new
                    rec[r, 1] = i
                    rec[r, 2] = ln
                    rec[r, 3] = x[i]
                    rec[r, 4] = v[i]
                    rec[r, 5] = acc[i]
                    rec[r, 6] = cls[i]
                    rec[r, 7] = route[i]
                    r += 1
            rec_n[0] = r
        t_last = t_new
        if not draining and (step + 1 >= p.n_steps or (incident_exited
                                                       and p.sim_stop_when_incident_exits != 0)):
            t_end = t_new  # the end of the run; then, with drain_steps > 0, the drain
            for ln in range(nl):  # the distance driven so far by the vehicles on the road
                for k in range(1, cnt[ln] + 1):
                    i = order[ln, k]
                    if cls[i] != INCIDENT:
                        x0 = 0.0
                        if geo is not None:
                            x0 = x_in[i]
                        add_distance(out, cls[i], x[i] - x0)
            if p.drain_steps == 0:
                done = True
                break
            draining = True
            copy_into(at_end, out)
        if draining and routed_on_road(out) == 0:
            done = True
            break

    ctr[CTR_STEP] = stop
    ctr[CTR_RELEASED] = released
    ctr[CTR_N_TRIPS] = n_trips
    ctr[CTR_INCIDENT_EXITED] = 1 if incident_exited else 0
    ctr[CTR_DRAINING] = 1 if draining else 0
    ctr[CTR_DONE] = 1 if done else 0
    s.clock[CLOCK_T_END] = t_end
    s.clock[CLOCK_T_LAST] = t_last
    return done


@njit(cache=True)
def finish_run(p, s, out):
    """The run-level accumulators of an ended run in State s (once, after run_steps)."""
    t_end = s.clock[CLOCK_T_END]
    at_end = s.at_end
    if s.ctr[CTR_DRAINING] != 0:  # the routed vehicles' outcomes after the end count, only
        drain_steps = 0.0
        for c in (HUMAN, CAV):
            for col in (EXITED_RAMP, FAILURES):
                at_end[c * N_PER_CLASS + col] = out[c * N_PER_CLASS + col]
            drain_steps += out[c * N_PER_CLASS + VEH_STEPS] - at_end[c * N_PER_CLASS + VEH_STEPS]
        copy_into(out, at_end)
        out[T_DRAIN] = s.clock[CLOCK_T_LAST] - t_end
        out[DRAIN_VEH_STEPS] = drain_steps

    run_columns(out, t_end, s.ctr[CTR_RELEASED], s.ctr[CTR_INCIDENT_EXITED] != 0)
    n_trips = s.ctr[CTR_N_TRIPS]
    trip_quantiles(s.trip_tt[:n_trips], s.trip_cls[:n_trips], out)


@njit(cache=True)
def copy_into(dst, src):
    """dst[:] = src, element by element (a slice assignment compiles numba's shape-error
    message, 3-4 s of the first run's compile)."""
    for k in range(src.shape[0]):
        dst[k] = src[k]


@njit(cache=True)
def occupied(x, x_new, pos, length, dt):
    """Time [s] in a step of dt [s] from front position x to x_new [m] (linear) during which
    a body [front - length, front] covers pos [m], i.e. the front is in [pos, pos + length)."""
    if x_new <= x:
        return dt if pos <= x < pos + length else 0.0
    overlap = min(x_new, pos + length) - max(x, pos)
    return dt * overlap / (x_new - x) if overlap > 0.0 else 0.0


@njit(cache=True)
def routed_on_road(out):
    """Routed vehicles that entered and have neither left by the ramp nor failed."""
    n = 0.0
    for c in (HUMAN, CAV):
        k = c * N_PER_CLASS
        n += out[k + ROUTED] - out[k + EXITED_RAMP] - out[k + FAILURES]
    return int(n)
