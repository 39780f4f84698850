"""Derived metrics of a run from the engine's raw accumulators, and summaries over seeds.

Definitions (docs/model.md, "Metrics"): average speed is the mean over vehicle-steps of the
speed at the end of each step, incident vehicle excluded; failure rate is failures /
(failures + ramp exits); flows are per hour of simulated time. Travel times are those of the
trips completed (road end or off-ramp) by the end of the run, from the insertion to the exit
step [s]; delay = travel time - free-flow time (road length / v0, or ramp position / v0 for
an off-ramp exit); travel_time_p50 / _p90 are exact order-statistic quantiles of the run's
travel times (linear interpolation at rank q (n - 1), resolution dt: layout.TRIP_QUANTILES).
"""

from __future__ import annotations

import math

import numpy as np

from neolane import layout as L

CLASS_NAMES = ("all", "human", "cav")
"""Metric groups: every counted vehicle, humans, CAVs."""

PER_CLASS = ("avg_speed", "entered", "exited", "exited_ramp", "outflow", "lane_changes",
             "routed", "failures", "unresolved", "failure_rate", "failure_rate_unresolved",
             "veh_km", "lc_per_veh_km", "lc_per_vehicle", "reversed_share",
             "reversed_10s_share", "early_lc_per_vehicle", "time_below_2ms", "trips",
             "travel_time", "delay", "travel_time_p50", "travel_time_p90")
"""Metrics reported for each of CLASS_NAMES (docs/model.md, "Metrics")."""

PER_RUN = ("realised_inflow", "waiting", "duration", "drain_time", "guard_activations",
           "reduced_insertions")
"""Run-level metrics: realised inflow [veh/h/lane], waiting demand [veh], simulated time
[s], time simulated after it to resolve routed vehicles [s], overlap-guard activations,
insertions below v0."""

UNITS = {"avg_speed": "m/s", "outflow": "veh/h", "realised_inflow": "veh/h/lane",
         "duration": "s", "drain_time": "s", "failure_rate": "-",
         "failure_rate_unresolved": "-", "veh_km": "km", "lc_per_veh_km": "1/km",
         "reversed_share": "-", "reversed_10s_share": "-", "time_below_2ms": "s/veh",
         "trips": "veh", "travel_time": "s", "delay": "s", "travel_time_p50": "s",
         "travel_time_p90": "s"}


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else math.nan


def run_metrics(raw: np.ndarray, n_lanes: int) -> dict:
    """Flat dict ``{metric_class: value}`` (e.g. ``avg_speed_cav``) of one run's raw row."""
    t_end = raw[L.T_END]
    groups = {"human": [L.HUMAN], "cav": [L.CAV], "all": [L.HUMAN, L.CAV]}
    m = {}
    for name, classes in groups.items():
        col = lambda k: sum(raw[c * L.N_PER_CLASS + k] for c in classes)  # noqa: E731
        exited_end, exited_ramp = col(L.EXITED_END), col(L.EXITED_RAMP)
        failures = col(L.FAILURES)
        m[f"avg_speed_{name}"] = _ratio(col(L.SPEED_SUM), col(L.VEH_STEPS))
        m[f"entered_{name}"] = col(L.ENTERED)
        m[f"exited_{name}"] = exited_end + exited_ramp
        m[f"exited_ramp_{name}"] = exited_ramp
        m[f"outflow_{name}"] = _ratio(exited_end + exited_ramp, t_end) * 3600.0
        m[f"lane_changes_{name}"] = col(L.LANE_CHANGES)
        m[f"routed_{name}"] = col(L.ROUTED)
        m[f"failures_{name}"] = failures
        routed = col(L.ROUTED)
        unresolved = routed - failures - exited_ramp
        m[f"unresolved_{name}"] = unresolved
        m[f"failure_rate_{name}"] = _ratio(failures, failures + exited_ramp)
        m[f"failure_rate_unresolved_{name}"] = _ratio(failures + unresolved, routed)
        changes, entered = col(L.LANE_CHANGES), col(L.ENTERED)
        km = col(L.DISTANCE) / 1000.0
        m[f"veh_km_{name}"] = km
        m[f"lc_per_veh_km_{name}"] = _ratio(changes, km)
        m[f"lc_per_vehicle_{name}"] = _ratio(changes, entered)
        m[f"reversed_share_{name}"] = _ratio(col(L.REVERSED), changes)
        m[f"reversed_10s_share_{name}"] = _ratio(col(L.REVERSED_QUICK), changes)
        m[f"early_lc_per_vehicle_{name}"] = _ratio(col(L.EARLY_CHANGES), entered)
        m[f"time_below_2ms_{name}"] = _ratio(col(L.SLOW_TIME), entered)
        trips = col(L.TRIPS)
        m[f"trips_{name}"] = trips
        m[f"travel_time_{name}"] = _ratio(col(L.TT_SUM), trips)
        m[f"delay_{name}"] = _ratio(col(L.DELAY_SUM), trips)
        q50, q90 = ((L.TT_P50_ALL, L.TT_P90_ALL) if name == "all" else
                    (classes[0] * L.N_PER_CLASS + L.TT_P50, classes[0] * L.N_PER_CLASS + L.TT_P90))
        m[f"travel_time_p50_{name}"] = raw[q50] if trips > 0 else math.nan
        m[f"travel_time_p90_{name}"] = raw[q90] if trips > 0 else math.nan
    m["realised_inflow"] = _ratio(m["entered_all"], t_end) * 3600.0 / n_lanes
    m["waiting"] = raw[L.WAITING]
    m["duration"] = t_end
    m["drain_time"] = raw[L.T_DRAIN]
    m["guard_activations"] = raw[L.GUARD]
    m["reduced_insertions"] = raw[L.REDUCED_INSERT]
    return m


def metric_names() -> list[str]:
    """All keys of :func:`run_metrics`, in report order."""
    return [f"{m}_{c}" for m in PER_CLASS for c in CLASS_NAMES] + list(PER_RUN)


_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
         2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
         2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t_quantile_975(df: int) -> float:
    """Two-sided 95% Student-t quantile t_{0.975, df} (table to 30, Cornish-Fisher beyond)."""
    if df < 1:
        return math.nan
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df ** 2)


def mean_ci(values) -> tuple[float, float, float, int]:
    """(mean, low, high, n) with the 95% t-interval over the finite values."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    n = a.size
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    mean = float(a.mean())
    if n == 1:
        return mean, math.nan, math.nan, 1
    half = t_quantile_975(n - 1) * float(a.std(ddof=1)) / math.sqrt(n)
    return mean, mean - half, mean + half, n


def summarise(runs: list[dict]) -> dict:
    """``{metric: {"mean", "low", "high", "n"}}`` over a list of :func:`run_metrics` dicts."""
    out = {}
    for key in metric_names():
        mean, low, high, n = mean_ci([r[key] for r in runs])
        out[key] = {"mean": mean, "low": low, "high": high, "n": n}
    return out
