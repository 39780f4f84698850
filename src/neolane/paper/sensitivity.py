"""Sensitivity of every verdict to the choices the paper leaves open, one at a time around
a preset.

Each choice is a sweep file shipped in ``paper/sweeps/`` (the format of ``neolane
sweep``, runs.grid.read_sweep): its ``[grid]`` lists the values of the choice (one
setting), its ``[base]`` settings every one of its rows carries (a second setting that
must move with the first, or a single row of several settings with no grid). Each value
is one row: the paper's experiments on variations.STUDY_DESIGN with the choice set at
every point, except choices of the broadcast (``detection.*``), which only NEO reads, set
at NEO's points only. CHOICES orders the files as docs/sensitivity.md lists them.
"""

from __future__ import annotations

from pathlib import Path

from neolane.runs.grid import _flat_grid, read_sweep
from neolane.paper.variations import DEFAULT, Variation

SWEEPS = Path(__file__).parent / "sweeps"
"""The shipped sweep files, one per choice."""
CHOICES = {
    "MOBIL threshold": ("mobil-threshold",),
    "b_safe": ("b-safe", "b-safe-6"),
    "cooldown": ("cooldown",),
    "x_safe": ("x-safe",),
    "jam-tail rule": ("queue-speed", "queue-gap"),
    "broadcast": ("broadcast-period", "broadcast-window"),
    "noise convention": ("noise-scaling",),
    "insertion rule": ("insertion-decel", "insert-hold"),
    "annealing": ("anneal-distance",),
    "safety criterion": ("ego-check",),
    "lane-change model": ("lc-model-mobil", "lc-model-keep-right"),
    "persistence": ("persistence",),
    "accumulated speed gain": ("speed-gain-off", "speed-gain-lc2013"),
    "mandatory merges": ("merge-distance", "yield-decel"),
    "failure counts": ("drain",),
}
"""Each choice (docs/model.md) and its sweep files (SWEEPS/NAME.toml), in report order."""
NEO_ONLY_SECTION = "detection"
"""Settings of this section are read by NEO only (the incident broadcast)."""


def sweep_files() -> list[Path]:
    """The shipped sweep files in CHOICES order."""
    return [SWEEPS / f"{name}.toml" for names in CHOICES.values() for name in names]


def file_variations(path: Path, choice: str) -> tuple[list[Variation], int]:
    """The rows of one sweep file (one per grid value, or the base alone) and its runs per
    point."""
    sweep = read_sweep(str(path))
    base = _flat_grid(sweep.base)
    grid = _flat_grid(sweep.grid)
    if len(grid) > 1:
        raise ValueError(f"{path.name}: a sensitivity file varies one setting, got "
                         f"{', '.join(grid)}")
    rows = [base] if not grid else [{**base, name: value}
                                    for name, values in grid.items() for value in values]
    return [Variation(choice, row, neo_only=all(k.startswith(NEO_ONLY_SECTION + ".")
                                                for k in row)) for row in rows], \
        len(sweep.seeds)


def variations() -> tuple[list[Variation], int]:
    """Every row of the study, the preset itself first, and the fewest runs per point any
    file asks for."""
    rows, runs = [DEFAULT], []
    for choice, names in CHOICES.items():
        for name in names:
            vs, n = file_variations(SWEEPS / f"{name}.toml", choice)
            rows += vs
            runs.append(n)
    return rows, min(runs)
