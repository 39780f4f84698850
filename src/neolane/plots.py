"""Figures of a recorded run (matplotlib, imported lazily): the time-space diagram, the
speed heatmap and the fundamental diagram of the virtual loop detectors. Colour-blind-safe
throughout: speeds on cividis, lanes in the Okabe-Ito palette."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from neolane.engine import Recording
from neolane.layout import CAV, INCIDENT

SPEED_MAP = "cividis"
"""Speed colour map (perceptually uniform, readable with every colour-vision deficiency)."""
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442",
             "#000000")
CAV_COLOUR = "#D55E00"
"""CAV trajectories (Okabe-Ito vermilion: stands out from the whole cividis range)."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _lane_axes(plt, n_lanes: int, title: str):
    """One panel per lane, lane 0 (the rightmost) at the bottom, shared time axis."""
    fig, axes = plt.subplots(n_lanes, 1, figsize=(9, 2.2 * n_lanes + 0.8), sharex=True,
                             squeeze=False)
    fig.suptitle(title)
    axes[-1, 0].set_xlabel("time [s]")
    return fig, [axes[n_lanes - 1 - lane, 0] for lane in range(n_lanes)], axes[:, 0].tolist()


def _mark_ramp(ax, ramp_pos: float | None, lane: int) -> None:
    if ramp_pos is not None:
        ax.axhline(ramp_pos, color="k", ls="--", lw=0.8,
                   label="off-ramp (from lane 0)" if lane == 0 else None)


def time_space(rec: Recording, path: str | Path, n_lanes: int, title: str, v_max: float,
               ramp_pos: float | None = None) -> None:
    """One panel per lane (lane 0 at the bottom): each recorded vehicle position [m] over
    time [s] coloured by speed [m/s] (cividis); CAV trajectories also as thin vermilion
    lines, the incident vehicle in black, the off-ramp position (if any) dashed."""
    plt = _pyplot()
    fcd = rec.fcd
    fig, lanes, all_axes = _lane_axes(plt, n_lanes, title)
    sc = None
    for lane, ax in enumerate(lanes):
        on = fcd["lane"] == lane
        m = on & (fcd["class"] != INCIDENT)
        sc = ax.scatter(fcd["time"][m], fcd["pos"][m], c=fcd["speed"][m], s=0.5,
                        cmap=SPEED_MAP, vmin=0.0, vmax=v_max, rasterized=True)
        t, x = _segments(fcd, on & (fcd["class"] == CAV), rec.fcd["time"])
        if len(t):
            ax.plot(t, x, color=CAV_COLOUR, lw=0.6, label="CAV trajectory")
        inc = on & (fcd["class"] == INCIDENT)
        if np.any(inc):
            ax.plot(fcd["time"][inc], fcd["pos"][inc], "k-", lw=1.5, label="incident vehicle")
        _mark_ramp(ax, ramp_pos, lane)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=8)
        ax.set_ylabel(f"lane {lane}\nposition [m]")
    fig.colorbar(sc, ax=all_axes, label="speed [m/s]")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _segments(fcd: dict, m: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time and position of the rows m as polylines per vehicle and unbroken stay in the
    lane, separated by NaN (one plot call for all of them)."""
    idx = np.flatnonzero(m)
    if idx.size == 0:
        return np.empty(0), np.empty(0)
    idx = idx[np.lexsort((fcd["time"][idx], fcd["id"][idx]))]
    step = np.min(np.diff(np.unique(times))) if np.unique(times).size > 1 else 1.0
    t, x, vid = fcd["time"][idx], fcd["pos"][idx], fcd["id"][idx]
    breaks = np.flatnonzero((vid[1:] != vid[:-1]) | (np.diff(t) > 1.5 * step)) + 1
    t = np.insert(t, breaks, np.nan)
    x = np.insert(x, breaks, np.nan)
    return t, x


def heatmap(rec: Recording, path: str | Path, n_lanes: int, length: float, title: str,
            v_max: float, ramp_pos: float | None = None, dx: float = 50.0,
            dt: float = 10.0) -> None:
    """Speed heatmap: Edie's space-mean speed [m/s] per cell of dx [m] x dt [s]
    (neolane.spacetime.speed_field), one panel per lane (lane 0 at the bottom), cividis;
    grey where no vehicle was; the off-ramp position dashed."""
    from neolane.layout import T_END
    from neolane.spacetime import speed_field

    plt = _pyplot()
    field, x_edges, t_edges = speed_field(rec.fcd, n_lanes, length, float(rec.metrics[T_END]),
                                          dx, dt)
    fig, lanes, all_axes = _lane_axes(plt, n_lanes, title)
    cmap = plt.get_cmap(SPEED_MAP).with_extremes(bad="#d9d9d9")
    mesh = None
    for lane, ax in enumerate(lanes):
        mesh = ax.pcolormesh(t_edges, x_edges, np.ma.masked_invalid(field[lane]), cmap=cmap,
                             vmin=0.0, vmax=v_max, rasterized=True)
        _mark_ramp(ax, ramp_pos, lane)
        if ramp_pos is not None and lane == 0:
            ax.legend(loc="upper left", fontsize=8)
        ax.set_ylabel(f"lane {lane}\nposition [m]")
    fig.colorbar(mesh, ax=all_axes,
                 label=f"space-mean speed [m/s] ({dx:g} m x {dt:g} s cells; grey: empty)")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def fundamental_diagram(det_table: dict, path: str | Path, title: str, idm=None) -> None:
    """Flow [veh/h] against density [veh/km] of every detector interval in which a vehicle
    passed or stood over the detector, one colour and marker per lane, with the IDM's
    noise-free equilibrium curve when ``idm`` (settings.IDMParams) is given."""
    from neolane.detectors import idm_equilibrium

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    markers = "os^Dv<>p"
    for j, lane in enumerate(np.unique(det_table["lane"])):
        seen = (det_table["count"] > 0) | (det_table["density"] > 0)
        m = (det_table["lane"] == lane) & seen
        ax.scatter(det_table["density"][m], det_table["flow"][m], s=14, alpha=0.75,
                   color=OKABE_ITO[j % len(OKABE_ITO)], marker=markers[j % len(markers)],
                   label=f"lane {lane}")
    if idm is not None:
        k, q = idm_equilibrium(idm)
        ax.plot(k, q, color="0.3", lw=1.2, ls="-", label="IDM equilibrium (no noise)")
        ax.set_xlim(0.0, max(float(np.nanmax(det_table["density"], initial=0.0)), 1.0) * 1.1)
    ax.set_xlabel("density [veh/km]")
    ax.set_ylabel("flow [veh/h]")
    intervals = np.unique(det_table["time_end"] - det_table["time_start"])
    ax.set_title(f"Fundamental diagram\n{title}\none point per detector, lane and "
                 f"{intervals.max():g} s interval (density = occupancy / vehicle length)",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
