"""Rows of a study: the paper's experiments re-run with a few settings changed, one row at a
time, each row checked with the reproduction's verdict rules (report.findings).

A :class:`Variation` changes some settings at the points of a Design (all points, or only
those whose runs NEO drives); a point it does not change is the preset's own run, with the
same key, so it is simulated once and shared by every row. Ablations (paper.ablations)
change NEO's weights; the sensitivity study (paper.sensitivity) changes the choices the
paper leaves open; the robustness study (paper.robustness) degrades the broadcast's
reception and lets the incident clear. A row is read on the runs it names only, so its baselines are the
human-only runs under the same settings (the pairing of the paper's experiments).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from neolane.runs.grid import Run, expand, unique
from neolane.paper.experiments import EXPERIMENTS, Design, Results, points
from neolane.paper.report import FINDING_NAMES, Finding, findings
from neolane.settings import ParamError

NEO = "neo"
STUDY_DESIGN = Design(inflows=(800.0, 1400.0), penetrations=(0.05, 0.2, 1.0),
                      noise=((0.0, 0.0), (250.0, 5.0)))
"""The points the verdicts read, at lower cost: the lowest and highest inflow of the
paper's grid, the lowest, base (0.2) and highest penetration (the penetration finding
compares the first and last rate), and the noise-free and the noisiest broadcast (the
two the detection finding compares)."""
STUDY_FILE = "{study}.json"
"""What a study command leaves beside the store: its preset and runs per point."""


@dataclass(frozen=True)
class Variation:
    """One row: ``settings`` (dotted names -> values) at the points it changes.

    choice: what is varied (a row group); neo_only: change only the runs of NEO's points
    (the other runs are the preset's own)."""

    choice: str
    settings: dict = field(default_factory=dict)
    neo_only: bool = False

    @property
    def label(self) -> str:
        """``name = value, ...`` (the preset as shipped when nothing is changed)."""
        if not self.settings:
            return "preset as shipped"
        return ", ".join(f"{k} = {_plain(v)}" for k, v in self.settings.items())


DEFAULT = Variation("default")
"""The preset itself."""


def _plain(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    return f"{value:g}" if isinstance(value, float) else str(value)


def _point_runs(v: Variation, point: dict, preset: str, n_runs: int) -> list[Run]:
    pt = {**point, "preset": preset}
    if v.settings and (not v.neo_only or pt["model"] == NEO):
        pt.update(v.settings)
    return _runs(tuple(pt.items()), n_runs)


@functools.lru_cache(maxsize=4096)
def _runs(point: tuple, n_runs: int) -> list[Run]:
    """The runs of a point (its settings as items), seeds 0..n_runs-1: rows share points,
    and a point is resolved once."""
    return expand(dict(point), {}, list(range(n_runs)))


def row_runs(v: Variation, preset: str, n_runs: int, design: Design,
             experiments=tuple(EXPERIMENTS)) -> list[Run]:
    """Every run a row reads (seeds 0..n_runs-1), without duplicates."""
    out = []
    for e in experiments:
        for pt in points(e, design):
            out += _point_runs(v, pt, preset, n_runs)
    return unique(out)


def study_runs(variations: list[Variation], preset: str, n_runs: int, design: Design,
               experiments=tuple(EXPERIMENTS)) -> list[Run]:
    """Every run of every row, without duplicates (shared runs once)."""
    return unique([r for v in variations
                   for r in row_runs(v, preset, n_runs, design, experiments)])


def is_preset_value(v: Variation, preset: str, design: Design) -> bool:
    """True when a row's settings are the preset's own at every point (same runs)."""
    if not v.settings:
        return True
    return {r.key for r in row_runs(v, preset, 1, design)} == \
        {r.key for r in row_runs(DEFAULT, preset, 1, design)}


@dataclass(frozen=True)
class Row:
    """A checked row: its variation, its stored runs (Results), their findings, how many
    of its runs are stored and wanted, and whether its settings are the preset's own."""

    variation: Variation
    results: Results
    findings: list
    stored: int
    wanted: int
    preset_value: bool

    @property
    def complete(self) -> bool:
        """True when every run of the row is stored (only complete rows are compared)."""
        return self.stored == self.wanted


def check_rows(store, variations: list[Variation], preset: str, n_runs: int,
               design: Design, experiments=tuple(EXPERIMENTS)) -> list[Row]:
    """Each row's findings on its stored runs (a row with missing runs is read on what is
    stored, and says so)."""
    out = []
    for v in variations:
        keys = {r.key for r in row_runs(v, preset, n_runs, design, experiments)}
        table = store.table(keys)
        res = Results(table)
        out.append(Row(v, res, findings(res, experiments, design), len(table["key"]),
                       len(keys), is_preset_value(v, preset, design)))
    return out


def write_study_file(out: Path, study: str, preset: str, n_runs: int, **extra) -> Path:
    """Record a study's preset, runs per point (and ``extra``, e.g. a reproduction's
    horizon) beside its store, for ``neolane report``."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / STUDY_FILE.format(study=study)
    info = {"study": study, "preset": preset, "runs": n_runs, **extra}
    path.write_text(json.dumps(info) + "\n", encoding="utf-8")
    return path


def check_folder(folder: Path, preset: str) -> None:
    """ParamError when ``folder`` holds a study of another preset (one folder, one preset:
    its pages pair the reproduction with the studies found beside it)."""
    for study in ("reproduce", "ablations", "sensitivity", "robustness"):
        info = read_study_file(folder, study)
        if info is not None and info["preset"] != preset:
            raise ParamError(f"out: {folder} holds the {study} runs of the preset "
                             f"{info['preset']}; give the preset {preset} its own folder")


def read_study_file(folder: Path, study: str) -> dict | None:
    """What :func:`write_study_file` recorded, or None when the study has not run there."""
    path = folder / STUDY_FILE.format(study=study)
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None


# --- comparing rows -------------------------------------------------------------------------

def by_name(row: Row) -> dict[str, Finding]:
    """A row's findings by short name."""
    return {f.name: f for f in row.findings}


def cell(f: Finding | None, reference: Finding | None) -> str:
    """A matrix cell: the verdict (bold when it differs from the reference row's) and its
    key number."""
    if f is None:
        return "n/a"
    verdict = f"**{f.verdict}**" if reference and f.verdict != reference.verdict \
        else f.verdict
    return f"{verdict} ({f.key})"


def shift(f: Finding, reference: Finding) -> float:
    """How far a row moves a finding's key value from the reference row's (absolute)."""
    if not (math.isfinite(f.value) and math.isfinite(reference.value)):
        return 0.0
    return abs(f.value - reference.value)


def matrix(rows: list[Row]) -> str:
    """The verdict matrix (markdown): rows choice = value, columns the findings; the first
    row is the reference."""
    names = [n for n in FINDING_NAMES if any(n in by_name(r) for r in rows)]
    ref = by_name(rows[0])
    lines = ["| choice = value | " + " | ".join(names) + " | runs |",
             "|---|" + "---|" * (len(names) + 1)]
    for r in rows:
        f = by_name(r)
        label = r.variation.label + (" (the preset's value)" if r.variation.settings
                                     and r.preset_value else "")
        runs = f"{r.stored}" if r.complete else f"{r.stored}/{r.wanted}"
        cells = [cell(f.get(n), ref.get(n) if r is not rows[0] else None) if r.complete
                 else "not run yet" for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {runs} |")
    return "\n".join(lines)


def robust(rows: list[Row]) -> list[str]:
    """Findings that hold in every complete row (none when the preset's row is not)."""
    done = [r for r in rows if r.complete]
    if not rows or not rows[0].complete:
        return []
    return [n for n in FINDING_NAMES
            if all(n in by_name(r) and by_name(r)[n].verdict == "holds" for r in done)]


RANK = {"does not hold": 0, "mixed": 1, "holds": 2}
"""Verdicts from worst to best."""


def explain(name: str, rows: list[Row]) -> tuple[Row, Finding] | None:
    """The row that explains why a finding does not hold in the reference row (rows[0]):
    among the rows (not at the preset's own value) with the best verdict better than the
    reference's, the one moving its key number most; None when no row improves it."""
    ref = by_name(rows[0]).get(name)
    if ref is None or not rows[0].complete:
        return None
    cands = [(r, by_name(r)[name]) for r in rows[1:]
             if name in by_name(r) and not r.preset_value and r.complete
             and RANK[by_name(r)[name].verdict] > RANK[ref.verdict]]
    if not cands:
        return None
    top = max(RANK[f.verdict] for _, f in cands)
    return max(((r, f) for r, f in cands if RANK[f.verdict] == top),
               key=lambda c: shift(c[1], ref))
