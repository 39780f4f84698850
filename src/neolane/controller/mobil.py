"""MOBIL (Kesting, Treiber, Helbing 2007): speed-gain terms and the safety criterion.

A missing neighbour is encoded by an infinite position: a leader at +inf, a follower at
-inf (with speed 0). Gaps are then infinite and IDM reduces to its free-road term, so the
follower's gain vanishes and the safety criterion holds, as MOBIL requires.
All positions are front-bumper positions [m], speeds [m/s], accelerations [m/s2].
"""

from numba import njit

from neolane.controller.idm import idm_accel
from neolane.controller.record import column

W_LAMBDA_P = column("lambda_p")


@njit(cache=True, inline="always")
def current_lane_terms(x, v, xl, vl, xf, vf, length, v0, v0_f, T, a, b, delta, s0, polite):
    """Terms of the current lane: (a_c, a~_o - a_o).

    a_c: the ego's acceleration behind its leader (xl, vl). a~_o - a_o: the change of
    the old follower's (xf, vf) acceleration when the ego leaves and the follower then
    follows the ego's leader; computed only when ``polite`` (else 0: a politeness factor
    of 0 never reads it). ``length`` is the vehicle length [m]; v0, v0_f: the desired
    speeds [m/s] of the ego and of the follower.
    """
    a_c = idm_accel(xl - length - x, v, vl, v0, T, a, b, delta, s0)
    if not polite:
        return a_c, 0.0
    a_o = idm_accel(x - length - xf, vf, v, v0_f, T, a, b, delta, s0)
    a_o_new = idm_accel(xl - length - xf, vf, vl, v0_f, T, a, b, delta, s0)
    return a_c, a_o_new - a_o


@njit(cache=True, inline="always")
def target_lane_terms(x, v, xl, vl, xf, vf, length, b_safe, b_safe_ego, v0, v0_f, T, a, b,
                      delta, s0, polite):
    """Terms of a target lane with leader (xl, vl) and follower (xf, vf).

    Returns (a~_c, a~_n - a_n, safe). safe: no overlap with either new neighbour, the new
    follower's acceleration after the change a~_n >= -b_safe (MOBIL's criterion), and the
    ego's own a~_c >= -b_safe_ego (pass +inf to leave the ego unchecked, as MOBIL does).
    b_safe, b_safe_ego [m/s2] are magnitudes; v0, v0_f: the desired speeds [m/s] of the
    ego and of the follower. The follower's gain a~_n - a_n is computed only when
    ``polite`` and the change is safe (else 0).
    """
    gap_front = xl - length - x
    gap_back = x - length - xf
    a_c_new = idm_accel(gap_front, v, vl, v0, T, a, b, delta, s0)
    a_n_new = idm_accel(gap_back, vf, v, v0_f, T, a, b, delta, s0)
    safe = (gap_front > 0.0 and gap_back > 0.0 and a_n_new >= -b_safe
            and a_c_new >= -b_safe_ego)
    if not (polite and safe):
        return a_c_new, 0.0, safe
    a_n = idm_accel(xl - length - xf, vf, vl, v0_f, T, a, b, delta, s0)
    return a_c_new, a_n_new - a_n, safe


@njit(cache=True, inline="always")
def local_incentive(v, lane, target, a_c, d_old, v_lead, a_c_new, d_new, vl, ls, w):
    """The symmetric MOBIL gain lambda_s (a~_c - a_c) + lambda_p ((a~_n - a_n) + (a~_o -
    a_o)) [m/s2] (the paper's model, ``mobil``; arguments: controller.models)."""
    return ls * (a_c_new - a_c) + w[W_LAMBDA_P] * (d_new + d_old)

