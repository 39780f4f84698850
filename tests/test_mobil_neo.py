"""MOBIL and NEO terms on hand-built neighbourhoods, with hand-computed values."""

import math

import pytest
from helpers import idm

from neolane.controller import neo
from neolane.controller.mobil import current_lane_terms, target_lane_terms

P = (20.0, 1.2, 1.5, 2.0, 4.0, 2.0)  # v0, T, a, b, delta, s0
PF = (P[0], *P)  # v0 of the ego, v0 of the follower, T, a, b, delta, s0
L = 5.0
INF = math.inf


def test_current_lane_terms_values():
    # ego at 100 m, 15 m/s; leader at 140 m, 10 m/s; old follower at 70 m, 18 m/s
    a_c, d_old = current_lane_terms(100.0, 15.0, 140.0, 10.0, 70.0, 18.0, L, *PF, True)
    assert a_c == pytest.approx(idm(35.0, 15.0, 10.0), abs=1e-12)
    assert d_old == pytest.approx(idm(65.0, 18.0, 10.0) - idm(25.0, 18.0, 15.0), abs=1e-12)


def test_missing_neighbours_give_free_road_and_zero_follower_gain():
    a_c, d_old = current_lane_terms(100.0, 10.0, INF, 0.0, -INF, 0.0, L, *PF, True)
    assert a_c == pytest.approx(1.5 * (1 - 0.5 ** 4), abs=1e-12)
    assert d_old == 0.0
    a_new, d_new, safe = target_lane_terms(100.0, 10.0, INF, 0.0, -INF, 0.0, L, 4.0, INF, *PF, True)
    assert (a_new, d_new, safe) == (pytest.approx(1.40625), 0.0, True)


def test_without_politeness_the_follower_gains_are_zero_and_the_rest_unchanged():
    ego = (100.0, 15.0, 140.0, 10.0, 70.0, 18.0, L, *PF)
    a_c, d_old = current_lane_terms(*ego, True)
    assert current_lane_terms(*ego, False) == (a_c, 0.0) and d_old != 0.0
    tgt = (100.0, 20.0, INF, 0.0, 30.0, 20.0, L, 4.0, INF, *PF)
    a_new, d_new, safe = target_lane_terms(*tgt, True)
    assert target_lane_terms(*tgt, False) == (a_new, 0.0, safe) and d_new != 0.0
    unsafe = (100.0, 20.0, INF, 0.0, 90.0, 20.0, L, 4.0, INF, *PF)
    assert target_lane_terms(*unsafe, True)[1:] == (0.0, False)


def test_new_follower_forced_to_brake_hard_is_unsafe():
    # follower 5 m behind the ego's rear at the same 20 m/s: a~_n = -1.5 (26/5)^2 = -40.6
    _, _, safe = target_lane_terms(100.0, 20.0, INF, 0.0, 90.0, 20.0, L, 4.0, INF, *PF, True)
    assert not safe
    # 65 m behind: a~_n = -1.5 (26/65)^2 = -0.24 >= -4: safe
    _, d_new, safe = target_lane_terms(100.0, 20.0, INF, 0.0, 30.0, 20.0, L, 4.0, INF, *PF, True)
    assert safe
    assert d_new == pytest.approx(-1.5 * (26 / 65) ** 2 - 0.0, abs=1e-12)


def test_overlap_with_a_new_neighbour_is_unsafe():
    # a leader at 104 m has its rear at 99 m, behind the ego's front at 100 m: overlap
    _, _, safe = target_lane_terms(100.0, 0.0, 104.0, 0.0, -INF, 0.0, L, 4.0, INF, *PF, True)
    assert not safe


def test_ego_forced_to_brake_hard_is_unsafe_only_with_the_ego_check():
    # cutting in 10 m behind a stopped leader at 20 m/s: MOBIL checks only the follower
    a_new, _, safe = target_lane_terms(100.0, 20.0, 115.0, 0.0, -INF, 0.0, L, 4.0, INF, *PF, True)
    assert safe and a_new < -4.0
    _, _, safe = target_lane_terms(100.0, 20.0, 115.0, 0.0, -INF, 0.0, L, 4.0, 4.0, *PF, True)
    assert not safe


def test_downstream_gain_value_and_zero_past_the_tail():
    g = neo.downstream_gain(500.0, 20.0, 1200.0, 2.0, 18.0, *P)
    assert g == pytest.approx(idm(700.0, 20.0, 18.0) - idm(700.0, 20.0, 2.0), abs=1e-12)
    assert g > 0
    assert neo.downstream_gain(1200.0, 20.0, 1200.0, 2.0, 18.0, *P) == 0.0
    assert neo.downstream_gain(1300.0, 20.0, 1200.0, 2.0, 18.0, *P) == 0.0


@pytest.mark.parametrize("lane,expected", [(0, INF), (1, 1900.0 - 400.0), (2, 1500.0 - 100.0),
                                           (3, 1500.0 - 200.0)])
def test_mandatory_headway_per_lane_offset(lane, expected):
    assert neo.mandatory_headway(400.0, lane, 0, 1900.0, 100.0) == expected


def test_mandatory_gain_pulls_towards_the_target_lane():
    h1 = neo.mandatory_headway(1500.0, 1, 0, 1900.0, 100.0)  # 400 m
    g = neo.mandatory_gain(h1, INF, 20.0, *P)
    assert g == pytest.approx(1.5 * (1 - 1) - idm(400.0, 20.0, 0.0), abs=1e-12)
    assert g > 0


def test_intersection_point():
    # head at 1000 m moving 5 m/s, adjacent lane 15 m/s, ego at 600 m:
    # passes after 400 / 10 = 40 s at 600 + 15 * 40 = 1200 m
    assert neo.intersection_point(600.0, 1000.0, 5.0, 15.0) == pytest.approx(1200.0)
    assert neo.intersection_point(600.0, 1000.0, 15.0, 15.0) == INF
    assert neo.intersection_point(600.0, 1000.0, 15.0, 10.0) == INF


def test_realignment_both_branches():
    h = 1900.0 - 600.0  # lane 1 at 600 m
    # x_int + x_safe = 1200 + 100 <= 1900: overtaking possible, keep h
    assert neo.realigned_headway(h, 1900.0, 800.0, 1200.0, 100.0, 1900.0) == h
    # x_int + x_safe = 1850 + 100 > 1900: realign to the tail at 800 m: h' = 800 - 600
    assert neo.realigned_headway(h, 1900.0, 800.0, 1850.0, 100.0, 1900.0) == pytest.approx(200.0)
    assert neo.realigned_headway(INF, 1900.0, 800.0, 1850.0, 100.0, 1900.0) == INF


@pytest.mark.parametrize("x,expected", [(0.0, 1.0), (900.0, 1.0), (1400.0, 0.5), (1900.0, 0.0),
                                        (1950.0, 0.0)])
def test_anneal_factor(x, expected):
    assert neo.anneal_factor(x, 1900.0, 1000.0) == pytest.approx(expected)
