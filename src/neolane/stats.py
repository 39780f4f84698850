"""Confidence intervals over seeds: the t-interval for means (scipy), the percentile
bootstrap for non-negative quantities, and the Wilson score interval for proportions.

Seeds are the independent replicates: the vehicles of one run interact (one jam makes
several failures), so every interval is over seeds, and the Wilson interval of a pooled
proportion uses the effective sample size of the seed-clustered counts (docs/model.md,
"Statistics"). The interval functions drop non-finite values and return an
:class:`Interval`.
scipy is imported inside the functions, never at ``import neolane``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

LEVEL = 0.95
"""Confidence level of every interval."""

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
"""Percentile bootstrap: resamples and the fixed seed of its generator (same data, same
interval)."""

BOOTSTRAP_MAX_N = 10_000
"""Above this many values the bootstrap is replaced by the t-interval clipped to the data's
range [min, max] (the central limit theorem holds there, and 2000 resamples of n values would
dominate the time of a summary)."""


class Interval(NamedTuple):
    """A mean (or pooled proportion) with its interval [low, high] and n, the number of
    seeds it is over (low = high = NaN when n < 2, except for proportions)."""

    mean: float
    low: float
    high: float
    n: int


_NONE = Interval(math.nan, math.nan, math.nan, 0)


def _finite(values) -> np.ndarray:
    a = np.asarray(values, dtype=float).ravel()
    return a[np.isfinite(a)]


def t_quantile(df: float, level: float = LEVEL) -> float:
    """Two-sided Student-t quantile t_{(1+level)/2, df} (df = inf: the normal one); NaN for
    df < 1. scipy.special.stdtrit is what scipy.stats.t.ppf evaluates; importing
    scipy.special alone takes a third of the time of scipy.stats."""
    from scipy import special

    return float(special.stdtrit(df, 0.5 + level / 2)) if df >= 1 else math.nan


def t_interval(values, level: float = LEVEL) -> Interval:
    """Mean with the t-interval mean -/+ t_{(1+level)/2, n-1} s / sqrt(n) (unbounded
    quantities: speeds, paired gains)."""
    a = _finite(values)
    n = a.size
    if n == 0:
        return _NONE
    mean = float(a.mean())
    if n == 1:
        return Interval(mean, math.nan, math.nan, 1)
    half = t_quantile(n - 1, level) * float(a.std(ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def bootstrap_interval(values, level: float = LEVEL, resamples: int = BOOTSTRAP_RESAMPLES,
                       seed: int = BOOTSTRAP_SEED) -> Interval:
    """Mean with the percentile bootstrap interval over the values (non-negative counts
    and rates): the (1 -/+ level)/2 quantiles of the means of ``resamples`` resamples with
    replacement (Efron & Tibshirani 1993, ch. 13; what ``scipy.stats.bootstrap(...,
    method="percentile")`` computes, without its per-call overhead: a summary has ~50 of
    them). Inside [min, max] of the data, reproducible with ``seed``."""
    a = _finite(values)
    n = a.size
    if n < 2:
        return t_interval(a, level)
    mean, lo, hi = float(a.mean()), float(a.min()), float(a.max())
    if lo == hi:
        return Interval(mean, lo, hi, n)
    if n > BOOTSTRAP_MAX_N:
        t = t_interval(a, level)
        return Interval(mean, max(t.low, lo), min(t.high, hi), n)
    rng = np.random.default_rng(seed)
    means = np.empty(resamples)
    chunk = max(1, 1_000_000 // n)  # resamples per draw: bounded memory
    for start in range(0, resamples, chunk):
        k = min(chunk, resamples - start)
        means[start:start + k] = a[rng.integers(0, n, size=(k, n))].mean(axis=1)
    low, high = np.quantile(means, [0.5 - level / 2, 0.5 + level / 2])
    return Interval(mean, float(low), float(high), n)


def wilson(successes: float, trials: float, level: float = LEVEL) -> tuple[float, float]:
    """Wilson score interval of a proportion successes / trials (trials > 0; both may be
    non-integer effective counts): always inside [0, 1]."""
    if trials <= 0:
        return math.nan, math.nan
    z = t_quantile(math.inf, level)
    p = successes / trials
    if not -1e-12 <= p <= 1 + 1e-12:
        raise ValueError(f"successes: must be in [0, trials = {trials:g}], got {successes:g}")
    p = min(max(p, 0.0), 1.0)  # rounding of effective counts
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z / (1 + z * z / trials) * math.sqrt(p * (1 - p) / trials
                                                + z * z / (4 * trials * trials))
    low = 0.0 if p <= 0 else max(0.0, centre - half)  # exact bounds at 0/n and n/n
    high = 1.0 if p >= 1 else min(1.0, centre + half)
    return low, high


def pooled_proportion(successes, trials, level: float = LEVEL) -> Interval:
    """Pooled proportion sum(successes) / sum(trials) over seeds (one entry per seed) with
    the Wilson interval at the effective sample size of the seed-clustered counts.

    Effective size (Korn & Graubard 1998): n_eff = min(N, p (1 - p) / v) (z / t_{m-1})^2,
    with N = sum(trials), v the linearised variance of the ratio over the m seeds with
    trials, v = m / (m - 1) sum (s_i - p t_i)^2 / N^2, and the factor (z / t_{m-1})^2 for
    the few degrees of freedom of m seeds. Where v = 0 (every seed has the same proportion,
    e.g. p = 0) the design effect cannot be estimated and N is used; with m = 1 plain
    Wilson on N trials. ``n`` is m.
    """
    s = np.asarray(successes, dtype=float).ravel()
    t = np.asarray(trials, dtype=float).ravel()
    keep = np.isfinite(s) & np.isfinite(t) & (t > 0)
    s, t = s[keep], t[keep]
    m, total = s.size, float(t.sum())
    if m == 0:
        return _NONE
    p = float(s.sum()) / total
    n_eff = total
    if m > 1:
        var = m / (m - 1) * float(np.sum((s - p * t) ** 2)) / total ** 2
        if var > 0 and 0 < p < 1:
            n_eff = min(total, p * (1 - p) / var)
        n_eff *= (t_quantile(math.inf, level) / t_quantile(m - 1, level)) ** 2
    low, high = wilson(p * n_eff, n_eff, level)
    return Interval(p, low, high, m)
