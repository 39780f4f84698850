"""Incidents with a lifetime, several per run (docs/model.md, "Incidents with a
lifetime"): the engine's incident table and its incident phase.

The table ``incs`` [m, 6] lists spec.incident.all in that order, one row (INC_KIND code,
INC_LANE, INC_POS [m], INC_SPEED [m/s], INC_START [s], INC_END [s], +inf: never) per
incident vehicle; incident r has id 0 (r = 0) or cap - m + r, i.e. n_arrivals + r (after
the arrivals, whose ids stay i + 1). It is None where the run record describes the run's
incidents (at most one, there from t = 0 to the end): the paper's runs compile without
any of this (every use sits behind ``incs is not None`` or goes through by_road).

- At t = 0 (init_state) every incident with start 0 is placed, at its sorted place in its
  lane (place_initial).
- At the start of every step (incident_phase, before the broadcast): each incident on the
  road whose end has come (end <= t + 1e-9) is removed from its lane (one that has left
  by the road end is gone too); then each not yet appeared whose start has come appears
  at pos (speed 0 stopped, its speed slow, acceleration 0) if no vehicle of its lane is
  closer than one vehicle length to pos, else it tries again at the next step.
"""

import math

import numpy as np
from numba import njit

from neolane.codes import INCIDENT, INCIDENT_KINDS
from neolane.controller.lanes import by_road, first_behind

INC_KIND, INC_LANE, INC_POS, INC_SPEED, INC_START, INC_END = range(6)
"""Columns of the incident table."""
PENDING, ON_ROAD, GONE = 0, 1, 2
"""An incident's status (State.inc_on): not yet appeared, on the road, removed."""
TIME_EPS = 1e-9
"""[s] tolerance of the start and end tests (t = step * dt is rounded)."""
STOPPED = INCIDENT_KINDS.index("stopped")


def incident_table(spec, force: bool = False) -> np.ndarray | None:
    """The incident table of a run (module docstring), None where the run record
    describes its incidents (at most one, start 0, end none; ``force``: a table
    whenever there is an incident)."""
    incs = spec.incident.all
    lifetime = any(inc.start > 0.0 or inc.end is not None for inc in incs)
    if not (len(incs) > 1 or lifetime or (force and incs)):
        return None
    return np.array([(INCIDENT_KINDS.index(inc.kind), inc.lane, inc.pos, inc.speed, inc.start,
                      math.inf if inc.end is None else inc.end) for inc in incs], np.float64)


@njit(cache=True, inline="always")
def row_of(i, cap, m):
    """The table row of incident vehicle id i (cap ids, m incidents)."""
    return 0 if i == 0 else i - (cap - m)


@njit(cache=True, inline="always")
def id_of(r, cap, m):
    """The vehicle id of table row r (cap ids, m incidents)."""
    return 0 if r == 0 else cap - m + r


def _record_stopped(incs, i, cap, stopped):
    return stopped


@by_road(_record_stopped, on="incs")
def is_stopped(incs, i, cap, stopped):
    """Whether incident vehicle i is a stopped one: ``stopped`` (the run record's) without
    a table."""
    return incs[row_of(i, cap, incs.shape[0]), INC_KIND] == STOPPED


def _record_speed(incs, i, cap, speed):
    return speed


@by_road(_record_speed, on="incs")
def desired_speed(incs, i, cap, speed):
    """Desired speed [m/s] of incident vehicle i: ``speed`` (the run record's) without a
    table."""
    return incs[row_of(i, cap, incs.shape[0]), INC_SPEED]


@njit(cache=True)
def place(incs, r, i, order, cnt, x, v, acc, lane, det_x, det_next, det_watch, pt):
    """Put incident row r as vehicle i into its lane at index pt of the order (the
    vehicles from there move back one), stopped or at its speed; its detectors (det_x:
    positions [m] then +inf, None: none) the first ahead of it, its body watched."""
    ln = int(incs[r, INC_LANE])
    x[i] = incs[r, INC_POS]
    v[i] = 0.0 if incs[r, INC_KIND] == STOPPED else incs[r, INC_SPEED]
    acc[i] = 0.0
    lane[i] = ln
    for j in range(cnt[ln] + 1, pt - 1, -1):
        order[ln, j + 1] = order[ln, j]
    order[ln, pt] = i
    cnt[ln] += 1
    if det_x is not None:
        while det_x[det_next[i]] <= x[i]:
            det_next[i] += 1
        det_watch[i] = -math.inf  # its body may cover a detector


@njit(cache=True)
def place_initial(incs, inc_on, cls, order, cnt, x, v, acc, lane, det_x, det_next, det_watch):
    """At t = 0: every incident vehicle of the table has class INCIDENT; those with start
    0 are on the road (inc_on: their status), each at its sorted place in its lane."""
    cap = x.shape[0] - 2
    m = incs.shape[0]
    for r in range(m):
        i = id_of(r, cap, m)
        cls[i] = INCIDENT
        inc_on[r] = PENDING
        if incs[r, INC_START] == 0.0:
            ln = int(incs[r, INC_LANE])
            place(incs, r, i, order, cnt, x, v, acc, lane, det_x, det_next, det_watch,
                  first_behind(order, cnt, ln, x, incs[r, INC_POS]))
            inc_on[r] = ON_ROAD


@njit(cache=True)
def incident_phase(incs, inc_on, order, cnt, x, v, acc, lane, t, veh_len, det_x, det_next,
                   det_watch):
    """The incident phase at t [s] (module docstring): removals, then appearances (no
    vehicle of the lane within veh_len [m] of pos). Arguments: place."""
    cap = x.shape[0] - 2
    m = incs.shape[0]
    for r in range(m):
        if inc_on[r] == ON_ROAD and incs[r, INC_END] <= t + TIME_EPS:
            i = id_of(r, cap, m)
            ln = int(incs[r, INC_LANE])
            for k in range(1, cnt[ln] + 1):
                if order[ln, k] == i:
                    for j in range(k, cnt[ln] + 1):  # the vehicles behind move up one
                        order[ln, j] = order[ln, j + 1]
                    cnt[ln] -= 1
                    break
            inc_on[r] = GONE
    for r in range(m):
        if inc_on[r] == PENDING and incs[r, INC_START] <= t + TIME_EPS:
            ln = int(incs[r, INC_LANE])
            pos = incs[r, INC_POS]
            pt = first_behind(order, cnt, ln, x, pos)
            if x[order[ln, pt - 1]] - pos < veh_len or pos - x[order[ln, pt]] < veh_len:
                continue  # it would overlap a vehicle: again at the next step
            place(incs, r, id_of(r, cap, m), order, cnt, x, v, acc, lane, det_x, det_next,
                  det_watch, pt)
            inc_on[r] = ON_ROAD
