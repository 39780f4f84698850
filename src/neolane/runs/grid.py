"""Sweeps: a base of run settings (the ``neolane run`` options) times a factorial grid,
times a list of seeds. Every run is keyed by the hash of its fully resolved RunSpec and its
seed, not by its settings: two grid points with the same resolved parameters (e.g. model
labels whose weights coincide) are one run, labelled by the first; a run already in the
store a sweep writes to (from this sweep or an earlier one) is not simulated again."""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass

from neolane.settings import ParamError, RunSpec
from neolane.settings.resolve import SWEEP_OPTIONS, layer, load_toml, resolve
from neolane.settings.run import MAX_SEED, MAX_SEEDS


@dataclass(frozen=True)
class Run:
    """One run: its key, its labels, spec and seed.

    labels: the run options it was made from (scenario, incident, model; None means the
    scenario's default), for labelling and grouping; ``spec`` is what is simulated, and
    every one of its settings is a column of the store.
    """

    key: str
    labels: dict
    spec: RunSpec
    seed: int


def run_key(spec: RunSpec, seed: int) -> str:
    """Stable identity of a run: SHA-1 of the resolved spec and the seed (the JSON text
    ``{"seed": seed, "spec": spec}`` with sorted keys)."""
    return _key(_spec_text(spec), seed)


UNKEYED_AT_DEFAULT = (("idm", "v0_spread", 0.0), ("lc", "speed_gain_threshold", 0.0),
                      ("road", "onramps", ()), ("road", "offramps", ()),
                      ("road", "closures", ()), ("incident", "start", 0.0),
                      ("incident", "end", None), ("incident", "extra", ()),
                      ("detection", "profile", "ideal"), ("detection", "latency", 0.0),
                      ("detection", "loss", 0.0), ("detection", "burst", None),
                      ("detection", "range", None), ("detection", "max_age", None))
"""Settings added after stores were first written: left out of the run key while at their
default (the behaviour of the runs before them: the corridor lists while empty), so those
stores stay valid."""


def _spec_text(spec: RunSpec) -> str:
    d = spec.to_dict()
    for section, name, default in UNKEYED_AT_DEFAULT:
        if d[section][name] == default:
            del d[section][name]
    return json.dumps(d, sort_keys=True)


def _key(spec_text: str, seed: int) -> str:
    """run_key from the spec's JSON text, computed once per grid point."""
    return hashlib.sha1(f'{{"seed": {seed}, "spec": {spec_text}}}'.encode()).hexdigest()


def resolve_point(settings: dict) -> tuple[RunSpec, dict]:
    """The spec and labels of a sweep point: run options of SWEEP_OPTIONS, aliases
    (``inflow``), dotted keys (``lc.x_safe``) and tables (``{"idm": {"T": 1.5}}``)."""
    flat = layer(settings, allowed_options=SWEEP_OPTIONS)
    spec, opts = resolve(flat)
    return spec, {name: getattr(opts, name) for name in SWEEP_OPTIONS}


def make_run(settings: dict, seed: int) -> Run:
    """Resolve a sweep point (see :func:`resolve_point`) and a seed to a Run."""
    spec, labels = resolve_point(settings)
    return Run(run_key(spec, seed), labels, spec, seed)


def expand(base: dict, grid: dict, seeds: list[int]) -> list[Run]:
    """Factorial product of ``grid`` (name -> list of values; a table of such lists for a
    section, e.g. ``{"lc": {"x_safe": [50, 100]}}``) over ``base``, times seeds."""
    grid = _flat_grid(grid)
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ParamError(f"grid.{name}: must be a non-empty list, got {values!r}")
    names = list(grid)
    runs = []
    for combo in itertools.product(*(grid[n] for n in names)):
        spec, labels = resolve_point({**base, **dict(zip(names, combo))})
        text = _spec_text(spec)
        runs += [Run(_key(text, seed), labels, spec, seed) for seed in seeds]
    return runs


def _flat_grid(grid: dict) -> dict:
    """Section tables of a grid as dotted names (``lc.x_safe``)."""
    out = {}
    for name, values in grid.items():
        if isinstance(values, dict):
            out.update({f"{name}.{k}": v for k, v in values.items()})
        else:
            out[name] = values
    return out


def unique(runs: list[Run]) -> list[Run]:
    """Runs with duplicate keys removed (first kept), order preserved."""
    seen = set()
    out = []
    for r in runs:
        if r.key not in seen:
            seen.add(r.key)
            out.append(r)
    return out


MAX_SWEEP_RUNS = 1_000_000
"""Most runs (points x seeds) one sweep or reproduction may hold."""
SWEEP_NAME = re.compile(r"[^\W_][\w.-]{0,99}")
"""A sweep name: a plain file name of letters, digits, '_', '.', '-', starting with a
letter or digit, at most 100 characters."""
SWEEP_FIELDS = ("name", "runs", "seed", "base", "grid")


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: name, seeds (the list of seeds of every point), base and grid
    tables, and the number of runs it asks for (points x seeds)."""

    name: str
    seeds: list
    base: dict
    grid: dict
    total: int


def _integer(raw: dict, key: str, default: int, lo: int, hi: int) -> int:
    value = raw.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ParamError(f"{key}: must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def read_sweep(path: str) -> Sweep:
    """A sweep file (``name``, ``runs`` seeds per point, ``seed`` the first, ``[base]`` and
    ``[grid]`` tables), checked before its grid is expanded: known fields, ``name`` a plain
    file name, the seeds within the range the noise streams support, at most
    MAX_SWEEP_RUNS runs."""
    raw = load_toml(path, "sweep")
    for key in raw:
        if key not in SWEEP_FIELDS:
            raise ParamError(f"{key}: unknown sweep field (allowed: "
                             f"{', '.join(sorted(SWEEP_FIELDS))})")
    name = raw.get("name", "sweep")
    if not isinstance(name, str) or not SWEEP_NAME.fullmatch(name):
        raise ParamError("name: must be a plain file name (letters, digits, '_', '.', '-', "
                         f"starting with a letter or digit, at most 100), got {name!r}")
    n = _integer(raw, "runs", 10, 1, MAX_SEEDS)
    first = _integer(raw, "seed", 0, 0, MAX_SEED - n)
    base, grid = raw.get("base", {}), raw.get("grid", {})
    if not isinstance(base, dict) or not isinstance(grid, dict):
        raise ParamError("base, grid: must be tables")
    points = 1
    for values in grid.values():
        for v in (values.values() if isinstance(values, dict) else [values]):
            points *= len(v) if isinstance(v, list) and v else 1
    if points * n > MAX_SWEEP_RUNS:
        raise ParamError(f"grid: {points:,} points x {n:,} runs is more than "
                         f"{MAX_SWEEP_RUNS:,} runs")
    return Sweep(name, list(range(first, first + n)), base, grid, points * n)


def sweep_runs(sweep: Sweep) -> list[Run]:
    """Every run of a checked sweep, without duplicates."""
    return unique(expand(sweep.base, sweep.grid, sweep.seeds))


def load_sweep(path: str) -> tuple[str, list[Run]]:
    """A sweep file's name and runs (:func:`read_sweep`, :func:`sweep_runs`)."""
    sweep = read_sweep(path)
    return sweep.name, sweep_runs(sweep)
