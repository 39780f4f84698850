"""Intelligent Driver Model (Treiber, Hennecke, Helbing 2000), noise-free part.

Plain compiled functions, not inlined by numba: LLVM inlines them at every call site (and
folds delta = 4 where the caller passes it as a constant), at half the compile time of
numba's inlining (controller.phase)."""

import math

from numba import njit

GAP_MIN = 0.01
"""Gaps below this [m] are evaluated at this value (keeps 1/gap finite)."""


@njit(cache=True)
def free_term(v, v0, delta):
    """(v / v0) ** delta [-]; the common delta = 4 is computed without pow."""
    r = v / v0
    if delta == 4.0:
        r2 = r * r
        return r2 * r2
    return r ** delta


@njit(cache=True)
def idm_accel(gap, v, v_lead, v0, T, a, b, delta, s0):
    """IDM acceleration [m/s2] behind a leader.

    gap: bumper-to-bumper distance to the leader [m]; v, v_lead: own and leader speed
    [m/s]; v0 [m/s], T [s], a, b [m/s2], delta [-], s0 [m] as in the paper's table.
    """
    s_star = v * T + v * (v - v_lead) / (2.0 * math.sqrt(a * b))
    if s_star < 0.0:
        s_star = 0.0
    s_star += s0
    if gap < GAP_MIN:
        gap = GAP_MIN
    q = s_star / gap
    return a * (1.0 - free_term(v, v0, delta) - q * q)

