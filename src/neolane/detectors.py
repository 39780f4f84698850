"""Virtual loop detectors: their setup and the time-series table of a recorded run.

A detector at position x_d [m] in a lane counts every vehicle whose front bumper passes
x_d in a step (x < x_d <= x', the incident vehicle included), in the aggregation interval
of its crossing time, with the step's mean speed (x' - x) / dt [m/s] as its spot speed
(``engine.kernel.simulate_run``), and the time it is occupied (a vehicle body, front
bumper to front - length, over x_d). Per interval of length T [s] (the last one ends with
the run), N passages with spot speeds v_i and occupied time T_occ [s] (docs/model.md,
"Traffic metrics"):

- flow q = N / T [veh/h, x 3600];
- time-mean speed = mean(v_i), space-mean speed v_s = N / sum(1 / v_i) (harmonic) [m/s];
- occupancy o = T_occ / T [-]; density k = o / length [veh/km, x 1000] (the loop-detector
  estimator of density, for a point detector and vehicles of one length; in free flow it
  equals q / v_s, and unlike q / v_s it stays bounded, by 1 / length, in a standing
  queue).

Speeds are NaN in an interval without passages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from neolane.layout import DET_COUNT, DET_INV_SPEED_SUM, DET_OCCUPIED, DET_SPEED_SUM
from neolane.settings import ParamError, RunSpec

TABLE_COLUMNS = ("time_start", "time_end", "pos", "lane", "count", "flow", "occupancy",
                 "density", "speed_time_mean", "speed_space_mean")
"""Detector table columns: interval start and end [s], detector position [m], lane,
passages, flow [veh/h], occupancy [-], density [veh/km], time-mean and space-mean speed
[m/s]."""


@dataclass(frozen=True)
class Detectors:
    """Where and how the detectors measure: positions [m] (increasing, inside the road),
    lanes (lane 0 the rightmost; the table's lanes, every lane is accumulated), the
    aggregation interval [s]."""

    positions: tuple[float, ...]
    lanes: tuple[int, ...]
    interval: float

    def __post_init__(self) -> None:
        if not self.positions:
            raise ParamError("detector_positions: at least one position is needed")
        if any(b <= a for a, b in zip(self.positions, self.positions[1:])):
            raise ParamError("detector_positions: must be increasing, got "
                             + ",".join(f"{x:g}" for x in self.positions))
        if not self.interval > 0.0:
            raise ParamError(f"detector_interval: must be > 0, got {self.interval!r}")


def setup(spec: RunSpec, spacing: float, interval: float, positions: str | None = None,
          lanes: str = "all") -> Detectors:
    """Detectors on the road of ``spec``: at ``positions`` (comma-separated [m], each in
    (0, road length)) or else every ``spacing`` m from ``spacing`` on (before the road end),
    in ``lanes`` ("all" or comma-separated lane indices), aggregating over ``interval`` s."""
    length, n_lanes = spec.road.length, spec.road.n_lanes
    if positions is None:
        xs = tuple(spacing * k for k in range(1, math.ceil(length / spacing))
                   if spacing * k < length)
        if not xs:
            raise ParamError(f"detector_spacing: must be below the road length {length:g} m, "
                             f"got {spacing:g}")
    else:
        xs = tuple(_numbers("detector_positions", positions, float))
        bad = [x for x in xs if not 0.0 < x < length]
        if bad:
            raise ParamError(f"detector_positions: each must be in (0, {length:g}), "
                             f"got {bad[0]:g}")
    if lanes == "all":
        ls = tuple(range(n_lanes))
    else:
        ls = tuple(_numbers("detector_lanes", lanes, int))
        bad = [n for n in ls if not 0 <= n < n_lanes]
        if bad or len(set(ls)) != len(ls):
            raise ParamError(f"detector_lanes: must be all or distinct lanes in "
                             f"[0, {n_lanes - 1}], got {lanes!r}")
    return Detectors(xs, tuple(sorted(ls)), interval)


def _numbers(name: str, text: str, typ: type) -> list:
    what = "integers" if typ is int else "numbers"
    try:
        values = [typ(part) for part in text.split(",")]
    except ValueError:
        raise ParamError(f"{name}: must be comma-separated {what}, got {text!r}") from None
    if any(not math.isfinite(v) for v in values):
        raise ParamError(f"{name}: must be finite, got {text!r}")
    return values


def table(rec, vehicle_length: float) -> dict:
    """The detector time series of a recorded run (``engine.simulate_recorded(...,
    detectors=...)``; vehicle_length [m]: its ``idm.length``): columns TABLE_COLUMNS, one
    row per interval (up to the run's end), detector and lane of its setup, ordered by
    interval, position, lane."""
    from neolane.layout import T_END

    if rec.detectors is None:
        raise ParamError("detectors: the run was recorded without detectors")
    det, setup_ = rec.det, rec.detectors
    t_end = float(rec.metrics[T_END])
    n_int = min(det.shape[0], max(1, math.ceil(t_end / setup_.interval - 1e-9)))
    start = np.arange(n_int) * setup_.interval
    end = np.minimum(start + setup_.interval, t_end)
    lanes = np.asarray(setup_.lanes, np.int64)
    acc = det[:n_int][:, :, lanes, :]  # [interval, detector, lane, 3]
    shape = acc.shape[:3]
    count = acc[..., DET_COUNT]
    duration = np.broadcast_to((end - start)[:, None, None], shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        v_time = np.where(count > 0, acc[..., DET_SPEED_SUM] / count, np.nan)
        v_space = np.where(count > 0, count / acc[..., DET_INV_SPEED_SUM], np.nan)
    cols = {
        "time_start": np.broadcast_to(start[:, None, None], shape),
        "time_end": np.broadcast_to(end[:, None, None], shape),
        "pos": np.broadcast_to(np.asarray(setup_.positions)[None, :, None], shape),
        "lane": np.broadcast_to(lanes[None, None, :], shape),
        "count": count.astype(np.int64),
        "flow": count / duration * 3600.0,
        "occupancy": acc[..., DET_OCCUPIED] / duration,
        "density": acc[..., DET_OCCUPIED] / duration / vehicle_length * 1000.0,
        "speed_time_mean": v_time,
        "speed_space_mean": v_space,
    }
    return {k: np.ascontiguousarray(v).reshape(-1) for k, v in cols.items()}


def idm_equilibrium(p, n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """The IDM's equilibrium fundamental diagram of one lane, (density [veh/km], flow
    [veh/h]), noise-free: at speed v in [0, v0) the gap is s_e = (s0 + v T) /
    sqrt(1 - (v / v0)^delta), the density 1 / (s_e + length) (p: settings.IDMParams)."""
    v = np.linspace(0.0, p.v0, n, endpoint=False)
    gap = (p.s0 + v * p.T) / np.sqrt(1.0 - (v / p.v0) ** p.delta)
    density = 1000.0 / (gap + p.length)
    return np.append(density, 0.0), np.append(density * v * 3.6, 0.0)  # v -> v0: k, q -> 0
