"""Space x time speed fields from recorded trajectories (Edie's generalised definitions).

Edie's space-mean speed of a cell (dx [m] x dt [s], per lane) is the distance travelled in
it over the time spent in it. With trajectories sampled every tau [s], a vehicle sampled
in the cell at speed v stands for tau s and v tau m, so the estimate is the mean of the
speeds of the samples in the cell (exact as tau -> 0); a cell without samples is NaN.
"""

from __future__ import annotations

import numpy as np


def speed_field(fcd: dict, n_lanes: int, length: float, t_end: float, dx: float = 50.0,
                dt: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed [lane, space cell, time cell] [m/s], space edges [m], time edges [s]) of the
    FCD columns (the incident vehicle included: it is traffic on its lane)."""
    x_edges = np.arange(0.0, length + dx, dx)
    x_edges[-1] = max(x_edges[-1], length)
    t_edges = np.arange(0.0, t_end + dt, dt)
    t_edges[-1] = max(t_edges[-1], t_end)
    n_x, n_t = len(x_edges) - 1, len(t_edges) - 1
    ix = np.clip(np.searchsorted(x_edges, fcd["pos"], side="right") - 1, 0, n_x - 1)
    it = np.clip(np.searchsorted(t_edges, fcd["time"], side="right") - 1, 0, n_t - 1)
    flat = (fcd["lane"] * n_x + ix) * n_t + it
    size = n_lanes * n_x * n_t
    total = np.bincount(flat, weights=fcd["speed"], minlength=size)
    count = np.bincount(flat, minlength=size)
    with np.errstate(invalid="ignore"):
        field = np.where(count > 0, total / count, np.nan)
    return field.reshape(n_lanes, n_x, n_t), x_edges, t_edges
