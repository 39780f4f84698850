"""The studies beside the reproduction (ablations, sensitivity, robustness): their runs, and
their rows read back from a preset's result folder.

A preset's folder (``neolane reproduce --out DIR``) holds one store, ``results.duckdb``,
shared by the reproduction and the studies: a row's unchanged points are runs the
reproduction already made (the study design is a subset of the paper's grid), so they
are simulated once. Each study leaves ``STUDY.json`` (its preset and runs per point) beside
the store, for ``neolane report``.
"""

from __future__ import annotations

from pathlib import Path

from neolane.paper import ablations
from neolane.paper import experiments as paper
from neolane.paper import robustness, sensitivity
from neolane.runs.store import Store
from neolane.paper.variations import (
    STUDY_DESIGN, Row, check_rows, read_study_file, study_runs, write_study_file,
)
from neolane.settings import ParamError
from neolane.settings.run import MAX_SEEDS, PRESETS

STORE = "results.duckdb"
STUDIES = ("ablations", "sensitivity", "robustness")
DEFAULT_RUNS = {"ablations": 100}
"""Runs per point of a study when none is given (sensitivity, robustness: their sweep
files')."""


def rows_of(study: str) -> tuple[list, int]:
    """A study's variations (the preset first) and its default runs per point."""
    if study == "ablations":
        return list(ablations.ABLATIONS), DEFAULT_RUNS["ablations"]
    if study == "sensitivity":
        return sensitivity.variations()
    if study == "robustness":
        return robustness.variations()
    raise ValueError(f"study: must be one of {', '.join(STUDIES)}, got {study!r}")


def check_runs(n_runs: int) -> None:
    """ParamError unless ``n_runs`` is a valid number of runs per point."""
    if isinstance(n_runs, bool) or not isinstance(n_runs, int) or not 1 <= n_runs <= MAX_SEEDS:
        raise ParamError(f"runs: must be an integer in [1, {MAX_SEEDS}], got {n_runs!r}")


def check_preset(preset: str) -> None:
    """ParamError unless ``preset`` is a shipped preset."""
    if preset not in PRESETS:
        raise ParamError(f"preset: must be one of {', '.join(PRESETS)}, got {preset!r}")


def runs(study: str, preset: str, n_runs: int | None = None) -> tuple[list[list], int]:
    """The runs of a study under a preset, row by row (each row's runs not in an earlier
    row; run in this order, an interrupted study leaves whole rows, the preset's first),
    and the runs per point used."""
    check_preset(preset)
    variations, default = rows_of(study)
    n_runs = default if n_runs is None else n_runs
    check_runs(n_runs)
    seen, out = set(), []
    for v in variations:
        new = [r for r in study_runs([v], preset, n_runs, STUDY_DESIGN) if r.key not in seen]
        seen.update(r.key for r in new)
        out.append(new)
    return out, n_runs


def record(folder: Path, study: str, preset: str, n_runs: int) -> Path:
    """Leave STUDY.json beside the store."""
    return write_study_file(folder, study, preset, n_runs)


def read_rows(folder: Path, study: str) -> tuple[str, int, list[Row]] | None:
    """(preset, runs per point, checked rows) of a study stored in a preset's folder, or
    None when the study has not run there."""
    info = read_study_file(folder, study)
    if info is None or not (folder / STORE).exists():
        return None
    variations, _ = rows_of(study)
    with Store(folder / STORE, create=False) as store:
        rows = check_rows(store, variations, info["preset"], info["runs"], STUDY_DESIGN)
    return info["preset"], info["runs"], rows


def read_reproduction(folder: Path) -> tuple[str, int, paper.Results | None, list] | None:
    """(preset, runs per point, Results, experiments) of the reproduction in a preset's
    folder, Results None while some of its runs are missing; None when it has not run
    there."""
    info = read_study_file(folder, "reproduce")
    if info is None or not (folder / STORE).exists():
        return None
    experiments = info.get("experiments", list(paper.EXPERIMENTS))
    keys = {r.key for r in paper.runs(experiments, info["runs"], info.get("horizon"),
                                      info["preset"])}
    with Store(folder / STORE, create=False) as store:
        table = store.table(keys)
    complete = len(table["key"]) == len(keys)
    return (info["preset"], info["runs"], paper.Results(table) if complete else None,
            experiments)
