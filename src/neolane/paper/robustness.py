"""Robustness of the findings to a degraded broadcast and to an incident that clears, one
degradation at a time around a preset.

Each degradation is a sweep file shipped in ``paper/sweeps/robustness/`` (the sensitivity
study's format, read by sensitivity.file_variations: one setting in its ``[grid]``, one row
per value): the V2X reception's latency, loss and range (docs/model.md, "V2X reception"),
the named profiles, and the incident removed at half the horizon (docs/model.md,
"Incidents with a lifetime and several incidents"). Reception rows change NEO's runs only
(only NEO reads the broadcast); the incident's end changes every run, the human-only
baselines included. :func:`worst_holding` gives, per finding, the most degraded value of an
axis (latency, loss, range) up to which it still holds; :func:`figure` draws NEO's gains
and the CAVs' failure rate against each axis.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from neolane.paper.experiments import BASE_PENETRATION, CAV_MODELS, MANDATORY_NEO
from neolane.paper.report import FINDING_NAMES
from neolane.paper.sensitivity import SWEEPS as SENSITIVITY_SWEEPS
from neolane.paper.sensitivity import file_variations
from neolane.paper.variations import DEFAULT, Row, Variation, by_name

SWEEPS = SENSITIVITY_SWEEPS / "robustness"
"""The shipped sweep files, one per degradation."""
DEGRADATIONS = {"latency": "latency", "loss": "loss", "range": "range", "profile": "profile",
                "incident clears": "incident-clears"}
"""Each degradation (a row group) and its sweep file (SWEEPS/NAME.toml), in report order."""
AXES = {"detection.latency": ("V2X latency", "s"), "detection.loss": ("loss probability", ""),
        "detection.range": ("V2X range upstream of the jam tail", "m")}
"""The degradations that have an order (setting -> name, unit): :func:`worst_holding`."""
NEO1 = CAV_MODELS["NEO (λp = 1)"]
QUANTITIES = (
    ("NEO (λp = 1), discretionary task, penetration 0.2", "gain in total average speed [%]",
     lambda res: res.gains(NEO1, "avg_speed_all", scenario="discretionary",
                           penetration=BASE_PENETRATION)),
    ("NEO (λp = 1), discretionary task, penetration 0.2", "gain in the CAVs' average speed [%]",
     lambda res: res.gains(NEO1, "avg_speed_cav", scenario="discretionary",
                           penetration=BASE_PENETRATION)),
    ("NEO (λp = 0), mandatory task", "the CAVs' off-ramp failure rate [-]",
     lambda res: res.failure_rate(MANDATORY_NEO, "cav", scenario="mandatory",
                                  incident="slow")),
)
"""What the figure draws (title, axis label, its mean, 95% interval and n from a row's
Results): NEO's
discretionary gains at penetration 0.2 (both incidents, every inflow of the design, the
noise-free broadcast) and the CAVs' failure rate in the mandatory task (every
penetration), the quantities of the findings the broadcast can move."""
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00")
"""Colour-blind-safe colours of the presets' lines (Okabe and Ito)."""


def sweep_files() -> list[Path]:
    """The shipped sweep files in DEGRADATIONS order."""
    return [SWEEPS / f"{name}.toml" for name in DEGRADATIONS.values()]


def variations() -> tuple[list[Variation], int]:
    """Every row of the study, the preset itself first, and the fewest runs per point any
    file asks for."""
    rows, runs = [DEFAULT], []
    for choice, name in DEGRADATIONS.items():
        vs, n = file_variations(SWEEPS / f"{name}.toml", choice)
        rows += vs
        runs.append(n)
    return rows, min(runs)


def severity(key: str, value) -> float:
    """How degraded a value of an axis is (larger: worse): the latency [s], the loss, the
    inverse range [1/m] (0 for the whole road: none)."""
    if key == "detection.range":
        return 0.0 if value in (None, "none") else 1.0 / value
    return float(value)


def axis_rows(rows: list[Row], key: str) -> list[Row]:
    """The rows that set only ``key``, the least degraded first."""
    mine = [r for r in rows if list(r.variation.settings) == [key]]
    return sorted(mine, key=lambda r: severity(key, r.variation.settings[key]))


class Worst(NamedTuple):
    """How far along an axis a finding holds: at the ``n`` least degraded of the ``of``
    tested values, the last of them ``value`` (read while the rows are complete: ``read``
    of them); ``first``: its verdict at the least degraded value."""

    n: int
    of: int
    read: int
    value: object
    first: str


def worst_holding(rows: list[Row], key: str) -> dict[str, Worst]:
    """For each finding, how far along the axis ``key`` (AXES) it holds: it holds up to a
    value when it holds at that value and at every less degraded one; a row with missing
    runs ends the reading."""
    ordered = axis_rows(rows, key)
    names = [n for n in FINDING_NAMES if any(n in by_name(r) for r in rows)]
    out = {}
    for name in names:
        n, read, value, first = 0, 0, None, "not run yet"
        for r in ordered:
            if not r.complete:
                break
            f = by_name(r).get(name)
            verdict = f.verdict if f else "n/a"
            first = verdict if read == 0 else first
            read += 1
            if verdict != "holds" or n < read - 1:
                continue
            n, value = read, r.variation.settings[key]
        out[name] = Worst(n, len(ordered), read, value, first)
    return out


def shown(key: str, value) -> str:
    """A value of an axis in words, with its unit."""
    if key == "detection.range" and value in (None, "none"):
        return "the whole road"
    unit = AXES[key][1]
    return f"{value:g} {unit}".strip()


def worst_text(key: str, w: Worst, least) -> str:
    """A cell of the worst-degradation table; ``least``: the axis's least degraded value."""
    if w.read == 0:
        return "not run yet"
    if w.n == 0:
        return f"none ({shown(key, least)}: {w.first})"
    more = "" if w.read == w.of else f"; {w.of - w.read} more not run yet"
    if w.n == w.of:
        return f"every tested value (up to {shown(key, w.value)})"
    return f"{'only' if w.n == 1 else 'up to'} {shown(key, w.value)}{more}"


def worst_table(rows: list[Row]) -> str:
    """Markdown: per finding, its verdict in the preset's row, the worst latency, loss and
    range under which it still holds, its verdict under each profile and with the incident
    that clears."""
    names = [n for n in FINDING_NAMES if any(n in by_name(r) for r in rows)]
    worst = {key: worst_holding(rows, key) for key in AXES}
    others = [r for r in rows if list(r.variation.settings) and
              list(r.variation.settings)[0] not in AXES]
    head = ["finding", "preset as shipped", *(AXES[k][0] for k in AXES),
            *dict.fromkeys(r.variation.choice for r in others)]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for name in names:
        f0 = by_name(rows[0]).get(name)
        cells = [name, (f0.verdict if f0 else "n/a") if rows[0].complete else "not run yet"]
        for key in AXES:
            ordered = axis_rows(rows, key)
            least = ordered[0].variation.settings[key] if ordered else None
            cells.append(worst_text(key, worst[key][name], least) if ordered else "n/a")
        groups = {}
        for r in others:
            f = by_name(r).get(name)
            verdict = (f.verdict if f else "n/a") if r.complete else "not run yet"
            value = next(iter(r.variation.settings.values()))
            label = value if r.variation.choice == "profile" else r.variation.label
            groups.setdefault(r.variation.choice, []).append(f"{label}: {verdict}")
        cells += ["; ".join(g) for g in groups.values()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def series(rows: list[Row], key: str) -> tuple[list, list[list[dict]]]:
    """The complete rows of an axis, least degraded first: their values and, per QUANTITY,
    the statistics of each."""
    done = [r for r in axis_rows(rows, key) if r.complete]
    return ([r.variation.settings[key] for r in done],
            [[q(r.results) for r in done] for _, _, q in QUANTITIES])


def draw(rows_by_preset: dict[str, list[Row]]):
    """The figure: one column per axis (AXES), one row per quantity (QUANTITIES), one line
    per preset with its 95% intervals (the range axis categorical, the whole road first)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(QUANTITIES), len(AXES), figsize=(15, 11), squeeze=False)
    for j, key in enumerate(AXES):
        name, unit = AXES[key]
        for k, (preset, rows) in enumerate(rows_by_preset.items()):
            values, stats = series(rows, key)
            xs = list(range(len(values))) if key == "detection.range" else values
            for i, points in enumerate(stats):
                ok = [s["n"] > 1 for s in points]
                means = [s["mean"] for s in points]
                err = [[s["mean"] - s["low"] if o else 0.0 for s, o in zip(points, ok)],
                       [s["high"] - s["mean"] if o else 0.0 for s, o in zip(points, ok)]]
                n_runs = max((s["n"] for s in points), default=0)
                axes[i][j].errorbar(xs, means, yerr=err, fmt="o-", ms=4, capsize=3,
                                    color=OKABE_ITO[k % len(OKABE_ITO)],
                                    label=f"{preset} ({n_runs} seeds)")
            if key == "detection.range":
                for i in range(len(QUANTITIES)):
                    axes[i][j].set_xticks(xs, [shown(key, v).removesuffix(" m")
                                               for v in values])
        for i, (title, label, _) in enumerate(QUANTITIES):
            ax = axes[i][j]
            ax.set_xlabel(f"{name} [{unit or '-'}]" + (" (least degraded left)"
                                                       if key == "detection.range" else ""))
            ax.set_ylabel(label)
            ax.set_title(title, fontsize=10)
            if i < 2:
                ax.axhline(0.0, color="grey", lw=0.8)
            ax.legend(fontsize=8)
    fig.suptitle("Robustness to the V2X reception (mean and 95% interval over seeds)")
    fig.tight_layout()
    return fig


def figure(rows_by_preset: dict[str, list[Row]], out: Path,
           name: str = "robustness") -> list[Path]:
    """:func:`draw` saved as ``out/NAME.png`` and ``.svg``; their paths."""
    import matplotlib.pyplot as plt

    fig = draw(rows_by_preset)
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    for p in paths:
        fig.savefig(p, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return paths
