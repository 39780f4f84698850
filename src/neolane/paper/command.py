"""``neolane reproduce | ablations | sensitivity | robustness | report``: the parsers and handlers of
the paper's programme."""

from __future__ import annotations

import argparse
from pathlib import Path

from neolane.runs.launch import add_execution_options, execute_into
from neolane.settings.run import MAX_SEEDS, PRESETS

STUDIES = {"ablations": "NEO with each of its components removed or re-weighted "
                        "(paper.ablations; default 100 runs per point)",
           "sensitivity": "one choice the paper leaves open at a time (the sweep files of "
                          "paper/sweeps; default 30 runs)",
           "robustness": "one degradation of the V2X reception (latency, loss, range, "
                         "profile) or an incident that clears mid-run at a time (the sweep "
                         "files of paper/sweeps/robustness; default 30 runs)"}
"""The studies around the paper's findings and what each varies."""


def add_reproduce_parser(sub) -> None:
    from neolane.paper.experiments import EXPERIMENTS

    p = sub.add_parser("reproduce", help="run the paper's four experiments, write figures, "
                       "tables and report.md",
                       description="Run the paper's four experiments (the grids of its "
                                   "Numerical Results, neolane.paper.experiments) into a "
                                   "resumable DuckDB store, then write the figures (PNG, "
                                   "SVG), runs.csv and report.md. Rerunning continues where an "
                                   "interrupted run stopped.")
    p.add_argument("--runs", type=int, default=100,
                   help=f"runs (seeds) per point (default: 100; at most {MAX_SEEDS:,})")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--experiments", dest="names", metavar="EXPERIMENTS",
                   default=",".join(EXPERIMENTS),
                   help=f"comma-separated subset of {', '.join(EXPERIMENTS)} (default: all)")
    p.add_argument("--horizon", type=float, default=None,
                   help="override the simulated time of every run [s] (default: the paper's "
                        "1200 s; for quick looks only)")
    p.add_argument("--preset", default="paper", choices=PRESETS,
                   help="parameter preset of every run (neolane presets; default: paper)")
    add_execution_options(p)
    p.set_defaults(handler=cmd_reproduce)


def add_study_parser(sub, study: str) -> None:
    about = STUDIES[study]
    p = sub.add_parser(study, help=f"check the paper's findings under {about}",
                       description=f"Run the paper's findings under {about} into "
                       "OUT/results.duckdb (resumable, shared with `neolane reproduce "
                       f"--out OUT`), then write OUT/{study}.md.")
    p.add_argument("--preset", default="paper", choices=PRESETS,
                   help="parameter preset the rows vary around (default: paper)")
    p.add_argument("--runs", type=int, default=None,
                   help=f"runs (seeds) per point (at most {MAX_SEEDS:,})")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    add_execution_options(p)
    p.set_defaults(handler=cmd_study)


def add_report_parser(sub) -> None:
    p = sub.add_parser("report", help="write reproduction.md, ablations.md, sensitivity.md, "
                       "robustness.md from preset folders",
                       description="Write reproduction.md (the presets side by side), "
                                   "ablations.md, sensitivity.md and robustness.md, with their "
                                   "figures, from the folders of `neolane reproduce/ablations/"
                                   "sensitivity/robustness --out DIR`, one folder per preset.")
    p.add_argument("folders", nargs="+", metavar="DIR")
    p.add_argument("--out", default="docs", help="output folder (default: docs/)")
    p.set_defaults(handler=cmd_report)


PARSERS = {"reproduce": add_reproduce_parser,
           **{study: lambda sub, study=study: add_study_parser(sub, study) for study in STUDIES},
           "report": add_report_parser}
"""Command name -> the function registering its parser and handler."""


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``neolane reproduce``: the paper's experiments, figures and report."""
    import time

    from neolane.outputs import check_out_folder
    from neolane.paper import experiments as paper
    from neolane.paper.figures import FIGURES
    from neolane.paper.report import write
    from neolane.paper.variations import check_folder
    from neolane.paper.variations import write_study_file as record_study
    from neolane.runs.grid import MAX_SWEEP_RUNS
    from neolane.runs.store import Store
    from neolane.settings import ParamError

    if not 1 <= args.runs <= MAX_SEEDS:
        raise ParamError(f"runs: must be an integer in [1, {MAX_SEEDS}], got {args.runs}")
    chosen = [e.strip() for e in args.names.split(",") if e.strip()]
    if not chosen:
        raise ParamError(f"experiments: name at least one of {', '.join(paper.EXPERIMENTS)}, "
                         f"got {args.names!r}")
    for e in chosen:
        if e not in paper.EXPERIMENTS:
            raise ParamError(f"experiments: must be among {', '.join(paper.EXPERIMENTS)}, got {e!r}")
    points = sum(len(paper.points(e)) for e in chosen)
    if points * args.runs > MAX_SWEEP_RUNS:
        raise ParamError(f"runs: {points} points x {args.runs} runs is more than "
                         f"{MAX_SWEEP_RUNS:,} runs")
    out = Path(args.out)
    check_out_folder(out, ["runs.csv", "report.md"])
    check_folder(out, args.preset)
    t0 = time.perf_counter()
    runs = paper.runs(chosen, args.runs, args.horizon, args.preset)
    store_path = out / "results.duckdb"
    n = execute_into(runs, store_path, args)
    keys = {r.key for r in runs}
    with Store(store_path) as store:
        table = store.table(keys)
        store.export(out / "runs.csv", keys)
    record_study(out, "reproduce", args.preset, args.runs, horizon=args.horizon,
                 experiments=chosen)
    res = paper.Results(table)
    figures = {name: FIGURES[name](res, out) for name in chosen}
    report = write(out, res, figures, args.runs, time.perf_counter() - t0)
    print(f"{len(runs)} runs of the preset {args.preset} ({n} simulated now, "
          f"{len(runs) - n} already stored) in {time.perf_counter() - t0:.0f} s")
    print(f"report: {report}\nfigures: " + ", ".join(
        str(p) for paths, _ in figures.values() for p in paths if p.suffix == ".png"))
    print(f"per-run table: {out / 'runs.csv'}; store: {store_path}")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    """``neolane ablations | sensitivity | robustness``: a study's rows into a preset's
    folder."""
    import time

    from neolane.outputs import check_out_folder
    from neolane.paper import pages, studies
    from neolane.paper.variations import check_folder

    t0 = time.perf_counter()
    rows, n_runs = studies.runs(args.command, args.preset, args.runs)
    out = Path(args.out)
    check_out_folder(out, [f"{args.command}.md", f"{args.command}.json"])
    check_folder(out, args.preset)
    studies.record(out, args.command, args.preset, n_runs)
    n = sum(execute_into(runs, out / studies.STORE, args) for runs in rows)  # row by row
    runs = [r for row in rows for r in row]
    page = pages.write_pages([out], out, f"neolane {args.command} --preset {args.preset} "
                             f"--runs {n_runs} --out {out}", only=args.command)
    print(f"{len(runs)} runs of the {args.command} of the preset {args.preset} ({n} simulated "
          f"now, {len(runs) - n} already stored) in {time.perf_counter() - t0:.0f} s; page: "
          + ", ".join(map(str, page)))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``neolane report DIR... --out DOCS``: the pages of the studies in preset folders."""
    from neolane.errors import OutputError
    from neolane.paper import pages
    from neolane.settings import ParamError

    folders = [Path(f) for f in args.folders]
    for f in folders:
        if not f.is_dir():
            raise OutputError(f"folders: {f} is not a directory")
    written = pages.write_pages(folders, Path(args.out), "neolane report "
                                + " ".join(args.folders) + f" --out {args.out}")
    if not written:
        raise ParamError("folders: no study found (run neolane reproduce, ablations, "
                         "sensitivity or robustness --out DIR first)")
    print("wrote " + ", ".join(map(str, written)))
    return 0
