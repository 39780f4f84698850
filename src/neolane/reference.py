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
1. broadcast update (every ``detection.period`` s, when some class reads it);
2. lane-change decisions of every eligible vehicle on the state at t, then their
   application front to back, each re-checked for safety on the lanes as changed;
3. IDM + noise, ballistic update front to back in each lane, overlap guard;
4. exits at the road end and the off-ramp (completed trips and their travel times),
   off-ramp failures;
5. insertion at x = 0 of the head of each lane's waiting queue;
6. metrics (the speed sum and the virtual loop detectors are taken in 3) and recording.

The public entry point is :func:`run_reference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from neolane.arrivals import schedule
from neolane.recording import Recording
from neolane.layout import (
    CAV, DELAY_SUM, DET_COUNT, DET_INV_SPEED_SUM, DET_OCCUPIED, DET_SPEED_SUM, DISTANCE,
    DRAIN_VEH_STEPS, EARLY_CHANGES,
    EARLY_DISTANCE, ENTERED, EXITED_END, EXITED_RAMP, FAILED, FAILURES, FCD_COLUMNS, GUARD,
    HUMAN, INCIDENT, INCIDENT_EXIT, LANE_CHANGES, LC_COLUMNS, MAIN, N_METRICS, N_PER_CLASS,
    RAMP, REASON_DOWNSTREAM, REASON_MANDATORY, REASON_SPEED, REDUCED_INSERT, RELEASED,
    REVERSAL_WINDOW, REVERSED, REVERSED_QUICK, ROUTED, SLOW_SPEED, SLOW_TIME, SPEED_SUM,
    T_DRAIN, T_END, TRIP_QUANTILES, TRIPS, TT_P50, TT_P50_ALL, TT_P90, TT_P90_ALL, TT_SUM,
    VEH_STEPS, WAITING,
)
from neolane.settings import IDMParams, RunSpec, Weights
from neolane.rng import STREAM_ACCEL, STREAM_DETECTION, normal_py

GAP_MIN = 0.01
"""IDM gaps below this [m] are evaluated at this value."""
INSERT_SPEED_STEP = 0.5
"""Resolution of the insertion-speed grid [m/s]."""
TARGET_LANE = 0
"""The off-ramp is reached from lane 0 (the rightmost lane)."""
LET_PASS_MARGIN = 1.0
"""A blocking follower at most this much slower than a merging routed vehicle, or faster,
is let pass [m/s]."""
ARRIVAL_EPS = 1e-9
"""Tolerance [s] when comparing an arrival time with the clock."""


@dataclass(eq=False)
class Vehicle:
    """One vehicle. x: front-bumper position [m]; v: speed [m/s]; accel: the acceleration
    applied in the last step, noise included [m/s2]; next_change: earliest time of its next
    lane change [s]; last_from, last_change: the lane left with its last change and when
    [s]; wish, wish_since, wish_gain: the direction wanted at the last decisions, since when
    [s] and its accumulated relative gain [s] (:func:`hold`); entered: its insertion time
    [s]; v0: its desired speed [m/s] (the incident vehicle's: idm.v0, its own speed is
    spec.incident.speed); cls: HUMAN / CAV / INCIDENT; route: MAIN / RAMP / FAILED.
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


def leader_follower(lane: list[Vehicle], x: float):
    """(leader, follower) of position x [m] in a lane (sorted front to back) that the ego
    is not in: the leader is the nearest vehicle with position > x, the follower the
    nearest with position <= x; None where there is none."""
    leader = None
    follower = None
    for veh in lane:
        if veh.x > x:
            leader = veh
        else:
            follower = veh
            break
    return leader, follower


def own_leader_follower(lane: list[Vehicle], ego: Vehicle):
    """(leader, follower) of ``ego`` in its own lane: the vehicles just ahead and behind."""
    k = next(i for i, veh in enumerate(lane) if veh is ego)
    leader = lane[k - 1] if k > 0 else None
    follower = lane[k + 1] if k + 1 < len(lane) else None
    return leader, follower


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
    """The incident broadcast: x_h, x_t [m], v_avg[lane] [m/s]; valid False: no broadcast."""

    valid: bool = False
    x_head: float = 0.0
    x_tail: float = 0.0
    v_avg: tuple = ()


def anneal(x: float, ramp_pos: float, distance: float) -> float:
    """Scale of lambda_s for routed vehicles: clip((ramp_pos - x) / distance, 0, 1) [-]
    (x, ramp_pos, distance [m]); a step at ramp_pos when distance is 0."""
    if distance <= 0.0:
        return 1.0 if x < ramp_pos else 0.0
    return min(1.0, max(0.0, (ramp_pos - x) / distance))


def mandatory_headway(x: float, lane: int, ramp_pos: float, x_safe: float) -> float:
    """h_{m,l} [m]: distance from x [m] to the stopped virtual vehicle of ``lane``,
    x_end - x - (|l - l_t| - 1) x_safe with x_end = ramp_pos; +inf in the target lane."""
    if lane == TARGET_LANE:
        return math.inf
    return ramp_pos - x - (abs(lane - TARGET_LANE) - 1) * x_safe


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


def detect(spec: RunSpec, lanes: list[list[Vehicle]], incident: Vehicle | None) -> Broadcast:
    """The true broadcast from the current state (incident on the road or not)."""
    det = spec.detection
    if incident is None or incident not in lanes[incident.lane]:
        return Broadcast(valid=False)
    queue_lane = lanes[incident.lane]
    k = queue_lane.index(incident)
    x_head = incident.x
    x_tail = x_head
    ahead = incident
    for veh in queue_lane[k + 1:]:
        if veh.v < det.queue_speed and ahead.x - spec.idm.length - veh.x < det.queue_gap:
            x_tail = veh.x
            ahead = veh
        else:
            break
    v_avg = []
    for lane in lanes:
        near = [veh.v for veh in lane if abs(veh.x - x_tail) <= det.window]
        total = 0.0
        for s in near:
            total += s
        v_avg.append(total / len(near) if near else spec.idm.v0)
    return Broadcast(True, x_head, x_tail, tuple(v_avg))


def with_noise(bc: Broadcast, spec: RunSpec, seed: int, update: int) -> Broadcast:
    """Broadcast update number ``update`` with detection noise: N(0, sigma_x) on x_h and
    x_t (quantities 0, 1), N(0, sigma_v) on v_avg[l] (quantity 2 + l) clipped at 0."""
    if not bc.valid:
        return bc
    sx, sv = spec.detection.sigma_x, spec.detection.sigma_v
    x_head, x_tail, v_avg = bc.x_head, bc.x_tail, list(bc.v_avg)
    if sx > 0.0:
        x_head += sx * normal_py(seed, STREAM_DETECTION, 0, update)
        x_tail += sx * normal_py(seed, STREAM_DETECTION, 1, update)
    if sv > 0.0:
        v_avg = [max(0.0, s + sv * normal_py(seed, STREAM_DETECTION, 2 + lane, update))
                 for lane, s in enumerate(v_avg)]
    return Broadcast(True, x_head, x_tail, tuple(v_avg))


# ---------------------------------------------------------------------------------------
# The generalised incentive
# ---------------------------------------------------------------------------------------

def weights_of(spec: RunSpec, veh: Vehicle) -> Weights:
    """The incentive weights of a vehicle's class."""
    return spec.cav if veh.cls == CAV else spec.human


def incentive(spec: RunSpec, ego: Vehicle, target: int, cur_leader, cur_follower,
              new_leader, new_follower, bc: Broadcast):
    """The weighted incentive [m/s2] of ``ego`` moving to lane ``target``, as
    (total, reason), or None when the change is unsafe.

    total = lambda_s' g_ego + lambda_p g_neighbors + lambda_m g_mandatory
    + lambda_d g_downstream; reason: which weighted term dominates.
    """
    p, lc = spec.idm, spec.lc
    if not change_is_safe(ego, new_leader, new_follower, p, b_safe_of(spec, ego),
                          lc.ego_check):
        return None
    w = weights_of(spec, ego)
    g_ego = ego_accel(ego, new_leader, p) - ego_accel(ego, cur_leader, p)
    nf = new_follower_accels(ego, new_leader, new_follower, p)
    g_new_follower = 0.0 if nf is None else nf[1] - nf[0]
    g_neighbors = g_new_follower + old_follower_gain(ego, cur_leader, cur_follower, p)
    lambda_s = w.lambda_s
    term_m = 0.0
    if ego.route == RAMP:
        ramp = spec.road.ramp_pos
        lambda_s = lambda_s * anneal(ego.x, ramp, lc.anneal_distance)
        h_old = mandatory_headway(ego.x, ego.lane, ramp, lc.x_safe)
        h_new = mandatory_headway(ego.x, target, ramp, lc.x_safe)
        behind_queue = ego.x < bc.x_tail or (ego.lane == TARGET_LANE and ego.x < bc.x_head)
        if w.realign and bc.valid and behind_queue and bc.x_head < ramp:
            inc_lane = spec.incident.lane
            side = inc_lane + 1 if inc_lane + 1 < spec.road.n_lanes else inc_lane - 1
            x_int = overtaking_point(ego.x, bc.x_head, bc.v_avg[inc_lane], bc.v_avg[side])
            h_old = realign(h_old, ramp, bc.x_tail, x_int, lc.x_safe)
            h_new = realign(h_new, ramp, bc.x_tail, x_int, lc.x_safe)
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
    if lambda_d > 0.0 and bc.valid and downstream_applies(w, ego.lane, target,
                                                           spec.incident.lane):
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


def b_safe_of(spec: RunSpec, veh: Vehicle) -> float:
    """The safe deceleration [m/s2] a vehicle's change may impose on its new follower:
    lc.b_safe, rising for a routed vehicle outside lane 0 (with merging on) linearly to
    lc.b_safe_urgent over the last merge_distance before its failure point."""
    lc, road = spec.lc, spec.road
    if veh.route != RAMP or lc.merge_distance <= 0.0 or veh.lane == TARGET_LANE:
        return lc.b_safe
    fail_pos = road.ramp_pos - road.fail_offset
    frac = min(1.0, max(0.0, 1.0 - (fail_pos - veh.x) / lc.merge_distance))
    return lc.b_safe + frac * (lc.b_safe_urgent - lc.b_safe)


def merging_advice(spec: RunSpec, lanes: list[list[Vehicle]], veh: Vehicle) -> float:
    """The acceleration cap [m/s2] of a routed vehicle whose change towards the ramp is
    blocked: brake at merge_decel to let a blocking follower in the lane towards the ramp
    pass when it drives alongside (less than a vehicle length behind) and is not slower
    than the ego by LET_PASS_MARGIN or more, unless followers yield (lc.yield_decel > 0);
    else follow that lane's leader (IDM, braking at most merge_decel)."""
    p, lc = spec.idm, spec.lc
    leader, follower = leader_follower(lanes[veh.lane - 1], veh.x)
    if follower is not None:
        gap_back = veh.x - p.length - follower.x
        blocks = (gap_back <= 0.0 or idm(gap_back, follower.v, veh.v, p, follower.v0)
                  < -b_safe_of(spec, veh))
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
    elapsed, and not a routed vehicle past ramp_pos - fail_offset (committed)."""
    if veh.cls == INCIDENT or t < veh.next_change - 1e-9:
        return False
    if veh.route == RAMP and veh.x >= spec.road.ramp_pos - spec.road.fail_offset:
        return False
    return True


def wanted_direction(spec: RunSpec, lanes: list[list[Vehicle]], veh: Vehicle,
                     bc: Broadcast) -> tuple[int, float]:
    """Wanted direction of ``veh`` on the state at t, -1 (right), +1 (left) or 0 (stay),
    and its incentive [m/s2]. A direction qualifies when safe with incentive > threshold;
    the larger incentive wins, an exact tie goes to the right (lower) lane."""
    cur_leader, cur_follower = own_leader_follower(lanes[veh.lane], veh)
    best_dir, best = 0, spec.lc.threshold
    for direction in (-1, +1):
        target = veh.lane + direction
        if not 0 <= target < spec.road.n_lanes:
            continue
        new_leader, new_follower = leader_follower(lanes[target], veh.x)
        result = incentive(spec, veh, target, cur_leader, cur_follower, new_leader,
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


def strategic_change(veh: Vehicle, direction: int, leader: Vehicle | None) -> bool:
    """A change LC2013 makes for its route or to avoid getting stuck (no accumulated gain
    needed): a routed vehicle's change to the right (towards the ramp), or any change away
    from a stopped incident vehicle less than 100 m ahead."""
    if veh.route == RAMP and direction < 0:
        return True
    return (leader is not None and leader.cls == INCIDENT and leader.v == 0.0
            and leader.x - veh.x < 100.0)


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

def insertion_speed(lane: list[Vehicle], p: IDMParams, v0: float) -> float | None:
    """Speed [m/s] at which a vehicle of desired speed v0 [m/s] enters a lane at x = 0: v0
    in an empty lane, else the largest of v0, v0 - 0.5, ..., 0 at which IDM behind the
    lane's last vehicle gives an acceleration >= -insert_decel (none: -b); None (wait)
    when the gap is below s0 or no speed qualifies."""
    limit = p.b if p.insert_decel is None else p.insert_decel
    if not lane:
        return v0
    last = lane[-1]
    gap = last.x - p.length
    if gap < p.s0:
        return None
    m = 0
    while True:
        speed = max(0.0, v0 - m * INSERT_SPEED_STEP)
        if idm(gap, speed, last.v, p, v0) >= -limit:
            return speed
        if speed == 0.0:
            return None
        m += 1


# ---------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------

class _Run:
    """The state of one reference run and its step phases."""

    def __init__(self, spec: RunSpec, seed: int, record_every: int, detectors=None):
        self.spec = spec
        self.seed = seed
        self.record_every = record_every
        self.arrivals = schedule(spec, seed)
        self.dt = spec.sim.dt
        self.n_steps = int(round(spec.sim.horizon / self.dt))
        nl = spec.road.n_lanes
        self.lanes: list[list[Vehicle]] = [[] for _ in range(nl)]
        self.queues: list[list[Vehicle]] = [[] for _ in range(nl)]
        self.released = 0
        self.metrics = np.zeros(N_METRICS)
        self.fcd: list[tuple] = []
        self.log: list[tuple] = []
        self.bc = Broadcast(valid=False)
        self.bc_every = max(1, int(round(spec.detection.period / self.dt)))
        self.incident: Vehicle | None = None
        self.incident_exited = False
        inc = spec.incident
        if inc.kind != "none":
            speed = 0.0 if inc.kind == "stopped" else inc.speed
            self.incident = Vehicle(0, INCIDENT, MAIN, inc.lane, inc.pos, speed,
                                    v0=spec.idm.v0)
            self.lanes[inc.lane].append(self.incident)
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

    def count(self, cls: int, column: int, amount: float = 1.0) -> None:
        """Add to a per-class metric column (of the drain's scratch while draining)."""
        self.acc[cls * N_PER_CLASS + column] += amount

    # 1 ---------------------------------------------------------------------------------
    def update_broadcast(self, step: int) -> None:
        """Refresh the broadcast at every period (held in between)."""
        if not self.uses_bc or step % self.bc_every != 0:
            return
        if self.incident_exited:
            self.bc = Broadcast(valid=False)
            return
        self.bc = with_noise(detect(self.spec, self.lanes, self.incident), self.spec,
                             self.seed, step // self.bc_every)

    # 2 ---------------------------------------------------------------------------------
    def decide(self, t: float) -> list[tuple[Vehicle, int]]:
        """Every eligible vehicle's wanted direction on the state at t, front to back
        (equal positions: lower lane first)."""
        spec, lc = self.spec, self.spec.lc
        fail_pos = (spec.road.ramp_pos or math.inf) - spec.road.fail_offset
        wanted = []
        for lane in self.lanes:
            for veh in lane:
                if may_change(spec, veh, t):
                    d, g = wanted_direction(spec, self.lanes, veh, self.bc)
                    leader, _ = own_leader_follower(self.lanes[veh.lane], veh)
                    d = hold(spec, veh, d, g, t, strategic_change(veh, d, leader))
                    if d != 0:
                        wanted.append((veh, d))
                    if (lc.merge_distance > 0.0 and veh.route == RAMP
                            and veh.lane != TARGET_LANE and d != -1
                            and veh.x >= fail_pos - lc.merge_distance):
                        self.advise(veh, merging_advice(spec, self.lanes, veh))
                        _, follower = leader_follower(self.lanes[veh.lane - 1], veh.x)
                        if lc.yield_decel > 0.0 and follower is not None \
                                and follower.cls != INCIDENT:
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
            new_leader, new_follower = leader_follower(self.lanes[target], veh.x)
            if not change_is_safe(veh, new_leader, new_follower, p, b_safe_of(spec, veh),
                                  spec.lc.ego_check):
                continue
            cur_leader, cur_follower = own_leader_follower(self.lanes[origin], veh)
            _, reason = incentive(spec, veh, target, cur_leader, cur_follower, new_leader,
                                  new_follower, self.bc)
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
        """Synchronous IDM + noise, ballistic update, overlap guard (front to back)."""
        spec, p, dt = self.spec, self.spec.idm, self.dt
        for lane_index, lane in enumerate(self.lanes):
            leader_old: tuple[float, float] | None = None  # (x, v) at t
            leader_new: tuple[float, float] | None = None  # (x, v) at t + dt
            for veh in lane:
                x, v = veh.x, veh.v
                if veh.cls == INCIDENT and spec.incident.kind == "stopped":
                    acc, x_new, v_new = 0.0, x, 0.0
                else:
                    v0 = spec.incident.speed if veh.cls == INCIDENT else veh.v0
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
                if veh.cls != INCIDENT:
                    self.count(veh.cls, SPEED_SUM, v_new)
                    self.count(veh.cls, VEH_STEPS)
                    if v_new < SLOW_SPEED:
                        self.count(veh.cls, SLOW_TIME, dt)
                if self.det is not None and not self.draining:
                    self.detect_passages(lane_index, x, x_new, step * dt)
                leader_old = (x, v)
                leader_new = (x_new, v_new)
                veh.x, veh.v, veh.accel = x_new, v_new, acc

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
        """Road end, off-ramp exits (routed, lane 0, x >= ramp_pos) and failures (routed,
        not in lane 0, x >= ramp_pos - fail_offset); an exit completes a trip."""
        road = self.spec.road
        for lane_index, lane in enumerate(self.lanes):
            kept = []
            for veh in lane:
                if veh.x >= road.length:
                    if veh.cls == INCIDENT:
                        self.incident_exited = True
                    else:
                        self.count(veh.cls, EXITED_END)
                        self.count(veh.cls, DISTANCE, veh.x)  # entered at 0: all its distance
                        self.trip(veh, t_new, road.length)
                    continue
                if veh.route == RAMP:
                    if lane_index == TARGET_LANE and veh.x >= road.ramp_pos:
                        self.count(veh.cls, EXITED_RAMP)
                        self.count(veh.cls, DISTANCE, veh.x)
                        self.trip(veh, t_new, road.ramp_pos)
                        continue
                    if lane_index != TARGET_LANE and veh.x >= road.ramp_pos - road.fail_offset:
                        veh.route = FAILED
                        self.count(veh.cls, FAILURES)
                kept.append(veh)
            self.lanes[lane_index] = kept

    def trip(self, veh: Vehicle, t_exit: float, distance: float) -> None:
        """A trip of ``distance`` [m] completed at t_exit [s]: its travel time, and its
        delay against the free-flow time distance / (its v0) (only trips done by the end)."""
        if self.draining:
            return
        travel = t_exit - veh.entered
        self.count(veh.cls, TRIPS)
        self.count(veh.cls, TT_SUM, travel)
        self.count(veh.cls, DELAY_SUM, travel - distance / veh.v0)
        self.trips.append((veh.cls, travel))

    # 5 ---------------------------------------------------------------------------------
    def insert(self, t_new: float) -> None:
        """Release the arrivals due by t_new into their lane queues, then let the head of
        each queue enter at x = 0 when an insertion speed exists."""
        if self.draining:
            return
        arr = self.arrivals
        while self.released < len(arr) and arr.times[self.released] <= t_new + ARRIVAL_EPS:
            i = self.released
            veh = Vehicle(i + 1, int(arr.classes[i]), int(arr.routes[i]), int(arr.lanes[i]),
                          v0=float(arr.desired_speeds[i]))
            self.queues[veh.lane].append(veh)
            self.released += 1
        p = self.spec.idm
        for lane_index, queue in enumerate(self.queues):
            if not queue:
                continue
            speed = insertion_speed(self.lanes[lane_index], p, queue[0].v0)
            if speed is None:
                continue
            veh = queue.pop(0)
            veh.x, veh.v, veh.accel = 0.0, speed, 0.0
            veh.next_change = t_new + self.spec.lc.insert_hold
            veh.entered = t_new
            self.lanes[lane_index].append(veh)
            self.count(veh.cls, ENTERED)
            if veh.route == RAMP:
                self.count(veh.cls, ROUTED)
            if speed < veh.v0:
                self.acc[REDUCED_INSERT] += 1.0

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
        """Step to the horizon (or until a slow incident vehicle leaves)."""
        t_end = t_last = self.n_steps * self.dt
        for step in range(-1, self.n_steps + self.spec.sim.drain_steps):  # -1: t = 0
            t = step * self.dt
            t_new = (step + 1) * self.dt
            if step >= 0:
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
                            self.count(veh.cls, DISTANCE, veh.x)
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
