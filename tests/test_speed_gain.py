"""The accumulated speed gain (``lc.speed_gain_threshold``, controller.phase.wish_hold):
a change other than a keep-right or a strategic one is made once the relative gain
dt * g * 1 s / max(v, 10 m/s), summed over the decisions in its direction, reaches the
threshold [s] (SUMO LC2013's speed-gain probability, threshold 0.2); the sum decays by half
per second while no direction is wanted, restarts when the direction flips, and is spent
by a change. The counts of decisions are worked out by hand below."""

import numpy as np
import pytest

from neolane.controller.phase import wish_hold
from neolane.controller.record import class_row
from neolane.settings import LaneChangeParams, Weights

THRESHOLD = LaneChangeParams().threshold  # 0.1 m/s2
DT = 0.25
# no persistence, LC2013's threshold 0.2 s, the step, the decay per step
HOLD = (0.0, 0.2, DT, 0.5 ** DT)


def weights(**kw):
    return tuple(class_row(Weights(**kw)))


def decisions_until_change(w, direction, g, v, strategic=False, wish=None, t0=0.0,
                           limit=200, hold=HOLD):
    """Decide at t0, t0 + dt, ... with the same wanted direction and incentive until the
    change is allowed; returns how many decisions that took (the last included)."""
    wish = np.zeros((1, 3)) if wish is None else wish
    for k in range(1, limit + 1):
        if wish_hold(wish, 0, direction, g, THRESHOLD, w, t0 + (k - 1) * DT, hold, v,
                     strategic) == direction:
            return k
    return None


@pytest.mark.parametrize("g, v, steps", [
    (1.0, 20.0, 16),  # 0.25 * 1.0 / 20 = 0.0125 per decision: 0.2 / 0.0125 = 16
    (1.0, 5.0, 8),    # below 10 m/s the gain is divided by 10 m/s: 0.025 per decision
    (4.0, 20.0, 4),   # a large gain is quick: 0.05 per decision
    (0.5, 25.0, 40),  # a small gain at speed takes 10 s
])
def test_a_change_waits_until_its_gain_has_accumulated(g, v, steps):
    assert decisions_until_change(weights(), +1, g, v) == steps
    assert decisions_until_change(weights(), -1, g, v) == steps  # the same to the right


def test_strategic_changes_and_a_zero_threshold_do_not_wait():
    assert decisions_until_change(weights(), +1, 0.3, 20.0, strategic=True) == 1
    assert decisions_until_change(weights(), +1, 0.3, 20.0, hold=(0.0, 0.0, DT, 0.5 ** DT)) == 1


def test_the_gain_decays_by_half_per_second_without_a_wanted_direction():
    w = weights()
    wish = np.zeros((1, 3))
    for k in range(8):  # 8 of the 16 decisions at 1 m/s2, 20 m/s: 0.1 s accumulated
        assert wish_hold(wish, 0, +1, 1.0, THRESHOLD, w, k * DT, HOLD, 20.0, False) == 0
    assert wish[0, 2] == pytest.approx(0.1)
    for k in range(4):  # one second with no direction wanted: halved
        assert wish_hold(wish, 0, 0, THRESHOLD, THRESHOLD, w, 2.0 + k * DT, HOLD, 20.0,
                         False) == 0
    assert wish[0, 2] == pytest.approx(0.05)
    # 0.15 s are still missing: 12 more decisions
    assert decisions_until_change(w, +1, 1.0, 20.0, wish=wish, t0=3.0) == 12


def test_a_flip_of_direction_restarts_the_sum_and_a_change_spends_it():
    w = weights()
    wish = np.zeros((1, 3))
    for k in range(10):
        wish_hold(wish, 0, +1, 1.0, THRESHOLD, w, k * DT, HOLD, 20.0, False)
    assert wish[0, 2] == pytest.approx(0.125)
    # to the right now: the left gain is dropped, 16 decisions from zero
    assert decisions_until_change(w, -1, 1.0, 20.0, wish=wish, t0=2.5) == 16
    assert wish[0, 2] == 0.0  # spent by the change


def test_a_keep_right_change_waits_its_dwell_only():
    w = weights(lc_model="mobil-keep-right", keep_right_time=2.0)
    bias = Weights().bias_right
    g = THRESHOLD + bias - 0.01  # above the threshold only thanks to the bias
    # 2 s of dwell: allowed at the decision at t = 2 s, the 9th; no gain is needed
    assert decisions_until_change(w, -1, g, 20.0) == 9
    # a change to the right that is worth it without the bias accumulates like any other
    assert decisions_until_change(w, -1, 1.0, 20.0) == 16
