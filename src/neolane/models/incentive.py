"""The generalised lane-change incentive of one vehicle towards one adjacent lane.

lambda_s' * g_ego + lambda_p * g_neighbors + lambda_d * g_downstream + lambda_m * g_mandatory,
with lambda_s' annealed for routed vehicles and the mandatory virtual vehicles realigned
to the jam tail for NEO CAVs (docs/model.md). A pure function of scalars and tuples of
scalars, so that the engine and any other backend call the same compiled code.

Tuples (all floats):
- idm = (v0, T, a, b, delta, s0), the paper's IDM table;
- road = (veh_len, b_safe, b_safe_ego, ramp_pos, anneal_distance, x_safe, target_lane);
- weights = (lambda_s, lambda_p, lambda_d, lambda_m, realign);
- bc = (valid, x_head, x_tail, v_avg_old, v_avg_new, v_avg_incident, v_avg_adjacent): the
  broadcast, with the average speeds of the current lane, the target lane, the incident
  lane and the lane next to it (the overtaking lane).
"""

import math

from numba import njit

from neolane.codes import REASON_DOWNSTREAM, REASON_MANDATORY, REASON_SPEED
from neolane.models.mobil import target_lane_terms
from neolane.models.neo import (
    anneal_factor, downstream_gain, intersection_point, mandatory_gain, mandatory_headway,
    realigned_headway,
)

@njit(cache=True, inline="always")
def lane_change_incentive(x, v, lane, target, a_c, d_old, xl, vl, xf, vf, routed, weights,
                          bc, road, idm):
    """(incentive [m/s2], safe, reason) of the ego at x [m], v [m/s] in ``lane`` changing
    to ``target``. a_c, d_old: current-lane terms (mobil.current_lane_terms, polite when
    lambda_p != 0); (xl, vl), (xf, vf): leader and follower in the target lane (+inf /
    -inf when missing); routed: heading for the off-ramp."""
    v0, T, a, b, delta, s0 = idm
    veh_len, b_safe, b_safe_ego, ramp_pos, anneal, x_safe, target_lane = road
    ls, lp, ld, lm, realign = weights
    valid, x_head, x_tail, v_old, v_new, v_inc, v_adj = bc
    a_c_new, d_new, safe = target_lane_terms(x, v, xl, vl, xf, vf, veh_len, b_safe, b_safe_ego,
                                             v0, T, a, b, delta, s0, lp != 0.0)
    if not safe:
        return -math.inf, False, REASON_SPEED
    term_m = 0.0
    if routed:
        ls *= anneal_factor(x, ramp_pos, anneal)
        h_old = mandatory_headway(x, lane, target_lane, ramp_pos, x_safe)
        h_new = mandatory_headway(x, target, target_lane, ramp_pos, x_safe)
        behind_queue = x < x_tail or (lane == target_lane and x < x_head)
        if realign != 0.0 and valid != 0.0 and behind_queue and x_head < ramp_pos:
            x_int = intersection_point(x, x_head, v_inc, v_adj)
            h_old = realigned_headway(h_old, ramp_pos, x_tail, x_int, x_safe, ramp_pos)
            h_new = realigned_headway(h_new, ramp_pos, x_tail, x_int, x_safe, ramp_pos)
        term_m = lm * mandatory_gain(h_old, h_new, v, v0, T, a, b, delta, s0)
    term_s = ls * (a_c_new - a_c) + lp * (d_new + d_old)
    term_d = 0.0
    if ld > 0.0 and valid != 0.0:
        term_d = ld * downstream_gain(x, v, x_tail, v_old, v_new, v0, T, a, b, delta, s0)
    reason = REASON_SPEED
    if abs(term_m) > abs(term_s) and abs(term_m) >= abs(term_d):
        reason = REASON_MANDATORY
    elif abs(term_d) > abs(term_s):
        reason = REASON_DOWNSTREAM
    return term_s + term_m + term_d, True, reason
