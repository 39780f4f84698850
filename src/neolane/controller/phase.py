"""The lane-change phase of a step, shared by the engine and the SUMO backend.

Decisions of every eligible vehicle on the state at t (its class's lane-change model,
controller.models, both directions, the better one above the threshold), then their
application front to back (decreasing x; on equal x the lower lane first), each re-checked
for safety against the lanes as already changed. Works on the engine's lane layout:
``order[lane, 1:cnt[lane] + 1]`` vehicle ids by decreasing position between a front
sentinel (x = +inf) and a back sentinel (x = -inf, v = 0).

The phase is compiled along three paths (paper_phase, model_phase, policy_phase; run_path
picks a run's). The engine passes the run's path as a Path constant (lane_change_on), so
that a run compiles its own path only; lane_change_phase picks it at run time and
compiles all three. IDM (controller.idm), called at some 18 sites of each path, is left
to LLVM's inliner: inlined by numba (``inline="always"``) at each site, it made the
paper's path compile in twice the time, for the same machine code. ``toward`` (the
incentive of one direction, called for each direction) stays numba-inlined: left to LLVM
it cut the paper path's compile time by a third, but the engine ran at 0.53-0.69 of the
throughput (docs/performance.md).

On a corridor road (``geo``, controller.lanes; None on the paper's road, which compiles
without any of this) a vehicle's neighbours count within its lane's stretch, the lane-end
obstacle replaces a missing leader, a change goes only into a lane that exists at x, the
mandatory terms follow lanes.context (lane ends, the vehicle's own off-ramp), and so do
the gap seeking and the strategic flag (corridor_strategic).

On the reception path (``rx``, controller.reception.reading; None on the shared path,
which compiles without it) each deciding vehicle reads its own row (reception.read, copied
into ``bc``, the shared vector being unused there): the head tuple, the lane speeds and
the incident lane of its chosen blockage replace the shared broadcast's in decide and
apply. (bc is passed on as it is: an array variable bound to another per vehicle costs
the reference counting of every binding.)
"""

import numpy as np
from numba import njit, types
from numba.extending import overload, typeof_impl
from numba.np.unsafe.ndarray import to_fixed_tuple

import math

from neolane.codes import CAV, HUMAN, INCIDENT, MOBIL, RAMP
from neolane.controller.broadcast import BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID
from neolane.controller.incentive import W_LAMBDA_P, incentive
from neolane.controller import lanes, mobil, models, reception
from neolane.controller.lanes import first_not_ahead
from neolane.controller.merging import merge_advice, merging_road, seeking_road, yield_advice
from neolane.controller.mobil import current_lane_terms
from neolane.controller.record import N_WEIGHTS, column

TARGET_LANE = 0
"""The off-ramp is reached from lane 0."""
OVERRIDE_FREE = 2
"""An ``override`` entry leaving the vehicle's decision to its class's model."""
GAIN_HORIZON = 1.0
"""[s] the incentive g [m/s2] is read as the speed gain g * GAIN_HORIZON [m/s] of the
next second (LC2013 compares the speeds of the near future, 1 s)."""
GAIN_MIN_SPEED = 10.0
"""[m/s] the relative gain is divided by max(v, GAIN_MIN_SPEED) (LC2013's
RELGAIN_NORMALIZATION_MIN_SPEED)."""
GAIN_DECAY = 0.5
"""Per second, the accumulated gain decays by this factor while no direction is wanted
(LC2013: mySpeedGainProbability *= 0.5 ** dt when the current lane is better)."""
N_PAPER_WEIGHTS = column("realign") + 1
"""The leading weight columns the paper's model reads (mobil's and NEO's terms): its
decisions build only these into the per-vehicle tuple (paper_weights). A longer tuple is
not free: each further column cost the paper's path 11-14% of its throughput
(docs/performance.md, section 0e)."""
IDM_DELTA = 4.0
"""IDM's usual exponent (the paper's): runs with it get decisions compiled with it as a
constant, so that its power is two multiplications and no pow call is left in the loop (a
call there, even never taken, cost 4% of the throughput: docs/performance.md, section 0g)."""


class Path(int):
    """A compilation of the lane-change phase (lane_change_on), passed to compiled code as
    a constant of its own type: numba types a Path as an integer literal, so that each
    value compiles a specialisation of its callers and only the run's path is compiled."""


@typeof_impl.register(Path)
def _typeof_path(val, c):
    return types.IntegerLiteral(int(val))


PAPER_PATH, MODEL_PATH, POLICY_PATH, ANY_PATH = (Path(k) for k in range(4))
"""paper_phase, model_phase, policy_phase; ANY_PATH: lane_change_phase (each run's own,
every path compiled)."""
REACT_TO_STOPPED = 100.0
"""[m] a change away from a stopped leader this close is strategic: it accumulates no gain
(LC2013's REACT_TO_STOPPED_DISTANCE)."""


@njit(cache=True)
def front_to_back(ids, n, lane, x, scratch):
    """Sort ids[:n] by decreasing x, on equal x the lower lane first, in place.

    ids[:n] must come lane by lane in increasing lane order, each lane's run by decreasing
    x (as the decision loop collects them); the runs are merged one after the other into
    the sorted prefix: O(n * lanes), no allocation (scratch: size >= n)."""
    head = 0
    while head < n and lane[ids[head]] == lane[ids[0]]:
        head += 1
    while head < n:
        end = head
        while end < n and lane[ids[end]] == lane[ids[head]]:
            end += 1
        ia = 0
        ib = head
        for o in range(end):
            if ib == end or (ia < head and x[ids[ia]] >= x[ids[ib]]):
                scratch[o] = ids[ia]
                ia += 1
            else:
                scratch[o] = ids[ib]
                ib += 1
        for o in range(end):
            ids[o] = scratch[o]
        head = end


@njit(cache=True)
def lane_change_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled,
                      t, bc, want, cands, out_id, out_from, out_reason, advice, wish,
                      override, ramp, geo, rx=None):
    """Decide and apply this step's lane changes; returns how many were applied.

    p: the run record (controller.record); weights: the per-class matrix (WEIGHT_COLUMNS);
    x [m], v [m/s], v0 [m/s] (desired speed; the sentinels' too), lane, cls, route, next_lc
    [s] (earliest next change), controlled (0: never decided here) indexed by vehicle id;
    t [s]; bc: the broadcast.
    order, cnt and lane are updated in place. The applied changes, in application order,
    are written to out_id, out_from (the lane left) and out_reason (the dominant term of
    the incentive, on the lanes as they were when the change was applied); want and cands
    are scratch arrays (size >= number of ids, want all zero). advice [m/s2] (by id):
    the decisions' acceleration caps (merging, yielding: controller.merging) are lowered in
    place; the longitudinal update applies and resets them. wish [ids, 3]: each vehicle's
    wanted direction, since when [s] and its accumulated relative gain [s] (lc.persistence,
    keep_right_time, lc.speed_gain_threshold: wish_hold), updated in place.
    override (by id, or length 0: none): a policy's requested direction (-1 right, 0 keep,
    +1 left; OVERRIDE_FREE: the model's) replacing the decision of an eligible vehicle,
    made only when safe by the same criterion and re-checked like every decision
    (neolane.gym). geo: the compiled road geometry (controller.lanes; None: the plain
    road), ramp (by id) each routed vehicle's off-ramp there (read only with geo).
    rx: what each vehicle reads on the reception path (controller.reception.reading;
    reception.read writes its row into bc and gives its incident lane), None: bc for all.
    """
    path = run_path(p, weights, override.shape[0] > 0)
    if path == POLICY_PATH:
        return policy_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                            controlled, t, bc, want, cands, out_id, out_from, out_reason,
                            advice, wish, override, ramp, geo, rx)
    if path == PAPER_PATH:
        return paper_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                           controlled, t, bc, want, cands, out_id, out_from, out_reason,
                           advice, wish, override, ramp, geo, rx)
    return model_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                       controlled, t, bc, want, cands, out_id, out_from, out_reason, advice,
                       wish, override, ramp, geo, rx)


def lane_change_on(path, p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                   controlled, t, bc, want, cands, out_id, out_from, out_reason, advice, wish,
                   override, ramp, geo, rx):
    """lane_change_phase compiled for one path only (compiled code only): ``path`` a Path
    constant (PAPER_PATH, MODEL_PATH, POLICY_PATH; ANY_PATH: lane_change_phase itself,
    every path compiled and the run's chosen when it runs)."""
    raise TypeError("lane_change_on: compiled code only")


@overload(lane_change_on, inline="always", prefer_literal=True)
def _lane_change_on(path, p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                    controlled, t, bc, want, cands, out_id, out_from, out_reason, advice, wish,
                    override, ramp, geo, rx):
    if isinstance(path, types.Omitted):
        value = path.value
    elif isinstance(path, types.IntegerLiteral):
        value = path.literal_value
    else:
        return None  # a run-time path: refused (numba then reports the call untyped)
    phase = {PAPER_PATH: paper_phase, MODEL_PATH: model_phase, POLICY_PATH: policy_phase,
             ANY_PATH: lane_change_phase}[value]

    def impl(path, p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled, t,
             bc, want, cands, out_id, out_from, out_reason, advice, wish, override, ramp, geo,
             rx):
        return phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled,
                     t, bc, want, cands, out_id, out_from, out_reason, advice, wish, override,
                     ramp, geo, rx)
    return impl


@njit(cache=True)
def run_path(p, weights, policy):
    """The path of the phase a run takes (a Path code): POLICY_PATH with a policy's
    requests (``policy``) or another IDM exponent than IDM_DELTA (pow, and no requests:
    one compilation fewer), PAPER_PATH for the paper's model (paper_model), MODEL_PATH
    otherwise."""
    if policy or p.idm_delta != IDM_DELTA:
        return int(POLICY_PATH)
    if paper_model(p, weights):
        return int(PAPER_PATH)
    return int(MODEL_PATH)


@njit(cache=True)
def paper_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled, t,
                bc, want, cands, out_id, out_from, out_reason, advice, wish, override, ramp, geo,
                rx):
    """The paper's model: compiled with no model dispatch, no hold, the short weight tuple
    and IDM_DELTA, no requests (arguments: lane_change_phase)."""
    return decide_and_apply(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                            controlled, t, bc, want, cands, out_id, out_from, out_reason,
                            advice, wish, override, ramp, geo, mobil.local_incentive,
                            paper_weights,
                            no_hold, no_request, IDM_DELTA, rx)


@njit(cache=True)
def model_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled, t,
                bc, want, cands, out_id, out_from, out_reason, advice, wish, override, ramp, geo,
                rx):
    """Each class's model (models.local_incentive), the hold, every weight column and
    IDM_DELTA, no requests (arguments: lane_change_phase)."""
    return decide_and_apply(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                            controlled, t, bc, want, cands, out_id, out_from, out_reason,
                            advice, wish, override, ramp, geo, models.local_incentive,
                            all_weights,
                            wish_hold, no_request, IDM_DELTA, rx)


@njit(cache=True)
def policy_phase(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled, t,
                 bc, want, cands, out_id, out_from, out_reason, advice, wish, override, ramp,
                 geo, rx):
    """A policy's requests (requested; none when override is empty), each class's model,
    the hold and the run's IDM exponent (with pow) (arguments: lane_change_phase)."""
    return decide_and_apply(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                            controlled, t, bc, want, cands, out_id, out_from, out_reason,
                            advice, wish, override, ramp, geo, models.local_incentive,
                            all_weights,
                            wish_hold, requested, p.idm_delta, rx)


@njit(cache=True, inline="always")
def paper_model(p, weights):
    """Both classes drive the paper's symmetric MOBIL and no change waits (lc.persistence
    = 0, lc.speed_gain_threshold = 0; mobil has no keep-right dwell): the decisions compile
    with mobil.local_incentive and no_hold, no dispatch in the inner loop (a branch there
    costs about 10% of the engine's throughput, controller.models)."""
    return (weights[HUMAN, models.W_MODEL] == MOBIL and weights[CAV, models.W_MODEL] == MOBIL
            and p.lc_persistence == 0.0 and p.lc_speed_gain_threshold == 0.0)


@njit(cache=True, inline="always")
def paper_weights(weights, c):
    """Class c's row of the per-class matrix as a tuple of the columns the paper's model
    reads (N_PAPER_WEIGHTS)."""
    return to_fixed_tuple(weights[c], N_PAPER_WEIGHTS)


@njit(cache=True, inline="always")
def all_weights(weights, c):
    """Class c's row of the per-class matrix as a tuple of every column."""
    return to_fixed_tuple(weights[c], N_WEIGHTS)


@njit(cache=True, inline="always")
def no_hold(wish, i, best_dir, best, threshold, w, t, hold_p, vi, strategic):
    """No change waits: the wanted direction is decided at once (the paper's model)."""
    return best_dir


@njit(cache=True, inline="always")
def wish_hold(wish, i, best_dir, best, threshold, w, t, hold_p, vi, strategic):
    """The direction vehicle i (speed vi [m/s]) may change to now, or 0, given its best
    safe direction best_dir (0: none) and that one's incentive ``best`` [m/s2]; hold_p =
    (lc.persistence [s], lc.speed_gain_threshold [s], the step dt [s], GAIN_DECAY ** dt).

    Every change waits until its direction has been wanted at every decision for
    lc.persistence; a keep-right change also for its model's dwell (models.dwell). Any
    other change but a strategic one (``strategic``: towards the ramp, or away from a
    stopped leader, decide) also waits until the relative gain accumulated in its
    direction reaches lc.speed_gain_threshold [s], as SUMO LC2013's speed-gain
    probability: each decision adds dt * best * GAIN_HORIZON / max(vi, GAIN_MIN_SPEED) in
    the wanted direction (starting from 0 when it is the other one), and one with no such
    direction (none safe above the threshold, or a keep-right change) lets it decay by
    GAIN_DECAY per second. wish[i] = (direction, since when [s], signed accumulated gain
    [s], + left) is updated in place; the gain is spent when a change is decided."""
    persistence, gain_threshold, dt, decay = hold_p
    if best_dir == 0 or wish[i, 0] != best_dir:
        wish[i, 0] = best_dir
        wish[i, 1] = t
    need = persistence
    keep_right = best_dir != 0 and models.keep_right_change(best_dir, best, threshold, w)
    gain_need = 0.0
    if best_dir == 0 or keep_right:
        wish[i, 2] *= decay
    else:
        if wish[i, 2] * best_dir < 0.0:
            wish[i, 2] = 0.0
        wish[i, 2] += best_dir * dt * best * GAIN_HORIZON / max(vi, GAIN_MIN_SPEED)
        if not strategic:
            gain_need = gain_threshold
    if best_dir == 0:
        return 0
    if keep_right:
        need = max(need, models.dwell(best_dir, best, threshold, w))
    if t - wish[i, 1] < need - 1e-9 or wish[i, 2] * best_dir < gain_need - 1e-12:
        return 0
    wish[i, 2] = 0.0
    return best_dir


@njit(cache=True, inline="always")
def no_request(override, i):
    """No policy: every vehicle follows its model (compiles the requests away)."""
    return OVERRIDE_FREE


@njit(cache=True, inline="always")
def requested(override, i):
    """The policy's request for vehicle i (lane_change_phase's override; none when it is
    empty)."""
    return override[i] if override.shape[0] > 0 else OVERRIDE_FREE


@njit(cache=True)
def decisions(p, weights, order, cnt, x, v, v0, cls, route, next_lc, controlled, t, bc, want,
              cands, advice, wish):
    """The decisions alone (decide: want, cands; returns their number) on a plain road,
    with the model dispatch of lane_change_phase; what a scripted policy asks of a model
    (neolane.gym)."""
    none = np.zeros(0, np.int64)
    if paper_model(p, weights):
        return decide(p, weights, order, cnt, x, v, v0, cls, route, next_lc, controlled, t, bc,
                      want, cands, advice, wish, none, None, None, mobil.local_incentive,
                      paper_weights, no_hold, no_request, p.idm_delta)
    return decide(p, weights, order, cnt, x, v, v0, cls, route, next_lc, controlled, t, bc,
                  want, cands, advice, wish, none, None, None, models.local_incentive,
                  all_weights, wish_hold, no_request, p.idm_delta)


@njit(cache=True, inline="always")
def decide_and_apply(p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc, controlled, t,
                     bc, want, cands, out_id, out_from, out_reason, advice, wish, override, ramp,
                     geo, local_incentive, class_weights, hold, request, delta, rx):
    """The phase with given model, weight-tuple, hold and request functions (compiled for
    each combination it is called with; class_weights: paper_weights or all_weights) and
    IDM exponent delta (the run's; lane_change_phase passes the constant IDM_DELTA where
    it is that, so that the compiled IDM evaluations need no pow)."""
    n_cand = decide(p, weights, order, cnt, x, v, v0, cls, route, next_lc, controlled, t, bc,
                    want, cands, advice, wish, override, ramp, geo, local_incentive,
                    class_weights, hold, request, delta, rx)
    if n_cand == 0:
        return 0
    front_to_back(cands, n_cand, lane, x, out_id)
    return apply(p, weights, order, cnt, x, v, v0, lane, cls, route, bc, want, cands, n_cand,
                 out_id, out_from, out_reason, ramp, geo, local_incentive, class_weights, delta,
                 rx, t)


@njit(cache=True, inline="always")
def _context(p, bc, delta, geo):
    """The step's constants of every incentive call: (idm, road, broadcast head, threshold,
    failure position); delta: IDM's exponent (decide_and_apply); geo: the road geometry
    (the lanes, the blockage's lane)."""
    nl = lanes.n_lanes(p, geo)
    L = p.idm_length
    # parameters as locals: loop-invariant for the compiler (so is IDM's sqrt(a b)),
    # which it cannot assume of fields re-read from the record after array stores
    v0, T, a, b, s0 = p.idm_v0, p.idm_T, p.idm_a, p.idm_b, p.idm_s0
    fail_pos = p.road_ramp_pos - p.road_fail_offset
    threshold = p.lc_threshold
    idm = (v0, T, a, b, delta, s0)
    b_safe_ego = p.lc_b_safe if p.lc_ego_check else math.inf
    inc_lane = lanes.blockage_lane(p, geo)
    road = (L, p.lc_b_safe, b_safe_ego, p.road_ramp_pos, p.lc_anneal_distance, p.lc_x_safe,
            float(TARGET_LANE), float(inc_lane))
    inc_adj = inc_lane + 1 if inc_lane + 1 < nl else max(inc_lane - 1, 0)
    # the broadcast entries that are the same for every vehicle (bc is read-only here)
    valid, x_head, x_tail = bc[BC_VALID], bc[BC_HEAD], bc[BC_TAIL]
    v_inc, v_adj = bc[BC_SPEEDS + inc_lane], bc[BC_SPEEDS + inc_adj]
    return ((v0, T, a, b, delta, s0), road, (valid, x_head, x_tail, v_inc, v_adj), threshold,
            fail_pos)


@njit(cache=True, inline="always")
def decide(p, weights, order, cnt, x, v, v0, cls, route, next_lc, controlled, t, bc, want, cands,
           advice, wish, override, ramp, geo, local_incentive, class_weights, hold, request,
           delta, rx=None):
    """Every eligible vehicle's decision on the state at t: want[i] = -1 / +1 for the
    better direction whose safe incentive exceeds the threshold; the deciding ids go to
    cands lane by lane, front to back. Returns their number. A routed vehicle in its merge
    zone that does not move towards the ramp gets its merging advice, and the target-lane
    follower its yielding advice (controller.merging). hold: whether the wanted direction
    may be taken now (wish_hold: lc.persistence and the keep-right dwell; no_hold, which
    the paper's model compiles with).
    request(override, i): a policy's requested direction for vehicle i, replacing the
    decision, persistence and dwell aside (lane_change_phase), or OVERRIDE_FREE.
    On a corridor road (geo, controller.lanes) neighbours count within their stretches, a
    change goes only into a lane that exists at x, the mandatory terms and the gap seeking
    follow each vehicle's context (lanes.context) and strategic is corridor_strategic.
    rx (reception.reading; None: the shared bc): each vehicle's own broadcast row and
    incident lane (reception.read)."""
    nl = lanes.n_lanes(p, geo)
    L = p.idm_length
    idm, road, head, threshold, fail_pos = _context(p, bc, delta, geo)
    _, T, a, b, delta, s0 = idm
    valid, x_head, x_tail, v_inc, v_adj = head
    # the options' parameters as locals, read once (see _context)
    merge_distance, merge_decel = p.lc_merge_distance, p.lc_merge_decel
    b_safe_urgent, yield_decel = p.lc_b_safe_urgent, p.lc_yield_decel
    fail_offset, x_safe = p.road_fail_offset, p.lc_x_safe
    back = x.shape[0] - 1
    hold_p = (p.lc_persistence, p.lc_speed_gain_threshold, p.sim_dt, GAIN_DECAY ** p.sim_dt)
    n_cand = 0
    for ln in range(nl):
        pr = 1
        pl = 1
        for k in range(1, cnt[ln] + 1):
            i = order[ln, k]
            xi = x[i]
            if ln > 0:
                while x[order[ln - 1, pr]] > xi:
                    pr += 1
            if ln < nl - 1:
                while x[order[ln + 1, pl]] > xi:
                    pl += 1
            # cooldown over from next_lc on (to 1e-9 s: t = step * dt is rounded)
            if controlled[i] == 0 or cls[i] == INCIDENT or t < next_lc[i] - 1e-9:
                continue
            routed = route[i] == RAMP
            if routed and xi >= lanes.fail_position(geo, ramp, i, fail_pos, fail_offset):
                continue
            vi = v[i]
            head_i, road_v = head, road
            if rx is not None:  # the vehicle's own row into bc (controller.reception)
                head_i, road_v = reception.read(rx, i, xi, t, road, bc)
            idm_i = (v0[i], T, a, b, delta, s0)  # with the ego's desired speed
            w = class_weights(weights, cls[i])
            lead = order[ln, k - 1]
            mc = lanes.context(geo, ramp, i, ln, xi, routed, fail_offset, x_safe)
            xl, vl = lanes.leader(mc, x[lead], v[lead], L)
            fol = order[ln, k + 1]
            fol = lanes.follower(mc, x[fol], fol, back)
            a_c, d_old = current_lane_terms(xi, vi, xl, vl, x[fol], v[fol], L, v0[i], v0[fol], T,
                                            a, b, delta, s0, w[W_LAMBDA_P] != 0.0)
            if geo is None:
                in_zone, road_i = merging_road(road_v, routed, ln, xi, fail_pos, merge_distance,
                                               b_safe_urgent)
            else:
                in_zone, road_i = seeking_road(road_v, mc[lanes.SEEK_DIR], xi,
                                               mc[lanes.SEEK_FAIL], merge_distance,
                                               b_safe_urgent)
            best = threshold
            best_dir = 0
            req = request(override, i)
            req_safe = False
            # both directions written out: each compiles with its own constant direction
            # (as a loop over (-1, 1) it compiled 9-12% slower: docs/performance.md, 0g)
            if ln > 0 and lanes.exists(geo, ln - 1, xi):
                best, best_dir, req_safe = toward(-1, pr, best, best_dir, req, req_safe, order,
                                                  x, v, v0, bc, head_i, xi, vi, ln, a_c, d_old,
                                                  vl, routed, w, road_i, idm_i,
                                                  local_incentive, geo, mc, back, x_safe)
            if ln < nl - 1 and lanes.exists(geo, ln + 1, xi):
                best, best_dir, req_safe = toward(1, pl, best, best_dir, req, req_safe, order,
                                                  x, v, v0, bc, head_i, xi, vi, ln, a_c, d_old,
                                                  vl, routed, w, road_i, idm_i,
                                                  local_incentive, geo, mc, back, x_safe)
            # strategic (LC2013): towards the ramp, or away from a stopped leader close ahead
            # (the distance first: the front sentinel at +inf has no class)
            if geo is None:
                strategic = ((routed and best_dir < 0) or (x[lead] - xi < REACT_TO_STOPPED
                                                           and cls[lead] == INCIDENT
                                                           and v[lead] == 0.0))
            else:
                strategic = corridor_strategic(mc, best_dir, routed, xi, xl, x[lead],
                                               x[lead] < math.inf and cls[lead] == INCIDENT
                                               and v[lead] == 0.0)
            best_dir = hold(wish, i, best_dir, best, threshold, w, t, hold_p, vi, strategic)
            if req != OVERRIDE_FREE:
                best_dir = req if req_safe else 0
            # the gap seeking: towards the ramp (TARGET_LANE = 0), on a corridor road
            # towards the lane of the vehicle's context (sd)
            seek = in_zone and best_dir != -1 and xi >= fail_pos - merge_distance
            sd = -1
            if geo is not None:
                sd = mc[lanes.SEEK_DIR]
                seek = (in_zone and best_dir != sd and xi >= mc[lanes.SEEK_FAIL] - merge_distance
                        and lanes.exists(geo, ln + sd, xi))
            if seek:
                pt = pr if sd < 0 else pl
                tc = lanes.target(geo, ln + sd, xi, x_safe)
                lead2 = order[ln + sd, pt - 1]
                xl2, vl2 = lanes.leader(tc, x[lead2], v[lead2], L)
                fol2 = order[ln + sd, pt]
                fol2 = lanes.follower(tc, x[fol2], fol2, back)
                advice[i] = min(advice[i], merge_advice(
                    xi, vi, xl2, vl2, x[fol2], v[fol2], v0[fol2], L, road_i[1], idm_i,
                    merge_decel, yield_decel > 0.0))
                # no yielding closer than s0 to the rear of a vehicle whose lane ends (it
                # passes: it could never open a gap the merger accepts)
                passes = geo is not None and (mc[lanes.SEEK_FAIL] == mc[lanes.HI]
                                              and xi - L - x[fol2] < s0)
                if (yield_decel > 0.0 and x[fol2] > -math.inf and cls[fol2] != INCIDENT
                        and not passes):
                    advice[fol2] = min(advice[fol2], yield_advice(
                        x[fol2], v[fol2], v0[fol2], xi, vi, L, idm, yield_decel))
            if best_dir != 0:
                want[i] = best_dir
                cands[n_cand] = i
                n_cand += 1
    return n_cand


@njit(cache=True, inline="always")
def corridor_strategic(mc, best_dir, routed, xi, xl, x_lead, stopped_lead):
    """decide's ``strategic`` on a corridor road for the ego at xi [m] (context mc,
    lanes.context; xl [m] its effective leader's position, x_lead [m] its nearest vehicle
    ahead's, stopped_lead: that one is a stopped incident vehicle): towards the ramp
    (routed, to the right), or its effective leader is within REACT_TO_STOPPED and a
    stopped incident vehicle or the lane-end obstacle, or its lane ends ahead and the lane
    on side best_dir is nearer to a lane that exists there (scalars only: an array
    argument costs reference counts per call)."""
    hi = mc[lanes.HI]
    if routed and best_dir < 0:
        return True
    if xl - xi < REACT_TO_STOPPED:
        if x_lead > hi:  # the lane-end obstacle
            return True
        if stopped_lead:
            return True
    return (best_dir != 0 and hi < math.inf
            and lanes.side_distance(mc, best_dir) < mc[lanes.DIST])


@njit(cache=True, inline="always")
def toward(d, pt, best, best_dir, req, req_safe, order, x, v, v0, bc, head, xi, vi, ln, a_c,
           d_old, v_lead, routed, w, road_i, idm_i, local_incentive, geo, mc, back, x_safe):
    """The ego's (at xi [m], speed vi [m/s], in lane ln, its effective leader at v_lead
    [m/s]) change to lane ln + d (pt: the index in that lane's order of the first vehicle
    at or behind xi; on a corridor road the neighbours within the stretch there, mc the
    ego's context) weighed against the best direction so far: returns the updated (best
    incentive [m/s2], best direction, whether the requested direction req is safe). The
    other arguments are decide's."""
    valid, x_head, x_tail, v_inc, v_adj = head
    tl = ln + d
    lead2 = order[tl, pt - 1]
    tc = lanes.target(geo, tl, xi, x_safe)
    xl2, vl2 = lanes.leader(tc, x[lead2], v[lead2], road_i[0])
    fol2 = order[tl, pt]
    fol2 = lanes.follower(tc, x[fol2], fol2, back)
    bcs = (valid, x_head, x_tail, bc[BC_SPEEDS + ln], bc[BC_SPEEDS + tl], v_inc, v_adj)
    g, safe, _ = incentive(xi, vi, ln, tl, a_c, d_old, v_lead, xl2, vl2, x[fol2], v[fol2],
                           v0[fol2], routed, w, bcs, road_i, idm_i, local_incentive,
                           lanes.mandatory(mc, tc))
    if safe and g > best:
        best = g
        best_dir = d
    if d == req:
        req_safe = safe
    return best, best_dir, req_safe


@njit(cache=True, inline="always")
def apply(p, weights, order, cnt, x, v, v0, lane, cls, route, bc, want, cands, n_cand, out_id,
          out_from, out_reason, ramp, geo, local_incentive, class_weights, delta, rx, t):
    """Apply the decisions cands[:n_cand] (sorted front to back) one by one, each
    re-checked for safety against the lanes as already changed (on a corridor road with
    the neighbours, mandatory terms and urgency of decide; with rx each vehicle's own
    broadcast at t [s], as in decide); returns how many were applied (written to out_id, out_from,
    out_reason)."""
    L = p.idm_length
    idm, road, head, _, fail_pos = _context(p, bc, delta, geo)
    _, T, a, b, delta, s0 = idm
    fail_offset, x_safe = p.road_fail_offset, p.lc_x_safe
    back = x.shape[0] - 1
    n_out = 0
    for c in range(n_cand):
        i = cands[c]
        ln = lane[i]
        tl = ln + want[i]
        want[i] = 0
        xi = x[i]
        pt = first_not_ahead(order, cnt, tl, x, xi)
        lead2 = order[tl, pt - 1]
        k = first_not_ahead(order, cnt, ln, x, xi)
        while order[ln, k] != i:
            k += 1
        w = class_weights(weights, cls[i])
        lead = order[ln, k - 1]
        routed = route[i] == RAMP
        mc = lanes.context(geo, ramp, i, ln, xi, routed, fail_offset, x_safe)
        tc = lanes.target(geo, tl, xi, x_safe)
        xl, vl = lanes.leader(mc, x[lead], v[lead], L)
        fol = order[ln, k + 1]
        fol = lanes.follower(mc, x[fol], fol, back)
        xl2, vl2 = lanes.leader(tc, x[lead2], v[lead2], L)
        fol2 = order[tl, pt]
        fol2 = lanes.follower(tc, x[fol2], fol2, back)
        a_c, d_old = current_lane_terms(xi, v[i], xl, vl, x[fol], v[fol], L, v0[i], v0[fol], T,
                                        a, b, delta, s0, w[W_LAMBDA_P] != 0.0)
        head_i, road_v = head, road
        if rx is not None:  # the vehicle's own row into bc (controller.reception)
            head_i, road_v = reception.read(rx, i, xi, t, road, bc)
        valid, x_head, x_tail, v_inc, v_adj = head_i
        bcs = (valid, x_head, x_tail, bc[BC_SPEEDS + ln], bc[BC_SPEEDS + tl], v_inc, v_adj)
        if geo is None:
            _, road_i = merging_road(road_v, routed, ln, xi, fail_pos, p.lc_merge_distance,
                                     p.lc_b_safe_urgent)
        else:
            _, road_i = seeking_road(road_v, mc[lanes.SEEK_DIR], xi, mc[lanes.SEEK_FAIL],
                                     p.lc_merge_distance, p.lc_b_safe_urgent)
        # the safety re-check, and the reason on the lanes as they are now
        _, safe, reason = incentive(xi, v[i], ln, tl, a_c, d_old, vl, xl2, vl2, x[fol2],
                                    v[fol2], v0[fol2], routed, w, bcs, road_i,
                                    (v0[i], T, a, b, delta, s0), local_incentive,
                                    lanes.mandatory(mc, tc))
        if not safe:
            continue
        for j in range(k, cnt[ln] + 1):  # remove (the back sentinel moves up)
            order[ln, j] = order[ln, j + 1]
        cnt[ln] -= 1
        for j in range(cnt[tl] + 2, pt, -1):  # insert at pt
            order[tl, j] = order[tl, j - 1]
        order[tl, pt] = i
        cnt[tl] += 1
        lane[i] = tl
        out_id[n_out] = i
        out_from[n_out] = ln
        out_reason[n_out] = reason
        n_out += 1
    return n_out
