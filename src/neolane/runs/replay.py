"""Exact replay of a stored run (``neolane replay``): the run's spec is rebuilt from its
row (one column per setting, store.setting_columns), checked against the run key (the hash
of the spec the sweep simulated and its seed), simulated again with its trajectories
recorded, and its metrics compared with the stored ones bit for bit. Only a replay that
matches writes its outputs (:func:`write_outputs`): trajectories, time-space diagram and
the resolved configuration.

A run is named by its key (or a unique prefix of it), optionally with another seed of the
same point, or by a configuration file and a seed (``--config``, e.g. the ``run.config.toml``
a replay writes): the settings resolve to a spec whose key is looked up in the store.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from neolane.errors import OutputError
from neolane.runs.grid import run_key
from neolane.runs.store import LABEL_COLUMNS, Store
from neolane.metrics import metric_names, run_metrics
from neolane.settings import SECTIONS, SPEC_SETTINGS, ParamError, RunOptions, RunSpec

MIN_PREFIX = 6
"""Fewest characters of a key prefix naming a run."""


@dataclass(frozen=True)
class StoredRun:
    """A stored run: key, seed, the spec rebuilt from its setting columns, its labels
    (scenario, incident, model, preset), the version and engine that made it and its
    metrics (None where stored as NULL)."""

    key: str
    seed: int
    spec: RunSpec
    labels: dict
    version: str
    engine: str
    metrics: dict


def spec_of_row(row: dict) -> RunSpec:
    """The RunSpec whose settings are the row's setting columns (every setting of a
    RunSpec is one column, so the row determines the spec)."""
    fields: dict[str, dict] = {}
    for s in SPEC_SETTINGS:
        fields.setdefault(s.section, {})[s.name] = s.check(row[s.column], s.column)
    return RunSpec(**{name: SECTIONS[name](**values) for name, values in fields.items()})


def _stored(row: dict) -> StoredRun:
    spec = spec_of_row(row)
    if run_key(spec, row["seed"]) != row["key"]:
        raise ParamError(f"replay: the settings stored for run {row['key']} do not hash to its "
                         "key (the row was edited, or written by another neolane version)")
    return StoredRun(row["key"], row["seed"], spec, {c: row[c] for c, _ in LABEL_COLUMNS},
                     row["version"], row["engine"], {m: row[m] for m in metric_names()})


def _rows(store: Store, where: str, params: list) -> list[dict]:
    names, rows = store.select(f"SELECT * FROM runs WHERE {where}", params)
    return [dict(zip(names, r)) for r in rows]


def find(store: Store, key: str | None = None, seed: int | None = None,
         spec: RunSpec | None = None) -> StoredRun:
    """The stored run named by ``key`` (a key or a unique prefix of at least MIN_PREFIX
    characters), with ``seed`` the run of the same point with that seed; or the run of
    ``spec`` and ``seed``. ParamError naming what is not stored."""
    if key is not None:
        if len(key) < MIN_PREFIX:
            raise ParamError(f"key: give at least {MIN_PREFIX} characters of a run key, "
                             f"got {key!r}")
        rows = _rows(store, "starts_with(key, ?)", [key])
        if not rows:
            raise ParamError(f"key: no run of {store.path} has a key starting with {key!r}")
        if len(rows) > 1:
            raise ParamError(f"key: {key!r} starts {len(rows)} keys of {store.path}; give more "
                             "characters")
        run = _stored(rows[0])
        if seed is None or seed == run.seed:
            return run
        spec = run.spec
    wanted = run_key(spec, seed)
    rows = _rows(store, "key = ?", [wanted])
    if not rows:
        raise ParamError(f"seed: {store.path} holds no run of these settings with seed {seed} "
                         f"(key {wanted})")
    return _stored(rows[0])


@dataclass(frozen=True)
class Replayed:
    """A stored run simulated again: the stored run, its recording (engine.Recording) and
    the metrics that differ from the stored ones as (name, stored, replayed)."""

    run: StoredRun
    recording: object
    differences: list


def same_bits(stored, replayed) -> bool:
    """A stored metric (None for NULL) equals a replayed one bit for bit (NaN as NULL)."""
    if stored is None:
        return replayed != replayed
    return np.float64(stored).view(np.uint64) == np.float64(replayed).view(np.uint64)


def replay(run: StoredRun, record_every: int) -> Replayed:
    """Simulate the run again, recording every ``record_every`` steps, and compare its
    metrics with the stored ones."""
    from neolane import engine

    rec = engine.simulate_recorded(run.spec, run.seed, record_every)
    new = run_metrics(rec.metrics, run.spec.road.n_lanes)
    diffs = [(m, run.metrics[m], new[m]) for m in metric_names()
             if not same_bits(run.metrics[m], new[m])]
    return Replayed(run, rec, diffs)


def difference_report(r: Replayed, version: str) -> str:
    """What differs, one line per metric (exact values, hexadecimal bits)."""
    run = r.run
    lines = [f"replay: {len(r.differences)} of {len(run.metrics)} metrics of run {run.key} "
             f"(seed {run.seed}, stored by neolane {run.version}, {run.engine}) differ from "
             f"this replay (neolane {version}):"]
    for name, stored, new in r.differences:
        s = "NULL" if stored is None else f"{stored!r} ({float(stored).hex()})"
        lines.append(f"  {name}: stored {s}, replayed {float(new)!r} ({float(new).hex()})")
    return "\n".join(lines)


def options(run: StoredRun) -> RunOptions:
    """The run options that make ``neolane run`` simulate this run's spec and seed."""
    lab = run.labels
    return RunOptions(scenario=lab["scenario"], incident=lab["incident"], model=lab["model"],
                      preset=lab["preset"], seed=run.seed, seeds=1)


def write_outputs(r: Replayed, out: Path, trajectories: str = ".csv") -> list[Path]:
    """Write a replayed run's outputs into the folder ``out``: trajectories (FCD columns,
    ``trajectories`` .csv, .parquet or .xml for SUMO FCD XML) and its lane changes, the
    time-space diagram, the viewer page run.html (neolane.viewer) and run.config.toml
    (``neolane run --config`` and ``neolane replay --config`` take it); the paths
    written."""
    from neolane import outputs

    run = r.run
    title = outputs.run_title(run.spec, run.labels["scenario"], run.labels["model"],
                              run.seed) + f", run {run.key[:10]}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"out: cannot write into {out}: {e.strerror or e}") from None
    written = outputs.write(r.recording, run.spec, {
        "trajectories": out / f"trajectories{trajectories}", "plot": out / "time_space.png",
        "view": out / "run.html"}, title)
    return [*written, outputs.write_config(out / "run.config.toml", run.spec, options(run))]
