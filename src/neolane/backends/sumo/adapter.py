"""The compiled adapter: the engine's lane-change phase on a state read from SUMO, and
the lane-end waits counted on it (neolane.accounting.end_wait)."""

import math

import numpy as np
from numba import njit

from neolane.accounting import end_wait
from neolane.controller import lanes as road
from neolane.controller import reception
from neolane.controller.broadcast import update_broadcast
from neolane.controller.phase import Path, lane_change_on, run_path
from neolane.layout import SLOW_SPEED

INF = math.inf
WISH_WIDTH = 3
"""Columns of the lane-change wish memory (controller.phase.wish_hold): the wanted
direction, since when [s], its accumulated gain [s]; one row per id."""


def phase_path(p, weights) -> Path:
    """The run's compilation of the lane-change phase (controller.phase.run_path), the
    ``path`` constant of :func:`decide_step`: only that one is compiled, as in the
    engine."""
    return Path(run_path(p, weights, False))


@njit(cache=True)
def decide_step(p, weights, use_bc, ids, lanes, xs, vs, cls, route, next_lc, t, step, seed,
                bc, controlled, out_id, out_target, wish, ramp, geo, path, v2x, recv):
    """Lane-change requests of one step.

    p: the run record (controller.record.run_record, the engine's); weights: the
    per-class matrix; use_bc: update the broadcast (``controller.broadcast.update_broadcast``:
    at every round(detection.period / dt)-th step; its own ``p.use_bc`` is not read); ids,
    lanes, xs [m], vs [m/s]: the
    vehicles on the main road (id 0 is the incident vehicle when present; lanes and x the
    simulation's, settings.geometry); cls, route, next_lc [s], controlled, ramp (a routed
    vehicle's off-ramp: an index of Geometry.offramps): per-id arrays (size >= max id +
    1); t [s], step: the time and index of this step; bc: the broadcast vector (updated
    in place, held between updates); wish [ids, WISH_WIDTH]: the wanted directions, since
    when and their accumulated gains (controller.phase.wish_hold), held between steps;
    geo: the road's Geometry.compiled() (None: the paper's plain road), what the engine
    gets; path: :func:`phase_path`'s constant. v2x: the reception path
    (controller.reception.pack, its blockage table holding these ids; None: the shared
    broadcast bc); recv: its (ring, ring_k, held, held_at, ge_bad) by these ids
    (v2x.Reception.arrays, held between steps; v2x.NO_RECEPTION on the shared path): on
    that path the rows of every blockage and their delivery (reception.reception_step)
    replace bc's update, and each vehicle decides with the row it holds
    (reception.reading; bc is then scratch).
    Writes the accepted requests (id, target lane) to out_id/out_target; returns their count.
    """
    n = ids.shape[0]
    nl = road.n_lanes(p, geo)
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
    # 1. broadcast (the engine's: invalid while id 0 is not on the road; on a corridor
    # road without an incident vehicle, the first closure); on the reception path the
    # rows of every blockage and their delivery to each reader
    ring, ring_k, held, held_at, ge_bad = recv
    if use_bc:
        if v2x is None:
            update_broadcast(p, order, cnt, x, v, step, seed, bc, geo)
        else:
            reception.reception_step(p, v2x, ring, ring_k, held, held_at, ge_bad, order, cnt,
                                     x, v, cls, step, seed)
    rx = reception.reading(p, v2x, held, held_at)  # None on the shared path
    # 2. the engine's lane-change phase (decisions, then application with re-check)
    want = np.zeros(cap, np.int64)
    cands = np.empty(n, np.int64)
    out_from = np.empty(n, np.int64)
    out_reason = np.empty(n, np.int64)
    advice = np.full(cap, INF)  # never set: merging is refused in this backend
    v0 = np.full(cap + 2, p.idm_v0)  # idm.v0_spread is refused in this backend
    n_out = lane_change_on(path, p, weights, order, cnt, x, v, v0, lane, cls, route, next_lc,
                           controlled, t, bc, want, cands, out_id, out_from, out_reason,
                           advice, wish, np.zeros(0, np.int64), road.ramps(geo, ramp), geo,
                           rx)
    for c in range(n_out):
        out_target[c] = lane[out_id[c]]
    return n_out


@njit(cache=True)
def end_waits(out, geo, ids, lanes, xs, vs, cls, keep, waited, wait_zone, dt):
    """The lane-end waits of a step that ended in the state ids, lanes, xs [m], vs [m/s]
    (the vehicles with keep[j]; cls and waited by id): a vehicle whose stretch ends
    (controller.lanes.lane_end) with its front within wait_zone [m] (s0 + layout.END_ZONE)
    of that end at below SLOW_SPEED waited dt [s] there (accounting.end_wait: per class
    and cause, counted once per vehicle and cause). geo: Geometry.compiled()."""
    for j in range(ids.shape[0]):
        if not keep[j]:
            continue
        end, cause = road.lane_end(geo, lanes[j], xs[j])
        if end < INF and xs[j] >= end - wait_zone and vs[j] < SLOW_SPEED:
            i = ids[j]
            end_wait(out, cls[i], cause, waited, i, dt)
