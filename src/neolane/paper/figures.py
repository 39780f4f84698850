"""The paper's four figures from stored results: every point with its 95% interval and the
number of runs (seeds) behind it, in the colour-blind-safe Okabe-Ito palette.

Intervals (neolane.paper.experiments.Results): t-intervals over seeds for gains and speeds,
Wilson intervals of the counts pooled over seeds for failure rates. Gain axes show 0,
failure-rate axes start at 0, speed axes span at least SPEED_SPAN, so that small differences
look small; legends sit below the panels, off the data. Each function returns the numbers it
plotted as table rows (for the report)."""

from __future__ import annotations

from pathlib import Path

from neolane.paper.experiments import (
    BASELINE, BASE_PENETRATION, CAV_MODELS, INCIDENTS, INFLOWS, MANDATORY_NEO, PENETRATIONS,
    SIGMA_V, SIGMA_X, Results,
)

SPEEDS = (("avg_speed_all", "all vehicles"), ("avg_speed_cav", "CAVs"))
GROUPS = (("all", "all vehicles"), ("human", "humans"), ("cav", "CAVs"))
OKABE_ITO = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00",
             "#CC79A7")
"""Okabe & Ito (2008), distinguishable with every common colour-vision deficiency."""
STYLE = {"Altruistic MOBIL": (OKABE_ITO[1], "s"), "NEO (λp = 0)": (OKABE_ITO[5], "^"),
         "NEO (λp = 1)": (OKABE_ITO[6], "o"), "NEO": (OKABE_ITO[6], "o"),
         "human-driven": (OKABE_ITO[0], "D")}
"""(colour, marker) of each model; markers keep the series apart in greyscale too."""
SPEED_SPAN = 4.0
"""Least span of a speed axis [m/s]: 0.1 m/s fills 2.5% of it."""
SIGMA_V_STYLE = dict(zip(SIGMA_V, ((OKABE_ITO[5], "o"), (OKABE_ITO[1], "s"),
                                   (OKABE_ITO[3], "^"))))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _errorbar(ax, xs, stats, label, style, offset=0.0, ls="-"):
    color, marker = style
    means = [s["mean"] for s in stats]
    lo = [s["mean"] - s["low"] if s["n"] > 1 else 0.0 for s in stats]
    hi = [s["high"] - s["mean"] if s["n"] > 1 else 0.0 for s in stats]
    ax.errorbar([x + offset for x in xs], means, yerr=[lo, hi], marker=marker, ms=4,
                capsize=3, label=label, color=color, ls=ls)


def _runs(*series) -> str:
    """'N runs per point' (or 'N1-N2') over every plotted interval: n counts seeds."""
    ns = sorted({s["n"] for stats in series for s in stats if s["n"] > 0})
    if not ns:
        return "no runs"
    return f"{ns[0]} runs per point" if len(ns) == 1 else f"{ns[0]}-{ns[-1]} runs per point"


def _save(fig, out: Path, name: str) -> list[Path]:
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    for p in paths:
        fig.savefig(p, dpi=130, bbox_inches="tight")
    _plt().close(fig)
    return paths


def _fmt(s: dict, digits: int = 2) -> str:
    if s["n"] == 0:
        return "-"
    if s["n"] == 1:
        return f"{s['mean']:.{digits}f} (n=1)"
    return f"{s['mean']:.{digits}f} [{s['low']:.{digits}f}, {s['high']:.{digits}f}]"


def _speed_axis(ax):
    """Widen the y-axis to at least SPEED_SPAN around its data, not below 0."""
    low, high = ax.get_ylim()
    if high - low < SPEED_SPAN:
        mid = (low + high) / 2
        low = max(0.0, mid - SPEED_SPAN / 2)
        ax.set_ylim(low, low + SPEED_SPAN)
    ax.set_ylabel("average speed [m/s]")


def _legend_below(fig, ax, **kw):
    """The legend of ``ax``'s series for the whole figure, below the panels."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0),
               ncol=len(labels), frameon=False, **kw)


def _gain_axis(ax):
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylabel("avg. speed gain over human-only [%]")


def _gain_panels(res: Results, xs, select, x_name: str, xlabel: str, offset: float):
    """Figures 1 and 2: one row of panels per incident (gain of all vehicles, of the CAVs)
    over ``xs``; select(x) -> the Results.gains filters of a point. Returns (figure, table
    rows, every plotted stat)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    table = [["incident", x_name, "model", "gain all [%]", "gain CAVs [%]", "runs"]]
    every = []
    for i, inc in enumerate(INCIDENTS):
        gains = {(name, metric): [res.gains(model, metric, scenario="discretionary",
                                            incident=inc, **select(x)) for x in xs]
                 for name, model in CAV_MODELS.items() for metric, _ in SPEEDS}
        every += gains.values()
        for j, (metric, what) in enumerate(SPEEDS):
            ax = axes[i, j]
            for k, name in enumerate(CAV_MODELS):
                _errorbar(ax, xs, gains[name, metric], name, STYLE[name],
                          offset=(k - 1) * offset)
            _gain_axis(ax)
            ax.set_title(f"{inc} incident: {what}")
            if i == 1:
                ax.set_xlabel(xlabel)
        for ix, x in enumerate(xs):
            for name in CAV_MODELS:
                a, c = gains[name, "avg_speed_all"][ix], gains[name, "avg_speed_cav"][ix]
                table.append([inc, f"{x:g}", name, _fmt(a), _fmt(c), str(a["n"])])
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    _legend_below(fig, axes[0, 0])
    return fig, table, every


def model_parameters(res: Results, out: Path) -> tuple[list[Path], list[list[str]]]:
    """Figure 1: gain in average speed (all, CAVs) per inflow, per incident and model."""
    fig, table, every = _gain_panels(
        res, INFLOWS, lambda q: {"inflow": q, "penetration": BASE_PENETRATION},
        "inflow [veh/h/lane]", "inflow [veh/h/lane]", 15)
    fig.suptitle(f"Effect of the model parameters (discretionary, {BASE_PENETRATION:.0%} CAVs)"
                 f"\nmean and 95% t-interval over seeds; {_runs(*every)}")
    return _save(fig, out, "fig1_model_parameters"), table


def penetration(res: Results, out: Path) -> tuple[list[Path], list[list[str]]]:
    """Figure 2: gains vs penetration per incident, each seed averaged over the inflows."""
    fig, table, every = _gain_panels(res, PENETRATIONS, lambda p: {"penetration": p},
                                     "penetration", "CAV penetration rate [-]", 0.008)
    fig.suptitle(f"Effect of the penetration rate (discretionary)\nmean and 95% t-interval "
                 f"over seeds, each seed averaged over the {len(INFLOWS)} inflows; "
                 f"{_runs(*every)}")
    return _save(fig, out, "fig2_penetration"), table


def mandatory(res: Results, out: Path) -> tuple[list[Path], list[list[str]]]:
    """Figure 3: average speed and off-ramp failure rate vs penetration, per vehicle group,
    under NEO and for the same vehicles human-driven (the human-only run of the same seed:
    the comparison the report's verdict makes)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    table = [["penetration", "vehicles", "avg speed NEO [m/s]", "avg speed human-driven [m/s]",
              "failure rate NEO", "failure rate human-driven", "runs"]]
    models = {"NEO": MANDATORY_NEO, "human-driven": BASELINE}
    m = dict(scenario="mandatory", incident="slow")
    speed = {(name, g): [res.level(model, f"avg_speed_{g}", penetration=p, **m)
                         for p in PENETRATIONS]
             for name, model in models.items() for g, _ in GROUPS}
    fail = {(name, g): [res.failure_rate(model, g, penetration=p, **m) for p in PENETRATIONS]
            for name, model in models.items() for g, _ in GROUPS}
    reference = {g: res.failure_rate(BASELINE, g, scenario="mandatory", incident="none",
                                     penetration=BASE_PENETRATION) for g, _ in GROUPS}
    for j, (g, what) in enumerate(GROUPS):
        for k, (name, ls) in enumerate((("NEO", "-"), ("human-driven", "--"))):
            label = "NEO" if name == "NEO" else "same vehicles, human-driven"
            _errorbar(axes[0, j], PENETRATIONS, speed[name, g], label, STYLE[name],
                      offset=(k - 0.5) * 0.01, ls=ls)
            _errorbar(axes[1, j], PENETRATIONS, fail[name, g], label, STYLE[name],
                      offset=(k - 0.5) * 0.01, ls=ls)
        if reference[g]["n"] > 0:
            _errorbar(axes[1, j], [BASE_PENETRATION], [reference[g]],
                      "human-driven, no slow vehicle", (OKABE_ITO[2], "X"), offset=0.02,
                      ls="none")
        axes[0, j].set_title(f"{what}: average speed")
        axes[1, j].set_title(f"{what}: off-ramp failure rate")
        _speed_axis(axes[0, j])
        axes[1, j].set_ylim(bottom=0.0)
        axes[1, j].set_ylabel("failures / (failures + ramp exits) [-]")
        axes[1, j].set_xlabel("CAV penetration rate [-]")
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    _legend_below(fig, axes[1, 0])
    fig.suptitle("Mandatory overtaking: NEO (λp = 0) against the same vehicles human-driven "
                 "(same seeds)\nspeeds: mean and 95% t-interval over seeds, each seed averaged "
                 f"over the {len(INFLOWS)} inflows\nfailure rates: failures and ramp exits "
                 "pooled over seeds and inflows, 95% Wilson interval (seed-clustered); "
                 f"{_runs(*speed.values())}")
    for ip, p in enumerate(PENETRATIONS):
        for g, what in GROUPS:
            table.append([f"{p:g}", what, _fmt(speed["NEO", g][ip]),
                          _fmt(speed["human-driven", g][ip]), _fmt(fail["NEO", g][ip], 3),
                          _fmt(fail["human-driven", g][ip], 3), str(speed["NEO", g][ip]["n"])])
    return _save(fig, out, "fig3_mandatory"), table


def detection(res: Results, out: Path) -> tuple[list[Path], list[list[str]]]:
    """Figure 4: discretionary gains and mandatory metrics vs position noise sigma_x, one
    line per speed noise sigma_v."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    neo = CAV_MODELS["NEO (λp = 1)"]
    xs = list(range(len(SIGMA_X)))  # sigma_x as categories, evenly spaced
    table = [["sigma_x [m]", "sigma_v [m/s]", "disc. gain all [%]", "disc. gain CAVs [%]",
              "mand. avg speed [m/s]", "mand. failure CAVs", "mand. failure humans", "runs"]]
    d = dict(scenario="discretionary", penetration=BASE_PENETRATION)
    m = dict(scenario="mandatory", incident="slow", penetration=BASE_PENETRATION)
    panels = {
        (0, 0): ("discretionary, NEO (λp = 1): gain, all vehicles",
                 lambda sx, sv: res.gains(neo, "avg_speed_all", sigma_x=sx, sigma_v=sv, **d)),
        (0, 1): ("discretionary, NEO (λp = 1): gain, CAVs",
                 lambda sx, sv: res.gains(neo, "avg_speed_cav", sigma_x=sx, sigma_v=sv, **d)),
        (1, 0): ("mandatory, NEO (λp = 0): average speed, all vehicles",
                 lambda sx, sv: res.level(MANDATORY_NEO, "avg_speed_all", sigma_x=sx,
                                          sigma_v=sv, **m)),
        (1, 1): ("mandatory, NEO (λp = 0): failure rate, CAVs",
                 lambda sx, sv: res.failure_rate(MANDATORY_NEO, "cav", sigma_x=sx, sigma_v=sv,
                                                 **m)),
        (1, 2): ("mandatory, NEO (λp = 0): failure rate, humans",
                 lambda sx, sv: res.failure_rate(MANDATORY_NEO, "human", sigma_x=sx,
                                                 sigma_v=sv, **m)),
    }
    values = {pos: {sv: [f(sx, sv) for sx in SIGMA_X] for sv in SIGMA_V}
              for pos, (_, f) in panels.items()}
    for pos, (title, _) in panels.items():
        ax = axes[pos]
        for k, sv in enumerate(SIGMA_V):
            _errorbar(ax, xs, values[pos][sv], f"σv = {sv:g} m/s", SIGMA_V_STYLE[sv],
                      offset=(k - 1) * 0.08)
        ax.set_title(title, fontsize=10)
        ax.set_xticks(xs, [f"{sx:g}" for sx in SIGMA_X])
        ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_xlabel("position noise σx [m]")
        if pos[0] == 0:
            _gain_axis(ax)
        elif pos == (1, 0):
            _speed_axis(ax)
        else:
            ax.set_ylim(bottom=0.0)
            ax.set_ylabel("failures / (failures + ramp exits) [-]")
    axes[0, 2].axis("off")
    axes[0, 2].legend(*axes[0, 0].get_legend_handles_labels(), title="speed noise",
                      loc="center")
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    fig.suptitle(f"Effect of incident detection errors ({BASE_PENETRATION:.0%} CAVs)\n"
                 "gains and speeds: mean and 95% t-interval over seeds, each seed averaged over "
                 "the inflows (and incidents)\nfailure rates: failures and ramp exits pooled "
                 "over seeds and inflows, 95% Wilson interval (seed-clustered); "
                 f"{_runs(*(s for v in values.values() for s in v.values()))}")
    for sx in SIGMA_X:
        for sv in SIGMA_V:
            i = SIGMA_X.index(sx)
            row = [values[pos][sv][i] for pos in ((0, 0), (0, 1), (1, 0), (1, 1), (1, 2))]
            table.append([f"{sx:g}", f"{sv:g}", _fmt(row[0]), _fmt(row[1]), _fmt(row[2]),
                          _fmt(row[3], 3), _fmt(row[4], 3), str(row[0]["n"])])
    return _save(fig, out, "fig4_detection"), table


FIGURES = {"params": model_parameters, "penetration": penetration, "mandatory": mandatory,
           "detection": detection}
