"""Sweeps: a base of run settings (the ``neolane run`` options) times a factorial grid,
times a list of seeds. Every run is keyed by the hash of its fully resolved RunSpec and its
seed, not by its settings: two grid points with the same resolved parameters (e.g. model
labels whose weights coincide) are one run, labelled by the first; a run already in the
store a sweep writes to (from this sweep or an earlier one) is not simulated again."""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass

from neolane import config
from neolane.params import ParamError, RunSpec

RUN_SETTINGS = ("scenario", "incident", "inflow", "penetration", "routed_share", "model",
                "lambda_s", "lambda_p", "lambda_d", "lambda_m", "sigma_x", "sigma_v", "dt",
                "horizon")
"""Settings a sweep may set or vary (output options of ``neolane run`` are not run settings)."""


@dataclass(frozen=True)
class Run:
    """One run: its key, its settings, spec and seed.

    settings: the value of each of RUN_SETTINGS (the option default where not given; None
    means the scenario's or model's default), for labelling and grouping; parameter
    sections are not included: ``spec`` is what is simulated.
    """

    key: str
    settings: dict
    spec: RunSpec
    seed: int


def run_key(spec: RunSpec, seed: int) -> str:
    """Stable identity of a run: SHA-1 of the resolved spec and the seed."""
    text = json.dumps({"spec": spec.to_dict(), "seed": seed}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()


def make_run(settings: dict, seed: int) -> Run:
    """Resolve a settings dict to a Run: RUN_SETTINGS keys, and parameter sections as
    tables (``{"idm": {"T": 1.5}}``, as in a config file)."""
    plain = {k: v for k, v in settings.items() if not isinstance(v, dict)}
    sections = {k: v for k, v in settings.items() if isinstance(v, dict)}
    unknown = (set(plain) - set(RUN_SETTINGS)) | (set(sections) - set(config.SECTIONS))
    if unknown:
        raise ParamError(f"{sorted(unknown)[0]}: unknown sweep field (allowed: "
                         f"{', '.join(RUN_SETTINGS)}, and tables {', '.join(config.SECTIONS)})")
    merged = config.merge(config.merge(config.defaults(), plain), sections)
    spec = config.resolve(merged)
    clean = {k: merged[k] for k in RUN_SETTINGS}
    return Run(run_key(spec, seed), clean, spec, seed)


def expand(base: dict, grid: dict, seeds: list[int]) -> list[Run]:
    """Factorial product of ``grid`` (name -> list of values) over ``base``, times seeds."""
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ParamError(f"grid.{name}: must be a non-empty list, got {values!r}")
    names = list(grid)
    runs = []
    for combo in itertools.product(*(grid[n] for n in names)):
        point = {**base, **dict(zip(names, combo))}
        runs += [make_run(point, seed) for seed in seeds]
    return runs


def unique(runs: list[Run]) -> list[Run]:
    """Runs with duplicate keys removed (first kept), order preserved."""
    seen = set()
    out = []
    for r in runs:
        if r.key not in seen:
            seen.add(r.key)
            out.append(r)
    return out


def load_sweep(path: str) -> tuple[str, list[Run]]:
    """A sweep file: ``name``, ``runs`` (seeds per point), ``seed`` (first seed), ``[base]``
    and ``[grid]`` tables. Returns (name, runs)."""
    raw = config.load_toml(path)
    allowed = {"name", "runs", "seed", "base", "grid"}
    for key in raw:
        if key not in allowed:
            raise ParamError(f"{key}: unknown sweep field (allowed: {', '.join(sorted(allowed))})")
    n = raw.get("runs", 10)
    first = raw.get("seed", 0)
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ParamError(f"runs: must be an integer >= 1, got {n!r}")
    if not isinstance(first, int) or isinstance(first, bool) or first < 0:
        raise ParamError(f"seed: must be an integer >= 0, got {first!r}")
    base = raw.get("base", {})
    grid = raw.get("grid", {})
    if not isinstance(base, dict) or not isinstance(grid, dict):
        raise ParamError("base, grid: must be tables")
    return raw.get("name", "sweep"), unique(expand(base, grid, list(range(first, first + n))))
