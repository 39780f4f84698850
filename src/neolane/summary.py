"""The summary of many seeds of one run (``neolane run``): every seed's metrics simulated
in bounded batches, their means and intervals, printed as a table or as JSON (with the
road's geometry, the incidents and the V2X reception)."""

from __future__ import annotations

import json
import math

RUN_BATCH_PER_THREAD = 64
"""Runs per thread simulated at a time (memory stays bounded)."""
RECEPTION = ("profile", "latency", "loss", "burst", "range", "max_age")
"""The detection settings of the V2X reception (docs/model.md, "V2X reception")."""


def simulate_summaries(spec, seeds: range, opts, progress: bool):
    """Per-run metrics of every seed as a float matrix [len(seeds), len(names)] and the
    metric names, simulated in batches so that memory stays bounded for any --seeds (the
    matrix: 8 bytes per metric and run)."""
    import numpy as np

    from neolane import metrics

    names = metrics.metric_names()
    values = np.empty((len(seeds), len(names)))
    if opts.backend == "sumo":
        from neolane.backends.sumo import run_sumo

        size = 16
        simulate = lambda part: run_sumo(spec, list(part), insertion=opts.sumo_insertion)  # noqa: E731
    else:
        import numba

        from neolane import engine

        size = RUN_BATCH_PER_THREAD * numba.get_num_threads()
        simulate = lambda part: engine.simulate([spec] * len(part), list(part))  # noqa: E731
    from tqdm import tqdm

    with tqdm(total=len(seeds), unit="run", desc="simulating", delay=2.0,
              disable=not progress) as bar:
        for start in range(0, len(seeds), size):
            part = seeds[start:start + size]
            for i, raw in enumerate(simulate(part)):
                m = metrics.run_metrics(raw, spec.road.n_lanes)
                values[start + i] = [m[k] for k in names]
            bar.update(len(part))
    return values, names


def summarise_matrix(values, names: list[str]) -> dict:
    """``{metric: {"mean", "low", "high", "n"}}`` of the columns of a per-run matrix, each
    with its interval (neolane.metrics.INTERVAL_KIND)."""
    from neolane.metrics import summarise_columns

    return summarise_columns({key: values[:, j] for j, key in enumerate(names)})


def _fmt(stat: dict, runs: int) -> str:
    """``mean [low, high]``, with ``(n=k)`` where fewer than ``runs`` runs have a value
    (no run has one: ``-``; the summary may come from JSON, where NaN is null)."""
    mean, low, high, n = stat["mean"], stat["low"], stat["high"], stat["n"]
    if mean is None or math.isnan(mean):
        return "-"
    text = f"{mean:.4g}" if math.isnan(low) else f"{mean:.4g} [{low:.4g}, {high:.4g}]"
    return text if n >= runs else f"{text} (n={n})"


def format_table(summary: dict) -> str:
    """A plain-text table: metrics by row, all / human / CAV by column, then the interval
    of each metric kind and the number of runs."""
    from neolane.metrics import (
        CLASS_NAMES, INTERVAL_KIND, INTERVAL_TEXT, PER_CLASS, PER_RUN, UNITS,
    )

    runs = max(s["n"] for s in summary.values())
    rows = [("metric", *CLASS_NAMES)]
    for m in PER_CLASS:
        unit = f" [{UNITS[m]}]" if m in UNITS else ""
        rows.append((m + unit, *(_fmt(summary[f"{m}_{c}"], runs) for c in CLASS_NAMES)))
    for m in PER_RUN:
        unit = f" [{UNITS[m]}]" if m in UNITS else ""
        rows.append((m + unit, _fmt(summary[m], runs), "", ""))
    widths = [max(len(r[j]) for r in rows) for j in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(f"{runs} runs; 95% intervals; (n=k): only k runs have a value")
    for kind, text in INTERVAL_TEXT.items():
        names = [m for m, k in INTERVAL_KIND.items() if k == kind] if kind != "bootstrap" \
            else ["every other metric"]
        lines.append(f"  {text}: {', '.join(names)}")
    return "\n".join(lines)


def json_head(spec, opts, summary: dict) -> dict:
    """The head of ``neolane run --json``: the run options, the spec, the road's geometry
    (``road``: its lanes as [lane, start_m, end_m] stretches, entrances, ramps and closures;
    settings.geometry.Geometry.road_json), every incident vehicle (``incidents``:
    Incident.all, the incident section's first; times in s, end null: never), the
    resolved V2X reception (``reception``: the profile's values where unset, null: none;
    ``ideal``: the paper's shared broadcast) and the summary over seeds."""
    import dataclasses

    from neolane.settings.geometry import Geometry

    det = spec.detection
    reception = {name: getattr(det, name) for name in RECEPTION} | {"ideal": det.ideal}
    return {"options": dataclasses.asdict(opts), "spec": spec.to_dict(),
            "road": Geometry.of(spec).road_json(),
            "incidents": [dataclasses.asdict(e) for e in spec.incident.all],
            "reception": reception, "summary": summary}



def _clean(obj):
    """JSON-safe: NaN becomes null."""
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


def write_json(out, head: dict, seeds: range, values, names: list[str]) -> None:
    """The JSON result, streamed: the head's entries, the seeds, then one run per line."""
    out.write("{\n")
    for key, value in head.items():
        out.write(f'  "{key}": {json.dumps(_clean(value))},\n')
    out.write('  "seeds": [')
    for start in range(0, len(seeds), 10_000):
        out.write(("" if start == 0 else ", ") +
                  ", ".join(map(str, seeds[start:start + 10_000])))
    out.write('],\n  "runs": [')
    for i, row in enumerate(values):
        run = {k: (None if v != v else float(v)) for k, v in zip(names, row.tolist())}
        out.write(("\n    " if i == 0 else ",\n    ") + json.dumps(run))
    out.write("\n  ]\n}\n")
