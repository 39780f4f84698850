"""Looking at a result store without changing it (``neolane results summary | query |
plot``): every read goes through a read-only connection of :class:`Store`.

- summary: the groups of a store (scenario, incident, preset), their points (one resolved
  spec each) with the labels and settings that tell them apart, runs and seeds per point,
  and the runs missing from a point: seeds that other points of its group have (a sweep
  gives every point the same seeds).
- query: the user's DuckDB SQL (one SELECT over the table ``runs``) as an aligned table.
- plot: mean and 95% t-interval (metrics.mean_ci) of one column over the runs of each
  group and x value.
"""

from __future__ import annotations

import difflib
from collections import defaultdict
from pathlib import Path

import numpy as np

from neolane.errors import OutputError
from neolane.metrics import CLASS_NAMES, UNITS, mean_ci
from neolane.runs.store import COLUMNS, LABEL_COLUMNS, Store, setting_columns
from neolane.settings import SPEC_SETTINGS, ParamError

GROUP_LABELS = ("scenario", "incident", "preset")
"""What a summary groups points by (the model label tells points of a group apart)."""
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442",
           "#000000")
"""Okabe-Ito colours (distinguishable with every common colour-vision deficiency)."""
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
DODGE = (0.01, 0.08)
"""Horizontal distance between the groups' marks at one x, as a share of the x range
(numeric x) and of the distance between categories (categorical x)."""
PLOT_SUFFIXES = (".png", ".svg", ".pdf")
NUMERIC = ("DOUBLE", "BIGINT")


def column_unit(name: str) -> str:
    """SI unit of a store column ('' when dimensionless or a label)."""
    for s in SPEC_SETTINGS:
        if s.column == name:
            return s.unit
    for c in CLASS_NAMES:
        if name.endswith(f"_{c}"):
            return UNITS.get(name[: -len(c) - 1], "")
    return {"wall_time": "s"}.get(name, UNITS.get(name, ""))


def axis_label(name: str) -> str:
    unit = column_unit(name)
    return f"{name} [{unit}]" if unit and unit != "-" else name


def check_column(option: str, name: str, numeric: bool = False) -> str:
    """ParamError unless ``name`` is a column of the store (numeric, if asked)."""
    types = dict(COLUMNS)
    if name not in types:
        near = difflib.get_close_matches(name, list(types), n=3)
        hint = f"; did you mean {', '.join(near)}?" if near else ""
        raise ParamError(f"{option}: unknown column {name!r}{hint} (all columns: neolane "
                         "results query STORE \"DESCRIBE runs\")")
    if numeric and not any(types[name].startswith(t) for t in NUMERIC):
        raise ParamError(f"{option}: column {name!r} is not numeric ({types[name]})")
    return name


# -- formatting -------------------------------------------------------------------------------

def cell(value) -> str:
    """A value as printed in tables: 6 significant digits, NULL for missing."""
    if value is None:
        return "NULL"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def format_rows(names: list[str], rows: list[tuple]) -> str:
    """An aligned plain-text table with a header line and a rule."""
    table = [list(names)] + [[cell(v) for v in r] for r in rows]
    widths = [max(len(r[j]) for r in table) for j in range(len(names))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _seeds(lo, hi, n) -> str:
    return f"{lo}..{hi}" if hi - lo + 1 == n else f"{lo}..{hi} ({n} of {hi - lo + 1})"


# -- summary ----------------------------------------------------------------------------------

def summary(store: Store) -> str:
    """What is in a store, as text: runs, seeds, versions and engines, then each group
    (scenario, incident, preset) with its points, runs per point and missing runs."""
    labels = [c for c, _ in LABEL_COLUMNS]
    settings = [c for c, _ in setting_columns()]
    cols = labels + settings
    picks = ", ".join(f'any_value("{c}")' for c in cols)
    _, points = store.select(f"SELECT {picks}, count(*), min(seed), max(seed) FROM runs "
                             "GROUP BY spec")
    _, made = store.select("SELECT version, engine, count(*), sum(wall_time) FROM runs "
                           "GROUP BY ALL ORDER BY ALL")
    keys = ", ".join(GROUP_LABELS)
    _, group_seeds = store.select(f"SELECT {keys}, count(DISTINCT seed), min(seed), max(seed) "
                                  f"FROM runs GROUP BY ALL")
    total = sum(p[-3] for p in points)
    lines = [f"store: {store.path} (opened read-only)",
             f"{total} runs in {len(points)} points"]
    if not points:
        return "\n".join(lines)
    lines[-1] += f", seeds {min(p[-2] for p in points)}..{max(p[-1] for p in points)}"
    for version, engine, n, wall in made:
        lines.append(f"made by neolane {version} ({engine}): {n} runs, "
                     f"{wall:.1f} s of simulation")
    seeds_of = {tuple(g[:3]): g[3:] for g in group_seeds}
    groups = defaultdict(list)
    for p in points:
        groups[tuple(p[cols.index(k)] for k in GROUP_LABELS)].append(p)
    missing_all = 0
    for key in sorted(groups, key=lambda k: tuple(cell(v) for v in k)):
        text, missing = _group(key, groups[key], cols, seeds_of[key])
        lines += ["", *text]
        missing_all += missing
    lines.append("")
    lines.append(f"missing: {missing_all} runs (seeds other points of their group have)"
                 if missing_all else "missing: none (every point of a group has the same seeds)")
    return "\n".join(lines)


def _group(key: tuple, points: list[tuple], cols: list[str], seeds: tuple) -> tuple[list, int]:
    """Lines describing one group and its missing runs."""
    n_seeds, lo, hi = seeds
    name = ", ".join(f"{k}={cell(v)}" for k, v in zip(GROUP_LABELS, key))
    runs = sum(p[-3] for p in points)
    out = [f"group {name}: {len(points)} points, {runs} runs, seeds {_seeds(lo, hi, n_seeds)}"]
    model = cols.index("model")
    varied = [j for j, c in enumerate(cols)
              if c not in GROUP_LABELS and c != "model" and len({p[j] for p in points}) > 1]
    by_model = [j for j in varied
                if all(len(vals) == 1 for vals in _values_by(points, model, j).values())]
    free = [j for j in varied if j not in by_model]
    if by_model and len({p[model] for p in points}) > 1:
        out.append("  set by the model: " + ", ".join(cols[j] for j in by_model))
    else:
        free = varied
    shown = [model] + free
    rows, missing = [], 0
    # by the shown columns, values of one column sorted as values, NULL last
    ordered = sorted(points, key=lambda p: tuple((p[j] is None, 0 if p[j] is None else p[j])
                                                 for j in shown))
    for p in ordered:
        short = n_seeds - p[-3]
        missing += short
        rows.append([p[j] for j in shown] + [p[-3], _seeds(p[-2], p[-1], p[-3]), short or "-"])
    table = format_rows([cols[j] for j in shown] + ["runs", "seeds", "missing"], rows)
    out += ["  " + ln for ln in table.splitlines()]
    return out, missing


def _values_by(points: list[tuple], key: int, j: int) -> dict:
    out = defaultdict(set)
    for p in points:
        out[p[key]].add(p[j])
    return out


# -- plot -------------------------------------------------------------------------------------

def group_stats(store: Store, x: str, y: str, by: str | None = None,
                where: str | None = None) -> dict:
    """``{by value: {x value: (mean, low, high, n)}}``: metrics.mean_ci of the finite ``y``
    values of the runs (where the SQL condition ``where`` holds) of each group and x."""
    check_column("x", x)
    check_column("y", y, numeric=True)
    if by is not None:
        check_column("by", by)
    group = f'"{by}"' if by else "NULL"
    cond = f" WHERE {where}" if where else ""
    _, rows = store.query(f'SELECT {group}, "{x}", "{y}" FROM runs{cond}')
    if not rows:
        raise ParamError("plot: no runs" + (f" where {where}" if where else " in the store"))
    values = defaultdict(lambda: defaultdict(list))
    for g, xv, yv in rows:
        values[g][xv].append(np.nan if yv is None else yv)
    return {g: {xv: mean_ci(ys) for xv, ys in xs.items()} for g, xs in values.items()}


def plot(store: Store, x: str, y: str, by: str | None, out: str | Path,
         where: str | None = None) -> tuple[Path, str]:
    """Mean and 95% interval of ``y`` over the runs of each ``by`` group at each ``x``
    value (:func:`group_stats`), drawn to ``out`` (.png, .svg, .pdf); the path and the
    caption (runs per point, and the settings pooled into one point when its runs differ
    in more than x and by)."""
    out = Path(out)
    if out.suffix not in PLOT_SUFFIXES:
        raise ParamError(f"out: file must end in {', '.join(PLOT_SUFFIXES)}, got {out.name!r}")
    stats = group_stats(store, x, y, by, where)
    counts = sorted({s[3] for xs in stats.values() for s in xs.values()})
    if counts[-1] == 0:
        raise ParamError(f"y: column {y!r} has no values" + (f" where {where}" if where else ""))
    cond = f" WHERE {where}" if where else ""
    caption = ("mean and 95% t-interval over n = "
               + (f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}")
               + " runs per point" + _pooled(store, [c for c in (x, by) if c], cond))
    _draw(stats, x, y, by, caption, out)
    return out, caption


def _pooled(store: Store, keys: list[str], cond: str) -> str:
    """', pooling runs that differ in: ...' when a plotted point holds runs of several
    specs (settings other than x and by vary within it), else ''."""
    settings = [c for c, _ in setting_columns() if c not in keys]
    counts = ", ".join(f'count(DISTINCT "{c}")' for c in settings)
    group = ", ".join(f'"{k}"' for k in keys)
    _, rows = store.query(f"SELECT {counts} FROM runs{cond} GROUP BY {group}")
    varied = [c for j, c in enumerate(settings) if any(r[j] > 1 for r in rows)]
    return f"; pooling runs that differ in {', '.join(varied)}" if varied else ""


def _order(values) -> list:
    """Sorted values; None last."""
    return sorted([v for v in values if v is not None]) + [None] * (None in values)


def _draw(stats: dict, x: str, y: str, by: str | None, caption: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import textwrap

    import matplotlib.pyplot as plt

    xs = _order({xv for s in stats.values() for xv in s})
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs)
    groups = _order(list(stats))
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    # the groups' marks side by side, not on top of each other
    step = (max(xs) - min(xs)) * DODGE[0] if numeric else DODGE[1]
    for k, g in enumerate(groups):
        pts = [(xv, *stats[g][xv][:3]) for xv in xs if xv in stats[g]]
        shift = (k - (len(groups) - 1) / 2) * step
        pos = [(p[0] if numeric else xs.index(p[0])) + shift for p in pts]
        mean = [p[1] for p in pts]
        low = [p[1] - p[2] if p[2] == p[2] else 0.0 for p in pts]
        high = [p[3] - p[1] if p[3] == p[3] else 0.0 for p in pts]
        label = None if by is None else cell(g)
        ax.errorbar(pos, mean, yerr=[low, high], color=PALETTE[k % len(PALETTE)],
                    marker=MARKERS[k % len(MARKERS)], capsize=3, lw=1.4, ms=5,
                    ls="-" if numeric else "none", label=label)
    if not numeric:
        ax.set_xticks(range(len(xs)), [cell(v) for v in xs])
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    ax.grid(alpha=0.3)
    if by is not None:
        ax.legend(title=axis_label(by), fontsize=8)
    ax.set_title(f"{y} over {x}" + (f" by {by}" if by else ""))
    fig.text(0.5, 0.01, "\n".join(textwrap.wrap(caption, 110)), ha="center", va="bottom",
             fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=130)
    except OSError as e:
        raise OutputError(f"out: cannot write {out}: {e.strerror or e}") from None
    finally:
        plt.close(fig)

