"""Counter-based Gaussian noise: the same draw for the same (seed, stream, i, k).

A draw depends only on its key, never on how many draws came before, so a vehicle's
noise does not change when other vehicles change lanes, runs are reproducible whatever
the thread schedule, and the reference stepper reproduces the engine's noise exactly.

(seed, stream, i) is hashed once into a 64-bit stream key; draw k of a stream is the
SplitMix64 output for that key, mix(key + (k + 1) * GAMMA) (Steele, Lea, Flood 2014),
turned into a standard normal by the ziggurat method (Marsaglia, Tsang 2000; 256 layers,
layer and sign taken from bits independent of the uniform, Doornik 2005). About 99% of
draws cost that one hash, a multiply and a comparison; the others (wedges, and the tail
beyond R) draw more uniforms by hashing on, h -> mix(h + GAMMA). A uniform draw in
[0, 1) (uniform) is the top 53 bits of that same first hash.
"""

import math

import numpy as np
from numba import njit

STREAM_ACCEL = 1
"""Key stream of the acceleration noise: i = vehicle id, k = step index."""
STREAM_DETECTION = 2
"""Key stream of the broadcast noise: i = quantity index, k = broadcast update index."""
STREAM_V2X = 3
"""Key stream of the V2X reception draws (controller.reception): i = vehicle id, k = 64 *
update number + draw index."""

_MASK = 0xFFFFFFFFFFFFFFFF
_TWO_POW_M53 = 2.0 ** -53
_GAMMA = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB

ZIG_R = 3.6541528853610088
"""Start of the ziggurat's tail (256 layers) [-]."""
ZIG_AREA = 4.92867323399e-3
"""Area of each ziggurat layer under exp(-x^2 / 2) [-]."""


def _ziggurat_tables(r: float, area: float, n: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Layer edges X[0..n] (X[0] = area / f(r), the base layer's width, X[1] = r, ...,
    X[n] = 0) and f(X) for f(x) = exp(-x^2 / 2); layer i spans heights f(X[i])..f(X[i+1])
    with width X[i] and area ``area``."""
    x = np.zeros(n + 1)
    x[0] = area / math.exp(-0.5 * r * r)
    x[1] = r
    for i in range(1, n - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(area / x[i] + math.exp(-0.5 * x[i] * x[i])))
    return x, np.exp(-0.5 * x * x)


ZIG_X, ZIG_F = _ziggurat_tables(ZIG_R, ZIG_AREA)
_ZIG_X_PY, _ZIG_F_PY = ZIG_X.tolist(), ZIG_F.tolist()  # Python floats: fast scalar arithmetic


def _mix_py(z: int) -> int:
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def stream_key_py(seed: int, stream: int, i: int) -> int:
    """64-bit key of the noise stream (seed, stream, i) (plain Python)."""
    return _mix_py((_mix_py((seed * _GAMMA + stream) & _MASK) + i * _GAMMA) & _MASK)


def normal_at_py(key: int, k: int) -> float:
    """Draw k of the stream with this key, standard normal (plain Python)."""
    h = _mix_py((key + (k + 1) * _GAMMA) & _MASK)
    while True:
        layer = h & 255
        x = (h >> 11) * _TWO_POW_M53 * _ZIG_X_PY[layer]
        sign = -1.0 if (h >> 8) & 1 else 1.0
        if x < _ZIG_X_PY[layer + 1]:
            return sign * x
        h = _mix_py((h + _GAMMA) & _MASK)
        if layer == 0:
            while True:  # the tail beyond R (Marsaglia 1964)
                h2 = _mix_py((h + _GAMMA) & _MASK)
                xt = -math.log(((h >> 11) + 1) * _TWO_POW_M53) / ZIG_R
                yt = -math.log(((h2 >> 11) + 1) * _TWO_POW_M53)
                h = _mix_py((h2 + _GAMMA) & _MASK)
                if 2.0 * yt > xt * xt:
                    return sign * (ZIG_R + xt)
        f_lo, f_hi = _ZIG_F_PY[layer], _ZIG_F_PY[layer + 1]
        y = f_lo + (h >> 11) * _TWO_POW_M53 * (f_hi - f_lo)
        if y < math.exp(-0.5 * x * x):
            return sign * x
        h = _mix_py((h + _GAMMA) & _MASK)


def uniform_py(seed: int, stream: int, i: int, k: int) -> float:
    """Uniform draw in [0, 1) for a key: the top 53 bits of draw k's hash (plain Python)."""
    return (_mix_py((stream_key_py(seed, stream, i) + (k + 1) * _GAMMA) & _MASK) >> 11) \
        * _TWO_POW_M53


def normal_py(seed: int, stream: int, i: int, k: int) -> float:
    """Standard normal draw for a key (plain Python, used by the reference stepper)."""
    return normal_at_py(stream_key_py(seed, stream, i), k)


_U_GAMMA = np.uint64(_GAMMA)
_U_M1 = np.uint64(_M1)
_U_M2 = np.uint64(_M2)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_S8 = np.uint64(8)
_ONE = np.uint64(1)
_LAYER_BITS = np.uint64(255)


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _U_M1
    z = (z ^ (z >> _S27)) * _U_M2
    return z ^ (z >> _S31)


@njit(cache=True)
def stream_key(seed, stream, i):
    """64-bit key (uint64) of the noise stream (seed, stream, i) (compiled)."""
    return _mix(_mix(np.uint64(seed) * _U_GAMMA + np.uint64(stream)) + np.uint64(i) * _U_GAMMA)


@njit(cache=True, inline="always")
def _box(h):
    """(layer, x, sign) of the ziggurat's try with hash h (uint64)."""
    layer = np.int64(h & _LAYER_BITS)
    x = np.float64(h >> _S11) * _TWO_POW_M53 * ZIG_X[layer]
    sign = -1.0 if (h >> _S8) & _ONE else 1.0
    return layer, x, sign


@njit(cache=True, inline="always")
def normal_at(key, k):
    """Draw k of the stream with this key, standard normal (compiled; equal to
    :func:`normal_at_py`). Its first try, accepted for 98.6% of the draws, is inlined into
    the caller; the rest is a call (_draw_from). Called for every draw, it cost the
    engine's move loop 3-6% of its throughput (docs/performance.md, section 0g)."""
    h = _mix(key + (np.uint64(k) + _ONE) * _U_GAMMA)
    layer, x, sign = _box(h)
    if x < ZIG_X[layer + 1]:
        return sign * x
    return _draw_from(h)


@njit(cache=True)
def _draw_from(h):
    """normal_at's draw from its try with hash h on (that try included)."""
    while True:
        layer, x, sign = _box(h)
        if x < ZIG_X[layer + 1]:
            return sign * x
        h = _mix(h + _U_GAMMA)
        if layer == 0:
            while True:  # the tail beyond R (Marsaglia 1964)
                h2 = _mix(h + _U_GAMMA)
                xt = -math.log(np.float64((h >> _S11) + _ONE) * _TWO_POW_M53) / ZIG_R
                yt = -math.log(np.float64((h2 >> _S11) + _ONE) * _TWO_POW_M53)
                h = _mix(h2 + _U_GAMMA)
                if 2.0 * yt > xt * xt:
                    return sign * (ZIG_R + xt)
        y = ZIG_F[layer] + np.float64(h >> _S11) * _TWO_POW_M53 * (ZIG_F[layer + 1]
                                                                   - ZIG_F[layer])
        if y < math.exp(-0.5 * x * x):
            return sign * x
        h = _mix(h + _U_GAMMA)


@njit(cache=True)
def normal(seed, stream, i, k):
    """Standard normal draw for a key (compiled; equal to :func:`normal_py`)."""
    return normal_at(stream_key(seed, stream, i), k)


@njit(cache=True)
def uniform(seed, stream, i, k):
    """Uniform draw in [0, 1) for a key (compiled; equal to :func:`uniform_py`)."""
    h = _mix(stream_key(seed, stream, i) + (np.uint64(k) + _ONE) * _U_GAMMA)
    return np.float64(h >> _S11) * _TWO_POW_M53
