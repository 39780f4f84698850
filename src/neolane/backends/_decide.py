"""Compiled per-step lane-change decisions for the SUMO backend.

The same rules as the engine's step phases 1 and 2 (``neolane.engine.kernel``): the
broadcast (``neolane.incidents.detect`` / ``add_noise`` on the engine's lane layout),
decisions on the state at t with ``mobil.current_lane_terms`` and
``incentive.lane_change_incentive`` (the very compiled functions the engine calls), then
application front to back with the safety re-check (``mobil.target_lane_terms``) against
the lanes as already changed. What is applied here is only the *request*: SUMO then
executes (or refuses) it.
"""

import math

import numpy as np
from numba import njit

from neolane.engine.kernel import first_not_ahead
from neolane.engine.layout import INCIDENT, RAMP
from neolane.incidents import BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID, add_noise, detect
from neolane.models.incentive import lane_change_incentive
from neolane.models.mobil import current_lane_terms, target_lane_terms

INF = math.inf
TARGET_LANE = 0


@njit(cache=True)
def decide_step(p, weights, use_bc, ids, lanes, xs, vs, cls, route, next_lc, t, step, seed,
                bc, controlled, out_id, out_target):
    """Lane-change requests of one step.

    p: RUN_DTYPE record (engine.pack_run); weights [3, 5] per class; use_bc: update the
    broadcast at this step when ``step % bc_steps == 0``; ids, lanes, xs [m], vs [m/s]: the
    vehicles on the main road (id 0 is the incident vehicle when present); cls, route,
    next_lc [s], controlled: per-id arrays (size >= max id + 1); t [s], step: the time and
    index of this step; bc: the broadcast vector (updated in place, held between updates).
    Writes the accepted requests (id, target lane) to out_id/out_target; returns their count.
    """
    n = ids.shape[0]
    nl = p.n_lanes
    cap = cls.shape[0]
    front = cap
    back = cap + 1
    L = p.veh_len
    x = np.empty(cap + 2)
    v = np.zeros(cap + 2)
    x[:] = -INF
    x[front] = INF
    x[back] = -INF
    lane = np.zeros(cap, np.int64)
    for j in range(n):
        x[ids[j]] = xs[j]
        v[ids[j]] = vs[j]
        lane[ids[j]] = lanes[j]
    # lanes front to back (decreasing x; equal x: lower id first, deterministic)
    key = np.empty(n)
    for j in range(n):
        key[j] = -xs[j]
    srt = np.argsort(key, kind="mergesort")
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
    idm = (p.v0, p.T, p.a, p.b, p.delta, p.s0)
    road = (L, p.b_safe, p.b_safe_ego, p.ramp_pos, p.anneal, p.x_safe, float(TARGET_LANE))
    inc_adj = p.inc_lane + 1 if p.inc_lane + 1 < nl else max(p.inc_lane - 1, 0)
    bc_steps = max(1, int(round(p.bc_period / p.dt)))
    # 1. broadcast
    if use_bc and step % bc_steps == 0:
        present = False
        for j in range(n):
            if ids[j] == 0 and cls[0] == INCIDENT:
                present = True
        if present:
            detect(order, cnt, x, v, 0, p.inc_lane, L, p.queue_speed, p.queue_gap,
                   p.bc_window, p.v0, bc)
            add_noise(bc, p.sigma_x, p.sigma_v, seed, step // bc_steps)
        else:
            bc[BC_VALID] = 0.0
    # 2a. decisions on the state at t
    want = np.zeros(cap, np.int64)
    cands = np.empty(n, np.int64)
    n_cand = 0
    for ln in range(nl):
        for k in range(1, cnt[ln] + 1):
            i = order[ln, k]
            if controlled[i] == 0 or cls[i] == INCIDENT or t < next_lc[i]:
                continue
            xi = x[i]
            routed = route[i] == RAMP
            if routed and xi >= p.ramp_pos - p.fail_offset:
                continue
            vi = v[i]
            ci = cls[i]
            w = (weights[ci, 0], weights[ci, 1], weights[ci, 2], weights[ci, 3], weights[ci, 4])
            lead = order[ln, k - 1]
            fol = order[ln, k + 1]
            a_c, d_old = current_lane_terms(xi, vi, x[lead], v[lead], x[fol], v[fol], L,
                                            p.v0, p.T, p.a, p.b, p.delta, p.s0)
            best = p.threshold
            best_dir = 0
            for d in (-1, 1):
                tl = ln + d
                if tl < 0 or tl >= nl:
                    continue
                pt = first_not_ahead(order, cnt, tl, x, xi)
                lead2 = order[tl, pt - 1]
                fol2 = order[tl, pt]
                bcs = (bc[BC_VALID], bc[BC_HEAD], bc[BC_TAIL], bc[BC_SPEEDS + ln],
                       bc[BC_SPEEDS + tl], bc[BC_SPEEDS + p.inc_lane], bc[BC_SPEEDS + inc_adj])
                g, safe, _ = lane_change_incentive(
                    xi, vi, ln, tl, a_c, d_old, x[lead2], v[lead2], x[fol2], v[fol2],
                    routed, w, bcs, road, idm)
                if safe and g > best:
                    best = g
                    best_dir = d
            if best_dir != 0:
                want[i] = best_dir
                cands[n_cand] = i
                n_cand += 1
    # 2b. front to back (equal x: lower lane first), re-checked on the lanes as changed
    n_out = 0
    if n_cand > 0:
        # cands are in lane order, so the stable sort keeps the lower lane first on ties
        key2 = np.empty(n_cand)
        for c in range(n_cand):
            key2[c] = -x[cands[c]]
        by_pos = np.argsort(key2, kind="mergesort")
        for c in range(n_cand):
            i = cands[by_pos[c]]
            ln = lane[i]
            tl = ln + want[i]
            xi = x[i]
            pt = first_not_ahead(order, cnt, tl, x, xi)
            lead2 = order[tl, pt - 1]
            fol2 = order[tl, pt]
            _, _, safe = target_lane_terms(xi, v[i], x[lead2], v[lead2], x[fol2], v[fol2], L,
                                           p.b_safe, p.b_safe_ego, p.v0, p.T, p.a, p.b,
                                           p.delta, p.s0)
            if not safe:
                continue
            k = first_not_ahead(order, cnt, ln, x, xi)
            while order[ln, k] != i:
                k += 1
            for j in range(k, cnt[ln] + 1):
                order[ln, j] = order[ln, j + 1]
            cnt[ln] -= 1
            for j in range(cnt[tl] + 2, pt, -1):
                order[tl, j] = order[tl, j - 1]
            order[tl, pt] = i
            cnt[tl] += 1
            lane[i] = tl
            out_id[n_out] = i
            out_target[n_out] = tl
            n_out += 1
    return n_out

