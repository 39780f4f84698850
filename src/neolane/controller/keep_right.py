"""MOBIL with the asymmetric 'European' rules (Kesting, Treiber, Helbing 2007, section
"Asymmetric lane-changing rules"); registered as ``mobil-keep-right``.

With lane 0 the rightmost lane, the local incentive of a change to the right
(target < lane) and to the left is
- right:  lambda_s (a~_c^eur - a_c) + lambda_p (a~_o - a_o) + da_bias
- left:   lambda_s (a~_c - a_c^eur) + lambda_p (a~_n - a_n) - da_bias
(only the follower in the left lane of the pair counts: the old one when moving right,
the new one when moving left; a change is made when the whole incentive, NEO's terms
included, exceeds da_th). The passing rule (no overtaking on the right) enters through
the ego's acceleration in the right lane of the pair: when the left lane's leader is
slower than the ego and faster than v_crit, the ego may not pass it, so its acceleration
in the right lane is at most the one behind that leader, a^eur = min(a_right,
a_behind_left_leader). Safety is MOBIL's criterion, unchanged.

A *keep-right change* is a change to the right whose incentive exceeds the threshold only
thanks to the bias; with keep_right_time > 0 it is made only once it has qualified at every
decision for that long (:func:`dwell`), as SUMO's LC2013 moves right only after its
keep-right wish has built up over KEEP_RIGHT_TIME = 5 s (docs/model.md).
"""

from numba import njit

from neolane.controller.record import column

W_LAMBDA_S = column("lambda_s")
W_LAMBDA_P = column("lambda_p")
W_BIAS_RIGHT = column("bias_right")
W_V_CRIT = column("v_crit")
W_KEEP_RIGHT_TIME = column("keep_right_time")


@njit(cache=True, inline="always")
def local_incentive(v, lane, target, a_c, d_old, v_lead, a_c_new, d_new, vl, ls, w):
    """The local (MOBIL) part of the incentive [m/s2] (arguments: controller.models)."""
    lp = w[W_LAMBDA_P]
    bias = w[W_BIAS_RIGHT]
    v_crit = w[W_V_CRIT]
    if target < lane:  # to the right: the current lane is the left one of the pair
        a_new = a_c_new
        if v > v_lead > v_crit:
            a_new = min(a_c_new, a_c)
        return ls * (a_new - a_c) + lp * d_old + bias
    a_old = a_c  # to the left: the target lane is the left one
    if v > vl > v_crit:
        a_old = min(a_c, a_c_new)
    return ls * (a_c_new - a_old) + lp * d_new - bias


@njit(cache=True, inline="always")
def keep_right_change(direction, g, threshold, w):
    """Whether the wanted change (direction, whole incentive g [m/s2]) is a keep-right
    change: to the right, above the threshold only thanks to the bias."""
    return direction < 0 and g - w[W_BIAS_RIGHT] <= threshold


@njit(cache=True, inline="always")
def dwell(direction, g, threshold, w):
    """The time [s] the wanted change (direction, whole incentive g [m/s2]) must have
    qualified before it is made: keep_right_time for a keep-right change, else 0."""
    if keep_right_change(direction, g, threshold, w):
        return w[W_KEEP_RIGHT_TIME]
    return 0.0
