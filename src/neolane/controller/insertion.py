"""The insertion-speed rule at x = 0, shared by the engine and the SUMO backend."""

import math

from numba import njit

from neolane.controller.idm import idm_accel

INSERT_SPEED_STEP = 0.5
"""Resolution of the insertion-speed search [m/s]."""


@njit(cache=True)
def insert_speed(gap, v_lead, p, v0):
    """Largest speed of the grid v0, v0 - 0.5, ..., 0 [m/s] at which a vehicle of desired
    speed v0 [m/s] entering ``gap`` [m] behind a leader at ``v_lead`` [m/s] brakes no
    harder than idm.insert_decel (none, encoded +inf: b); -1 when none (wait). p: the run
    record (controller.record)."""
    b, s0 = p.idm_b, p.idm_s0
    limit = b if math.isinf(p.idm_insert_decel) else p.idm_insert_decel
    if gap < s0:
        return -1.0
    n = int(v0 / INSERT_SPEED_STEP)
    for m in range(n + 2):
        vt = max(0.0, v0 - m * INSERT_SPEED_STEP)
        if idm_accel(gap, vt, v_lead, v0, p.idm_T, p.idm_a, b, p.idm_delta, s0) >= -limit:
            return vt
        if vt == 0.0:
            break
    return -1.0
