"""Counter-based Gaussian noise: the same draw for the same (seed, stream, i, k).

A draw depends only on its key, never on how many draws came before, so a vehicle's
noise does not change when other vehicles change lanes, runs are reproducible whatever
the thread schedule, and the reference stepper reproduces the engine's noise exactly.
The mixer is SplitMix64's finaliser (Steele, Lea, Flood 2014).
"""

import math

import numpy as np
from numba import njit

STREAM_ACCEL = 1
"""Key stream of the acceleration noise: i = vehicle id, k = step index."""
STREAM_DETECTION = 2
"""Key stream of the broadcast noise: i = quantity index, k = broadcast update index."""

_MASK = 0xFFFFFFFFFFFFFFFF
_TWO_POW_M53 = 2.0 ** -53
_TWO_PI = 2.0 * math.pi
_GAMMA = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB


def _mix_py(z: int) -> int:
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def normal_py(seed: int, stream: int, i: int, k: int) -> float:
    """Standard normal draw for a key (plain Python, used by the reference stepper)."""
    h = _mix_py((seed * _GAMMA + stream) & _MASK)
    h = _mix_py((h + i * _GAMMA) & _MASK)
    h = _mix_py((h + k) & _MASK)
    h2 = _mix_py((h + _GAMMA) & _MASK)
    u1 = ((h >> 11) + 1) * _TWO_POW_M53
    u2 = (h2 >> 11) * _TWO_POW_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


_U_GAMMA = np.uint64(_GAMMA)
_U_M1 = np.uint64(_M1)
_U_M2 = np.uint64(_M2)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _U_M1
    z = (z ^ (z >> _S27)) * _U_M2
    return z ^ (z >> _S31)


@njit(cache=True)
def normal(seed, stream, i, k):
    """Standard normal draw for a key (compiled; equal to :func:`normal_py`)."""
    h = _mix(np.uint64(seed) * _U_GAMMA + np.uint64(stream))
    h = _mix(h + np.uint64(i) * _U_GAMMA)
    h = _mix(h + np.uint64(k))
    h2 = _mix(h + _U_GAMMA)
    u1 = np.float64((h >> _S11) + _ONE) * _TWO_POW_M53
    u2 = np.float64(h2 >> _S11) * _TWO_POW_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)
