"""Compiled stepping of a batch of runs for the environments: reset, one step with the
CAVs' requested lane changes, the observations, a model's decisions (scripted policies).

A batch is the engine's resumable form (engine.kernel: State, run_steps) stacked over runs
(kernel.batch_of / state_at). Each call is one compiled, parallel pass over the runs.
CAV agents of a run are the CAVs on the road by increasing id (arrival order), the first
K of them in the K observation rows (``slots``: their ids, -1 in empty rows); CAVs beyond
K keep their class's model.

On a corridor road every function takes the road's compiled geometry ``geo``
(settings.geometry.Geometry.compiled(); None on the paper's road, which compiles without
it), as engine.kernel's run_steps does, and the observations follow controller.lanes.
Likewise the incident table ``incs`` (engine.incidents) and the reception path ``v2x``
(controller.reception), None where the run has none (compiled without them). The phases
that open a step before its decisions (the incidents, the broadcast and its delivery:
prepare) are brought to the state's step for the observation and a model's decisions;
run_steps then repeats them on the same state, to the same result.
"""

import math

import numpy as np
from numba import njit, prange

from neolane.codes import CAV, RAMP
from neolane.controller import lanes, mobil, models, reception
from neolane.controller.broadcast import (
    BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID, update_broadcast, update_interval,
)
from neolane.controller.phase import (
    OVERRIDE_FREE, POLICY_PATH, all_weights, decide, first_not_ahead, no_hold, no_request,
    paper_model, paper_weights, wish_hold,
)
from neolane.engine import incidents
from neolane.engine.kernel import (
    finish_run, has_ended, init_state, run_steps, state_at, step_index,
)
from neolane.gym.observation import (
    BC_AGE, BC_VALID as F_BC_VALID, DIRECTIONS, EXECUTED, EXISTS, FOLLOW_GAP, FOLLOW_SPEED,
    HEAD_DISTANCE, IGNORED, LANE, LEAD_GAP, LEAD_SPEED, MANDATORY_DIRECTION,
    MANDATORY_DISTANCE, NONE, PER_SIDE, POS, PRESENT, RAMP_DISTANCE, READY, REFUSED, ROUTED,
    SIDE0, SPEED, TAIL_DISTANCE, V_AVG,
)


@njit(cache=True)
def _clip(value, lo, hi):
    return min(max(value, lo), hi)


@njit(cache=True)
def prepare(p, s, seed, geo, incs, v2x):
    """Bring run State s to the point of its next step's decisions: the incident phase
    (with incs) and the broadcast (with v2x: the rows and their delivery,
    reception.reception_step, the Gilbert-Elliott states left as they were, so that the
    step's own call makes the same transition). Each is idempotent within a step (an
    incident removed or appeared is no longer due; the broadcast and the held rows are
    written again with the same values), so run_steps, which runs them at the step's
    start, finds the same state. Nothing before the first step or after the end."""
    step = step_index(s)
    if step < 0 or has_ended(s):
        return
    if incs is not None:
        incidents.incident_phase(incs, s.inc_on, s.order, s.cnt, s.x, s.v, s.acc, s.lane,
                                 step * p.sim_dt, p.idm_length, None, s.det_next, s.det_watch)
    if p.use_bc:
        if v2x is None:
            update_broadcast(p, s.order, s.cnt, s.x, s.v, step, seed, s.bc, geo)
        else:
            ge_bad = s.ge_bad.copy()
            reception.reception_step(p, v2x, s.ring, s.ring_k, s.held, s.held_at, s.ge_bad,
                                     s.order, s.cnt, s.x, s.v, s.cls, step, seed)
            s.ge_bad[:] = ge_bad


@njit(cache=True)
def observe(p, s, seed, view, obs, slots, geo, incs, v2x):
    """The observation rows obs [K, n_features] and slots [K] of run State s at the start
    of its next step (brought to that step's decisions: prepare) on the road of geo, with
    the incident table incs and the reception path v2x (None: none; with v2x each CAV's
    broadcast is the row it reads, reception.chosen); returns the number of filled rows."""
    nl = lanes.n_lanes(p, geo)
    L = p.idm_length
    dt = p.sim_dt
    step = step_index(s)
    t = step * dt
    prepare(p, s, seed, geo, incs, v2x)
    x, v, order, cnt = s.x, s.v, s.order, s.cnt
    back = x.shape[0] - 1
    ids = s.cands  # scratch between steps
    n = 0
    for ln in range(nl):
        for k in range(1, cnt[ln] + 1):
            i = order[ln, k]
            if s.cls[i] == CAV:
                ids[n] = i
                n += 1
    ids[:n].sort()
    m = min(n, slots.shape[0])
    obs[:] = 0.0
    slots[:] = -1
    vmax = 2.0 * p.idm_v0
    d = p.road_length
    fail_offset, x_safe = p.road_fail_offset, p.lc_x_safe
    fail_pos = p.road_ramp_pos - fail_offset
    age_cap = p.n_steps * dt
    bc = s.bc.copy()  # the broadcast the CAV reads (the shared one, or its own row)
    shared_age = (step % update_interval(p)) * dt if bc[BC_VALID] != 0.0 else math.inf
    for r in range(m):
        i = ids[r]
        slots[r] = i
        xi = x[i]
        age = shared_age
        if v2x is not None:
            b = reception.chosen(s.held, s.held_at, i, xi, step, dt, p.detection_max_age)
            for c in range(bc.shape[0]):
                bc[c] = s.held[i, b, c] if b >= 0 else 0.0
            age = reception.age(s.held, s.held_at, i, step, dt, p.detection_max_age)
        valid = bc[BC_VALID] != 0.0
        ln = s.lane[i]
        routed = s.route[i] == RAMP
        mc = lanes.context(geo, s.ramp, i, ln, xi, routed, fail_offset, x_safe)
        row = obs[r]
        row[PRESENT] = 1.0
        row[LANE] = ln
        row[SPEED] = _clip(v[i], 0.0, vmax)
        row[POS] = _clip(xi, 0.0, d)
        ready = (s.controlled[i] != 0 and t >= s.next_lc[i] - 1e-9 and not (
            routed and xi >= lanes.fail_position(geo, s.ramp, i, fail_pos, fail_offset)))
        row[READY] = 1.0 if ready else 0.0
        if routed:
            row[ROUTED] = 1.0
            ramp_pos = p.road_ramp_pos
            if geo is not None:
                ramp_pos = mc[lanes.RAMP_POS]
            row[RAMP_DISTANCE] = _clip(ramp_pos - xi, -d, d)
        if geo is not None:
            row[MANDATORY_DISTANCE] = _clip(mc[lanes.SEEK_FAIL] - xi, 0.0, d)
            row[MANDATORY_DIRECTION] = mc[lanes.SEEK_DIR]
        if valid:
            row[F_BC_VALID] = 1.0
            row[HEAD_DISTANCE] = _clip(bc[BC_HEAD] - xi, -d, d)
            row[TAIL_DISTANCE] = _clip(bc[BC_TAIL] - xi, -d, d)
        row[BC_AGE] = _clip(age, 0.0, age_cap)
        for side in range(3):
            tl = ln + side - 1
            if tl < 0 or tl >= nl:
                continue
            pt = first_not_ahead(order, cnt, tl, x, xi)
            if tl == ln:
                while order[ln, pt] != i:
                    pt += 1
                fol = order[ln, pt + 1]
                xl, vl = lanes.leader(mc, x[order[ln, pt - 1]], v[order[ln, pt - 1]], L)
                fol = lanes.follower(mc, x[fol], fol, back)
            elif lanes.exists(geo, tl, xi):
                tc = lanes.target(geo, tl, xi, x_safe)
                xl, vl = lanes.leader(tc, x[order[tl, pt - 1]], v[order[tl, pt - 1]], L)
                fol = lanes.follower(tc, x[order[tl, pt]], order[tl, pt], back)
            else:
                continue
            c = SIDE0 + side * len(PER_SIDE)
            row[c + EXISTS] = 1.0
            if xl < math.inf:
                row[c + LEAD_GAP] = _clip(xl - L - xi, -L, view)
                row[c + LEAD_SPEED] = _clip(vl, 0.0, vmax)
            else:
                row[c + LEAD_GAP] = view
                row[c + LEAD_SPEED] = p.idm_v0
            if x[fol] > -math.inf:
                row[c + FOLLOW_GAP] = _clip(xi - L - x[fol], -L, view)
                row[c + FOLLOW_SPEED] = _clip(v[fol], 0.0, vmax)
            else:
                row[c + FOLLOW_GAP] = view
            if valid:
                row[c + V_AVG] = _clip(bc[BC_SPEEDS + tl], 0.0, vmax)
    return m


@njit(cache=True, parallel=True)
def reset_runs(rp, arr_cls, arr_route, arr_v0, arr_ramp, seeds, out, b, which, n_slots, incs):
    """Runs r with which[r]: back to t = 0 before the insertion at t = 0 (init_state with
    the incident table incs: step -1 comes next), accumulators zeroed, no agent."""
    for r in prange(seeds.shape[0]):
        if not which[r]:
            continue
        s = state_at(b, r)
        init_state(rp[r], arr_cls[r], arr_route[r], arr_v0[r], arr_ramp[r], seeds[r], None, s,
                   incs)
        out[r, :] = 0.0
        n_slots[r] = 0


@njit(cache=True, parallel=True)
def step_runs(rp, cp, arr_t, arr_lane, seeds, out, b, override, actions, which, view, obs,
              slots, n_slots, outcome, done, geo, incs, v2x):
    """One step of every run r with which[r] (step -1 for a run just reset, which has no
    agent yet): the CAV in row k of the last observation requests actions[r, k]
    (observation.ACTIONS); then the outcomes [r, k] (observation.NONE...: IGNORED when
    it was not ready or its row showed no such lane), the new observations, done[r] once
    the run has ended. incs, v2x: as run_steps takes them (the same for every run)."""
    for r in prange(seeds.shape[0]):
        if not which[r]:
            continue
        s = state_at(b, r)
        ov = override[r]
        for k in range(n_slots[r]):
            ov[slots[r, k]] = DIRECTIONS[actions[r, k]]
        counter = np.zeros(1, np.int64)
        done[r] = run_steps(rp[r], cp[r], arr_t[r], arr_lane[r], seeds[r], out[r], 0,
                            np.zeros((0, 8)), counter, np.zeros((0, 6)), counter,
                            None, 1.0, None, s, 1, ov, geo, POLICY_PATH, incs, v2x)
        for k in range(slots.shape[1]):
            outcome[r, k] = NONE
            if k >= n_slots[r]:
                continue
            i = slots[r, k]
            d = ov[i]
            ov[i] = OVERRIDE_FREE
            if d == 0:
                continue
            if s.lane[i] != int(obs[r, k, LANE]):
                outcome[r, k] = EXECUTED
            elif (obs[r, k, READY] == 0.0
                  or obs[r, k, SIDE0 + (d + 1) * len(PER_SIDE) + EXISTS] == 0.0):
                outcome[r, k] = IGNORED
            else:
                outcome[r, k] = REFUSED
        n_slots[r] = observe(rp[r], s, seeds[r], view, obs[r], slots[r], geo, incs, v2x)


@njit(cache=True, parallel=True)
def finish_runs(rp, b, out, which, final):
    """final[r] = the ended run r's raw accumulators (out[r] with kernel.finish_run
    applied: the engine's row) for each r with which[r]; out is left as it is."""
    for r in prange(out.shape[0]):
        if which[r]:
            final[r, :] = out[r]
            finish_run(rp[r], state_at(b, r), final[r])


@njit(cache=True)
def decisions(p, weights, s, t, cands, advice, wish, geo, rx):
    """The decisions alone of the run in State s at t on the road of geo (phase.decide:
    s.want, cands; returns their number; advice and wish: scratch copies), with the model
    dispatch of the lane-change phase, no requests: controller.phase.decisions with the
    road's geometry, the vehicles' off-ramps and what each vehicle reads (rx:
    reception.reading; None on the shared path, pruned as an argument)."""
    none = np.zeros(0, np.int64)
    ramp = lanes.ramps(geo, s.ramp)
    if paper_model(p, weights):
        return decide(p, weights, s.order, s.cnt, s.x, s.v, s.v0, s.cls, s.route, s.next_lc,
                      s.controlled, t, s.bc, s.want, cands, advice, wish, none, ramp, geo,
                      mobil.local_incentive, paper_weights, no_hold, no_request, p.idm_delta,
                      rx)
    return decide(p, weights, s.order, s.cnt, s.x, s.v, s.v0, s.cls, s.route, s.next_lc,
                  s.controlled, t, s.bc, s.want, cands, advice, wish, none, ramp, geo,
                  models.local_incentive, all_weights, wish_hold, no_request, p.idm_delta, rx)


@njit(cache=True, parallel=True)
def model_actions(rp, cw, seeds, b, slots, n_slots, actions, geo, incs, v2x):
    """actions[r, k]: the action code the class model of per-class matrices cw[r] (its CAV
    row) decides for the CAV in row k of run r at its next step, on the engine's rule
    (decisions, on a copy of the persistence memory: the step itself updates that, and
    its accumulated gain must grow once per step; the state brought to the decisions:
    prepare)."""
    for r in prange(seeds.shape[0]):
        s = state_at(b, r)
        p = rp[r]
        step = step_index(s)
        for k in range(slots.shape[1]):
            actions[r, k] = 0
        if step < 0 or has_ended(s):
            continue
        t = step * p.sim_dt
        prepare(p, s, seeds[r], geo, incs, v2x)
        advice = np.full(s.advice.shape[0], math.inf)
        cands = np.empty(s.cands.shape[0], np.int64)
        n = decisions(p, cw[r], s, t, cands, advice, s.wish.copy(), geo,
                      reception.reading(p, v2x, s.held, s.held_at))
        for k in range(n_slots[r]):
            d = s.want[slots[r, k]]
            actions[r, k] = 1 if d > 0 else (2 if d < 0 else 0)
        for c in range(n):
            s.want[cands[c]] = 0
