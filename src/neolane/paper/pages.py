"""The documentation pages of the studies, from the preset folders that hold them:
``reproduction.md`` (both presets' findings side by side, each failing verdict with the
ablation or sensitivity row that explains it), ``ablations.md`` (table, figure, which
component carries each finding), ``sensitivity.md`` (the verdict matrix) and
``robustness.md`` (matrix, figure, the worst degradation each finding survives). Every
number is computed from the stores; nothing is typed in."""

from __future__ import annotations

import shutil
from pathlib import Path

from neolane.paper import ablations, robustness
from neolane.paper.report import FINDING_NAMES, KEY_NUMBERS, findings
from neolane.paper.studies import read_reproduction, read_rows
from neolane.paper.variations import (
    RANK, STUDY_DESIGN, by_name, explain, matrix, robust,
)

RULES = ("Verdict rules (the reproduction's, fixed before the data was seen): *holds* when "
         "every stated comparison is true, *does not hold* when none is, *mixed* otherwise; "
         "comparisons use the means, 'improves' needs the 95% interval above 0.")


def _design_text(n_runs: int) -> str:
    d = STUDY_DESIGN
    return (f"{n_runs} runs (seeds 0-{n_runs - 1}) per point, on the points the verdicts "
            f"read: inflows {', '.join(f'{q:g}' for q in d.inflows)} veh/h/lane, "
            f"penetrations {', '.join(f'{p:g}' for p in d.penetrations)}, both incidents, "
            f"broadcast noise (σx, σv) = "
            + " and ".join(f"({sx:g} m, {sv:g} m/s)" for sx, sv in d.noise)
            + ". The verdicts pool these points as the reproduction pools the full grid, so "
              "a key number here need not equal the reproduction's.")


def _stored_by(study: str, folder: Path, preset: str, n_runs: int) -> str:
    return f"Runs: `neolane {study} --preset {preset} --runs {n_runs} --out {folder}`. "


KEYS = "Key numbers: " + "; ".join(f"*{n}*: {t}" for n, t in KEY_NUMBERS.items()) + "."
CELLS = ("Cells: verdict (key number); a verdict in **bold** differs from the preset's "
         "(first row). `runs`: stored runs of the row (stored/wanted when runs are "
         "missing). " + KEYS)


def sensitivity_page(folders: list[Path], out: Path, command: str) -> str | None:
    """``sensitivity.md`` for the presets whose folders hold the study, or None."""
    studies = [(f, *s) for f in folders if (s := read_rows(f, "sensitivity"))]
    if not studies:
        return None
    lines = ["# Sensitivity of the findings to the choices the paper leaves open", "",
             f"Pages written by `{command}`. One choice at a time is moved away from the preset "
             "(rows: choice = value; the shipped sweep files "
             "`src/neolane/paper/sweeps/*.toml`, docs/model.md for each choice); "
             "choices of the incident broadcast (`detection.*`) change NEO's runs only, "
             "every other choice changes every run, the human-only baselines included "
             "(gains stay paired under the same settings).", "", RULES, ""]
    for folder, preset, n_runs, rows in studies:
        lines += [f"## Preset `{preset}`", "", _stored_by("sensitivity", folder, preset, n_runs),
                  _design_text(n_runs), "", CELLS, "", matrix(rows), ""]
        keep, done = robust(rows), sum(r.complete for r in rows)
        scope = "" if done == len(rows) else f" (of the {done} complete rows of {len(rows)})"
        lines.append(f"Findings that hold under every variation{scope}: "
                     + (", ".join(keep) if keep else "none") + ".")
        moved = _moved(rows)
        steady = [n for n in by_name(rows[0]) if n not in moved]
        if done == len(rows):
            lines.append("Verdicts that no variation changes: "
                         + (", ".join(steady) if steady else "none") + ".")
        if moved:
            lines += ["", "Verdicts that some variation changes:", ""]
            lines += [f"- {name}: {', '.join(labels)}" for name, labels in moved.items()]
        lines.append("")
    return "\n".join(lines)


def robustness_page(folders: list[Path], out: Path, command: str) -> str | None:
    """``robustness.md`` and its figure (``out/figures/robustness.png``) for the presets
    whose folders hold the study, or None."""
    studies = [(f, *s) for f in folders if (s := read_rows(f, "robustness"))]
    if not studies:
        return None
    (out / "figures").mkdir(parents=True, exist_ok=True)
    paths = robustness.figure({p: rows for _, p, _, rows in studies}, out / "figures")
    labels = "; ".join(f"{title}: {label}" for title, label, _ in robustness.QUANTITIES)
    lines = ["# Robustness of the findings to the V2X reception and to an incident that "
             "clears", "",
             f"Pages written by `{command}`. One degradation at a time is applied to the "
             "preset (rows: setting = value; the shipped sweep files "
             "`src/neolane/paper/sweeps/robustness/*.toml`; docs/model.md, \"V2X reception\" "
             "and \"Incidents with a lifetime and several incidents\"): the broadcast's "
             "latency, loss and range (each alone, the others ideal), the named V2X profiles, "
             "and the incident removed at 600 s, half the horizon. The reception rows "
             "(`detection.*`) change NEO's runs only, since only NEO reads the broadcast; the "
             "incident that clears changes every run, the human-only baselines included "
             "(gains stay paired under the same settings).", "", RULES, "",
             f"![Robustness to the V2X reception](figures/{paths[0].name})", "",
             f"The figure, per preset (one line each, 95% intervals over seeds): {labels}; "
             "against the latency, the loss and the range (the whole road first).", ""]
    for folder, preset, n_runs, rows in studies:
        lines += [f"## Preset `{preset}`", "", _stored_by("robustness", folder, preset, n_runs),
                  _design_text(n_runs), "", CELLS, "", matrix(rows), "",
                  "The worst degradation under which each finding still holds: along each "
                  "axis, from the least degraded value, a finding holds up to a value when "
                  "its verdict is *holds* there and at every less degraded value.", "",
                  robustness.worst_table(rows), ""]
        keep, done = robust(rows), sum(r.complete for r in rows)
        scope = "" if done == len(rows) else f" (of the {done} complete rows of {len(rows)})"
        lines += [f"Findings that hold under every degradation{scope}: "
                  + (", ".join(keep) if keep else "none") + ".", ""]
    return "\n".join(lines)


def _moved(rows) -> dict[str, list[str]]:
    ref = by_name(rows[0])
    out = {}
    for r in (r for r in rows[1:] if r.complete and rows[0].complete):
        for name, f in by_name(r).items():
            if name in ref and f.verdict != ref[name].verdict:
                out.setdefault(name, []).append(f"{r.variation.label} ({f.verdict})")
    return out


def ablations_page(folders: list[Path], out: Path, command: str) -> str | None:
    """``ablations.md`` and its figure (``out/figures/ablations.png``) for the presets whose
    folders hold the study, or None."""
    studies = [(f, *s) for f in folders if (s := read_rows(f, "ablations"))]
    if not studies:
        return None
    (out / "figures").mkdir(parents=True, exist_ok=True)
    paths = ablations.figure({p: rows for _, p, _, rows in studies},
                             {p: [r.results for r in rows] for _, p, _, rows in studies},
                             out / "figures")
    lines = ["# Ablations of NEO", "",
             f"Pages written by `{command}`. Each row changes NEO's runs only (lane-change "
             "weights of the CAVs driven by NEO); the human-only baselines and Altruistic "
             "MOBIL are the preset's own runs.", "", RULES, "",
             f"![Ablations of NEO](figures/{paths[0].name})", ""]
    for folder, preset, n_runs, rows in studies:
        lines += [f"## Preset `{preset}`", "", _stored_by("ablations", folder, preset, n_runs),
                  _design_text(n_runs), "", CELLS,
                  "", matrix(rows), "", "Which component carries each finding "
                  "(the removal row that moves its key number most):", ""]
        lines += [f"- {s}" for s in ablations.carriers(rows)]
        lines.append("")
    return "\n".join(lines)


def reproduction_page(folders: list[Path], out: Path, command: str) -> str | None:
    """``reproduction.md``: every preset's findings side by side; for a finding that does
    not hold, the ablation or sensitivity row that explains it; the figures of the
    ``realistic`` preset (or the last one) embedded, every preset's report one link away.
    Copies each preset's report.md and figures to ``out/figures/PRESET/``."""
    found = [(f, r) for f in folders if (r := read_reproduction(f))]
    repro = [(f, r) for f, r in found if r[2] is not None]
    if not repro:
        return None  # a reproduction with missing runs gives no page
    columns, studies, links = [], [], []
    for folder, (preset, n_runs, res, experiments) in repro:
        columns.append((preset, n_runs, {f.name: f for f in findings(res, experiments)}))
        studies.append([(s, got[2]) for s in ("ablations", "sensitivity")
                        if (got := read_rows(folder, s))])
        dest = out / "figures" / preset
        dest.mkdir(parents=True, exist_ok=True)
        for p in sorted(folder.glob("fig*.*")) + [folder / "report.md"]:
            if p.exists():
                shutil.copy2(p, dest / p.name)
        links.append(f"[`{preset}`](figures/{preset}/report.md)")
    head = "| paper's finding | " + " | ".join(
        f"`{p}` ({n} runs per point)" for p, n, _ in columns) + " | what explains a verdict " \
        "that does not hold |"
    lines = ["# Reproduction of the paper's four experiments, both presets", "",
             f"Pages written by `{command}`, from the runs of "
             + ", ".join(f"`neolane reproduce --preset {p} --runs {n} --out {f}`"
                         for f, (p, n, _, _) in repro)
             + "".join(f" (the reproduction of `{r[0]}` in {f} is not complete yet: rerun "
                       f"`neolane reproduce --preset {r[0]} --runs {r[1]} --out {f}`)"
                       for f, r in found if r[2] is None)
             + ". The preset `paper` is the paper's model read "
             "literally; `realistic` adds the rules that make lane changes credible "
             "(docs/model.md). Every number is a mean with its 95% interval over seeds; "
             "gains are paired against the human-only baseline under the same preset.",
             "", RULES, "",
             "The last column names, for each preset where the finding does not hold, "
             "the row of the ablation (docs/ablations.md) or sensitivity "
             "(docs/sensitivity.md) study with the best verdict better than the preset's "
             "(of those, the one that moves its key number most; ablations first on a "
             "tie), with that study's key numbers (on its smaller design) for the row and "
             "for the preset. " + KEYS, "",
             head, "|---|" + "---|" * (len(columns) + 1)]
    for name in FINDING_NAMES:
        got = [c[2].get(name) for c in columns]
        if not any(got):
            continue
        claim = next(f.claim for f in got if f)
        cells = [f"**{f.verdict}**: {f.numbers}" if f else "n/a" for f in got]
        why = [f"`{preset}`: {text}" for (preset, _, _), f, st in zip(columns, got, studies)
               if f is not None and f.verdict != "holds" and (text := _why(name, f.verdict, st))]
        lines.append(f"| {claim} | " + " | ".join(cells) + f" | {'; '.join(why) or '-'} |")
    last = repro[-1][1][0] if not any(r[1][0] == "realistic" for r in repro) else "realistic"
    lines += ["", "## Figures and tables", "",
              "Each preset's full report (figures, the numbers behind them): "
              + ", ".join(links) + f". The figures of `{last}`:", ""]
    for p in sorted((out / "figures" / last).glob("fig*.png")):
        lines += [f"![{p.stem}](figures/{last}/{p.name})", ""]
    return "\n".join(lines)


def _why(name: str, verdict: str, studies: list) -> str | None:
    """The explaining row of a failing finding over a preset's studies: the row with the
    best verdict (ablations first on a tie), with its key number and the preset's on the
    study's design."""
    ran = [study for study, _ in studies]
    if not ran:
        return "not explained yet: no ablation or sensitivity study of this preset was run"
    hits = []
    for study, rows in studies:
        hit = explain(name, rows)
        if hit:
            hits.append((RANK[hit[1].verdict], study, hit, by_name(rows[0])[name]))
    if not hits:
        bases = [(study, by_name(rows[0])[name]) for study, rows in studies
                 if name in by_name(rows[0])]
        better = [(st, b) for st, b in bases if RANK[b.verdict] > RANK[verdict]]
        if better:
            study, b = better[0]
            return (f"on the {study} study's smaller design the preset itself gives "
                    f"{b.verdict} ({b.key}); no row improves on that")
        missing = [s for s in ("ablations", "sensitivity") if s not in ran]
        return (f"no row of the {' or '.join(ran)} study improves its verdict"
                + (f" (the {' and '.join(missing)} study not run yet)" if missing else ""))
    _, study, (row, f), base = max(hits, key=lambda h: h[0])  # first of the best
    return (f"{f.verdict} with {row.variation.label} ({study}): {f.key}, against "
            f"{base.key} ({base.verdict}) on that study's design")


PAGES = {"reproduction": reproduction_page, "ablations": ablations_page,
         "sensitivity": sensitivity_page, "robustness": robustness_page}


def write_pages(folders: list[Path], out: Path, command: str,
                only: str | None = None) -> list[Path]:
    """Write every page (or ``only`` that one) the folders have data for into ``out``;
    their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, page in PAGES.items():
        if only not in (None, name):
            continue
        text = page(folders, out, command)
        if text is not None:
            name = f"{name}.md"
            (out / name).write_text(text + "\n", encoding="utf-8")
            written.append(out / name)
    return written
