"""Command line: ``neolane run | reproduce | sweep | tune | results | replay | view |
ablations | sensitivity | report``.

Bad input (unknown scenario or field, a value out of range, an output that cannot be
written, a file that is not a neolane store) prints one line naming the problem and exits
with code 2 (every ``neolane.errors.NeolaneError``), before anything is simulated or
written; docs/reliability.md lists the hostile inputs tried and their outcomes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import warnings
from pathlib import Path

from neolane import __version__, scenarios
from neolane.errors import NeolaneError, OutputError, one_line
from neolane.experiments.grid import MAX_SWEEP_RUNS
from neolane.settings import BY_ALIAS, SECTIONS, ParamError, Setting, resolve
from neolane.settings.run import MAX_SEEDS, PRESETS, PRESETS_DIR
from neolane.settings.schema import is_multiple
from neolane.viewer import command as view_command

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
OUTPUT_SUFFIXES = {"trajectories": (".csv", ".parquet", ".xml"),
                   "plot": (".png", ".svg", ".pdf"),
                   "detectors": (".csv", ".parquet"), "heatmap": (".png", ".svg", ".pdf"),
                   "fd": (".png", ".svg", ".pdf"), "view": (".html",)}
MAX_RECORDING_BYTES = 2 * 2 ** 30
"""Most memory the trajectories of one recorded run may pre-allocate (the engine's row
buffer: every vehicle that fits on the road at every recorded step)."""
RUN_BATCH_PER_THREAD = 64
"""Runs per thread simulated at a time by ``neolane run`` (memory stays bounded)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise ParamError(message)


def _add_run_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="simulate a scenario over several seeds and print its metrics",
        description="Simulate a scenario for N seeds with the fast engine and print every "
                    "metric (mean and 95% interval over seeds) for all vehicles, humans and "
                    "CAVs. Units are SI; see docs/model.md for every definition.")
    p.add_argument("scenario", nargs="?",
                   help=f"scenario: {', '.join(scenarios.SCENARIOS)} (or from --config)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="read settings from a TOML file (option names as keys, parameter "
                        "sections as tables, e.g. [idm] T = 1.5); options given on the "
                        "command line win")
    for name, s in BY_ALIAS.items():
        if name == "scenario":
            continue
        flag = "--" + name.replace("_", "-")
        if s.type is bool:
            p.add_argument(flag, action="store_const", const=True, default=None,
                           help=option_help(s))
        else:
            p.add_argument(flag, type=_cli_type(s), default=None, help=option_help(s),
                           metavar=name.upper())
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override any parameter, e.g. --set idm.T=1.5 --set lc.cooldown=5 "
                        f"(sections: {', '.join(SECTIONS)}; every parameter with its unit, "
                        "range and default: docs/settings.md)")


def option_help(s: Setting) -> str:
    """An option's help: its text, unit, what is allowed and its default."""
    unit = f" [{s.unit}]" if s.unit else ""
    default = "" if s.default is None else f"; default: {_plain(s.default)}"
    if s.section == "cav" or s.key == "demand.routed_share":
        default += " unless the scenario or --model sets another"
    return f"{s.help}{unit} ({s.allowed()}{default})".replace("%", "%%")


def _plain(value) -> str:
    """A default as users write it (1200, not 1200.0)."""
    return f"{value:g}" if isinstance(value, float) else str(value).lower() \
        if isinstance(value, bool) else str(value)


def number(text: str) -> int | float:
    """A number as written: an integer literal exactly (seeds up to 2**62 keep every
    digit), anything else (1e3, 0.5, inf) as a float; the schema checks type and range."""
    try:
        value = int(text)
    except ValueError:
        return float(text)
    return value if abs(value) < 2 ** 63 else float(text)


def _cli_type(s: Setting):
    """The argparse type of an option: strings as given; numbers read by :func:`number`
    for integer settings (so that '1e3' is read too), as float for the others."""
    if s.type is str:
        return str
    return number if s.type is int else float


def _add_execution_options(p) -> None:
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="local threads (default: all cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run on a Ray cluster instead: 'auto', 'host:port', or 'local' for a "
                        "fresh local Ray instance (needs pip install 'neolane[cluster]')")


def _add_experiment_parsers(sub) -> None:
    from neolane.experiments.paper import EXPERIMENTS

    p = sub.add_parser("reproduce", help="run the paper's four experiments, write figures, "
                       "tables and report.md",
                       description="Run the paper's four experiments (the grids of its "
                                   "Numerical Results, neolane.experiments.paper) into a "
                                   "resumable DuckDB store, then write the figures (PNG, "
                                   "SVG), runs.csv and report.md. Rerunning continues where an "
                                   "interrupted run stopped.")
    p.add_argument("--runs", type=int, default=100,
                   help=f"runs (seeds) per point (default: 100; at most {MAX_SEEDS:,})")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--experiments", default=",".join(EXPERIMENTS),
                   help=f"comma-separated subset of {', '.join(EXPERIMENTS)} (default: all)")
    p.add_argument("--horizon", type=float, default=None,
                   help="override the simulated time of every run [s] (default: the paper's "
                        "1200 s; for quick looks only)")
    p.add_argument("--preset", default="paper", choices=PRESETS,
                   help="parameter preset of every run (neolane presets; default: paper)")
    _add_execution_options(p)
    for study, about in (("ablations", "NEO with each of its components removed or "
                          "re-weighted (experiments.ablations; default 100 runs per point)"),
                         ("sensitivity", "one choice the paper leaves open at a time "
                          "(the sweep files of experiments/sweeps; default 30 runs)")):
        p = sub.add_parser(study, help=f"check the paper's findings under {about}",
                           description=f"Run the paper's findings under {about} into "
                           "OUT/results.duckdb (resumable, shared with `neolane reproduce "
                           f"--out OUT`), then write OUT/{study}.md.")
        p.add_argument("--preset", default="paper", choices=PRESETS,
                       help="parameter preset the rows vary around (default: paper)")
        p.add_argument("--runs", type=int, default=None,
                       help=f"runs (seeds) per point (at most {MAX_SEEDS:,})")
        p.add_argument("--out", default="results", help="output folder (default: results/)")
        _add_execution_options(p)
    p = sub.add_parser("report", help="write reproduction.md, ablations.md, sensitivity.md "
                       "from preset folders",
                       description="Write reproduction.md (the presets side by side), "
                                   "ablations.md and sensitivity.md, with their figures, "
                                   "from the folders of `neolane reproduce/ablations/"
                                   "sensitivity --out DIR`, one folder per preset.")
    p.add_argument("folders", nargs="+", metavar="DIR")
    p.add_argument("--out", default="docs", help="output folder (default: docs/)")
    sub.add_parser("presets", help="list the parameter presets",
                   description="List the parameter presets shipped with neolane "
                               "(--preset NAME, preset = \"NAME\" in config and sweep files) "
                               "and what they set.")
    p = sub.add_parser("sweep", help="run a user-defined grid from a TOML file",
                       description="Run the factorial grid of a sweep file (name, runs, seed, "
                                   "[base] run settings, [grid] lists of values) into "
                                   "OUT/NAME.duckdb; finished runs are skipped. OUT/NAME.csv "
                                   "gets this sweep's runs; the store may hold more (earlier "
                                   f"grids of the same name). At most {MAX_SWEEP_RUNS:,} runs.")
    p.add_argument("config", metavar="CONFIG.toml")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    _add_execution_options(p)
    p = sub.add_parser("tune", help="tune settings with an Optuna study from a TOML file",
                       description="Search the settings of a tune file's [params] for the best "
                                   "objective (a metric or a weighted sum, mean over paired "
                                   "seeds) with Optuna (pip install 'neolane[rl]'); the study "
                                   "is kept in OUT/NAME.db and a rerun continues it. Then the "
                                   "best settings and the baselines are rerun on held-out "
                                   "seeds; writes OUT/NAME_best.toml (a --config of neolane "
                                   "run), plots and tables. docs/tuning.md.")
    p.add_argument("config", metavar="TUNE.toml")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="local threads (default: all cores)")
    p = sub.add_parser("results", help="work with a result store")
    rsub = p.add_subparsers(dest="action", required=True, parser_class=_Parser)
    e = rsub.add_parser("export", help="write a store's rows to CSV or Parquet",
                        description="Write every row of a neolane store to CSV or Parquet. "
                                    "The store is opened read-only (also while a sweep writes "
                                    "it); any other file is refused and left unchanged.")
    e.add_argument("store", metavar="STORE.duckdb")
    e.add_argument("--out", required=True, metavar="FILE", help="FILE.csv or FILE.parquet")
    _add_results_parsers(rsub)


def _add_results_parsers(rsub) -> None:
    """``results summary | query | plot`` (neolane.experiments.results)."""
    read_only = " The store is opened read-only."
    e = rsub.add_parser("summary", help="what a store holds: groups, points, runs, seeds",
                        description="Print the groups (scenario, incident, preset) of a store, "
                                    "their points with the settings that tell them apart, runs "
                                    "and seeds per point, missing runs (seeds other points of "
                                    "the group have), versions and engines." + read_only)
    e.add_argument("store", metavar="STORE.duckdb")
    e = rsub.add_parser("query", help="DuckDB SQL over the table runs",
                        description="Run one SELECT over the table runs (one row per run, one "
                                    "column per setting and metric; DESCRIBE runs lists them) "
                                    "and print it as a table or write it to CSV/Parquet."
                                    + read_only)
    e.add_argument("store", metavar="STORE.duckdb")
    e.add_argument("sql", metavar="SQL", help='e.g. "SELECT model, avg(avg_speed_all) FROM '
                   'runs GROUP BY model"')
    e.add_argument("--out", default=None, metavar="FILE", help="write FILE.csv or FILE.parquet")
    e = rsub.add_parser("plot", help="mean and 95%% interval of a column per group",
                        description="Plot the mean and 95% t-interval over runs of a column "
                                    "(--y) against another (--x), one line per value of --by."
                                    + read_only)
    e.add_argument("store", metavar="STORE.duckdb")
    e.add_argument("--x", required=True, help="x column, e.g. inflow")
    e.add_argument("--y", required=True, help="numeric y column, e.g. avg_speed_all")
    e.add_argument("--by", default=None, help="group column, e.g. model")
    e.add_argument("--where", default=None, metavar="SQL", help='only runs where this SQL '
                   'condition holds, e.g. "penetration = 0.5"')
    e.add_argument("--out", default=None, metavar="FILE",
                   help="FILE.png, .svg or .pdf (default: Y_over_X[_by_BY].png)")


def _add_replay_parser(sub) -> None:
    p = sub.add_parser(
        "replay", help="simulate a stored run again, check it bit for bit, write its outputs",
        description="Rebuild a stored run from its row (one column per setting), simulate it "
                    "again and check that every metric equals the stored one bit for bit "
                    "(exit code 1 with the differences if not); then write its trajectories, "
                    "lane changes, time-space diagram and run.config.toml into --out. The "
                    "store is opened read-only.")
    p.add_argument("store", metavar="STORE.duckdb")
    p.add_argument("key", nargs="?", default=None, metavar="KEY",
                   help="the run's key (or a unique prefix of at least 6 characters)")
    p.add_argument("--config", default=None, metavar="FILE.toml",
                   help="name the run by its settings instead (e.g. a replay's "
                        "run.config.toml); its seed option is the seed unless --seed is given")
    p.add_argument("--seed", type=int, default=None,
                   help="with KEY: the run of the same point with this seed; with --config: "
                        "the seed")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: replay_KEY, the key's first 12 characters)")
    p.add_argument("--record-every", type=float, default=1.0, metavar="S",
                   help="trajectory sampling period [s] (a multiple of dt; default: 1)")
    p.add_argument("--format", default="csv", choices=("csv", "parquet", "xml"),
                   help="trajectory file format (xml: SUMO FCD XML; default: csv)")


def build_parser() -> argparse.ArgumentParser:
    """The ``neolane`` argument parser."""
    parser = _Parser(prog="neolane", description="NEO lane-change control for CAVs on a "
                     "fast batched highway microsimulator.")
    parser.add_argument("--version", action="version", version=f"neolane {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_run_parser(sub)
    _add_experiment_parsers(sub)
    view_command.add_parser(sub)
    _add_replay_parser(sub)
    return parser


def settings_from_args(args: argparse.Namespace) -> dict:
    """Flat settings: the config file, then the options given, then ``--set``."""
    flat = {}
    if args.config:
        flat.update(resolve.layer(resolve.load_toml(args.config)))
    given = {name: getattr(args, name) for name in BY_ALIAS
             if getattr(args, name, None) is not None}
    flat.update(resolve.layer(given))
    for text in args.set:
        flat.update(resolve.parse_assignment(text))
    return flat


def _fmt(stat: dict, runs: int) -> str:
    """``mean [low, high]``, with ``(n=k)`` where fewer than ``runs`` runs have a value."""
    mean, low, high, n = stat["mean"], stat["low"], stat["high"], stat["n"]
    if math.isnan(mean):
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


def _clean(obj):
    """JSON-safe: NaN becomes null."""
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


# -- outputs, checked before anything is simulated ------------------------------------------

def check_output_file(key: str, path: Path) -> None:
    """OutputError unless ``path`` can be written as a file: not a directory, not read-only,
    and its folder is (or can be created under) a writable directory. Creates nothing."""
    if path.is_dir():
        raise OutputError(f"{key}: cannot write {path}: it is a directory")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{key}: cannot write {path}: permission denied")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"{key}: cannot write {path}: {folder} is not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{key}: cannot write {path}: {folder} is not writable")


def _run_outputs(opts) -> list[tuple[str, Path]]:
    """(option, path) of every file ``neolane run`` will write, configurations included;
    ParamError for a wrong suffix."""
    from neolane.io import lane_change_path

    files = []
    for key, suffixes in OUTPUT_SUFFIXES.items():
        value = getattr(opts, key)
        if not value:
            continue
        if "\0" in value:
            raise ParamError(f"{key}: file name contains a NUL character: {value!r}")
        path = Path(value)
        if path.suffix not in suffixes:
            raise ParamError(f"{key}: file must end in {', '.join(suffixes)}, got {value!r}")
        written = [path, lane_change_path(path)] if key == "trajectories" else [path]
        for p in written:
            files += [(key, p), (key, Path(f"{p}.config.toml"))]
    return files


def _check_recording(spec, opts) -> int:
    """The recording period in steps; ParamError when the recording would not fit."""
    if not is_multiple(opts.record_every, spec.sim.dt):
        raise ParamError(f"record_every: must be a whole number of steps dt = "
                         f"{spec.sim.dt:g} s, got {opts.record_every:g} s")
    from neolane.engine import max_on_road, recording_bytes

    every = round(opts.record_every / spec.sim.dt)
    size = recording_bytes(spec, every)
    if size > MAX_RECORDING_BYTES:
        key = next(k for k in OUTPUT_SUFFIXES if getattr(opts, k))
        records = (spec.sim.n_steps + spec.sim.drain_steps) // every + 2
        raise ParamError(
            f"{key}: recording this run needs {size / 2 ** 30:.1f} GiB of memory (up to "
            f"{max_on_road(spec):,} vehicles x {records:,} records), more than "
            f"{MAX_RECORDING_BYTES / 2 ** 30:g} GiB; use a larger --record-every, a shorter "
            "--horizon or a shorter road")
    if opts.trajectories and Path(opts.trajectories).suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ParamError("trajectories: .parquet needs pyarrow (pip install "
                             "'neolane[parquet]')") from None
    return every


# -- run ------------------------------------------------------------------------------------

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


def _write_json(out, head: dict, seeds: range, values, names: list[str]) -> None:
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


def cmd_run(args: argparse.Namespace) -> int:
    """``neolane run``: simulate, print the summary, write the optional outputs."""
    spec, opts = resolve.resolve(settings_from_args(args))
    outputs = _run_outputs(opts)
    if opts.backend == "sumo":
        for key in OUTPUT_SUFFIXES:
            if getattr(opts, key):
                raise ParamError(f"{key}: only with --backend engine")
    every = _check_recording(spec, opts) if outputs else None
    for key, path in outputs:
        check_output_file(key, path)
    from neolane import traffic_outputs

    detectors = traffic_outputs.detector_setup(spec, opts)

    seeds = range(opts.seed, opts.seed + opts.seeds)
    values, names = simulate_summaries(spec, seeds, opts, progress=len(seeds) > 16)
    summary = summarise_matrix(values, names)
    written = []
    if outputs:
        from neolane import engine

        rec = engine.simulate_recorded(spec, seeds[0], every, detectors)
        title = (f"{opts.scenario} ({spec.incident.kind} incident), "
                 f"{spec.demand.inflow:g} veh/h/lane, penetration {spec.demand.penetration:g}"
                 f" ({opts.model}), seed {seeds[0]}")
        written += traffic_outputs.write(rec, spec, opts, title)
        if opts.trajectories:
            from neolane.io import write_recording

            written += write_recording(opts.trajectories, rec, spec)
        if opts.plot:
            from neolane.plots import time_space

            path = Path(opts.plot)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                time_space(rec, path, spec.road.n_lanes, title, spec.idm.v0_max,
                           spec.road.ramp_pos)
            except OSError as e:
                raise OutputError(f"plot: cannot write {path}: {e.strerror or e}") from None
            written.append(path)
        if opts.view:
            from neolane.viewer import view_recording

            written.append(view_recording(rec, spec, opts.view, title))
    for path in written:
        cfg = Path(f"{path}.config.toml")
        try:
            cfg.write_text(resolve.dump_toml(spec, opts, __version__), encoding="utf-8")
        except OSError as e:
            raise OutputError(f"config: cannot write {cfg}: {e.strerror or e}") from None
    if opts.json:
        head = {"options": dataclasses.asdict(opts), "spec": spec.to_dict(), "summary": summary}
        _write_json(sys.stdout, head, seeds, values, names)
    else:
        print(f"{opts.scenario}: {spec.incident.kind} incident, "
              f"{spec.demand.inflow:g} veh/h/lane, penetration {spec.demand.penetration:g} "
              f"({opts.model}), {len(seeds)} seeds, {opts.backend}; "
              "mean (proportions: pooled) [95% interval]")
        print(format_table(summary))
        for path in written:
            print(f"wrote {path} (configuration: {path}.config.toml)")
    return 0


# -- sweeps and the store -------------------------------------------------------------------

def _progress() -> bool:
    return sys.stderr.isatty() or bool(os.environ.get("NEOLANE_PROGRESS"))


def _execute(runs, store_path: Path, args) -> int:
    from neolane.experiments.executor import Interrupted, check_jobs, execute
    from neolane.experiments.store import Store

    check_jobs(args.jobs)  # before the store is created
    with Store(store_path, verify=True) as store:
        try:
            n = execute(runs, store, jobs=args.jobs, ray_address=args.ray,
                        progress=_progress())
        except Interrupted as e:
            print(f"neolane: {e}; rerun the same command to continue", file=sys.stderr)
            raise SystemExit(EXIT_INTERRUPTED) from None
    return n


def _check_out_folder(out: Path, files: list[str]) -> None:
    """OutputError unless ``out`` can be the output folder of these files."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"out: {out} is not a directory")
    for name in files:
        check_output_file("out", out / name)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``neolane reproduce``: the paper's experiments, figures and report."""
    import time

    from neolane.experiments import paper
    from neolane.experiments.figures import FIGURES
    from neolane.experiments.report import write
    from neolane.experiments.store import Store
    from neolane.experiments.variations import check_folder
    from neolane.experiments.variations import write_study_file as record_study

    if not 1 <= args.runs <= MAX_SEEDS:
        raise ParamError(f"runs: must be an integer in [1, {MAX_SEEDS}], got {args.runs}")
    chosen = [e.strip() for e in args.experiments.split(",") if e.strip()]
    if not chosen:
        raise ParamError(f"experiments: name at least one of {', '.join(paper.EXPERIMENTS)}, "
                         f"got {args.experiments!r}")
    for e in chosen:
        if e not in paper.EXPERIMENTS:
            raise ParamError(f"experiments: must be among {', '.join(paper.EXPERIMENTS)}, got {e!r}")
    points = sum(len(paper.points(e)) for e in chosen)
    if points * args.runs > MAX_SWEEP_RUNS:
        raise ParamError(f"runs: {points} points x {args.runs} runs is more than "
                         f"{MAX_SWEEP_RUNS:,} runs")
    out = Path(args.out)
    _check_out_folder(out, ["runs.csv", "report.md"])
    check_folder(out, args.preset)
    t0 = time.perf_counter()
    runs = paper.runs(chosen, args.runs, args.horizon, args.preset)
    store_path = out / "results.duckdb"
    n = _execute(runs, store_path, args)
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


def cmd_sweep(args: argparse.Namespace) -> int:
    """``neolane sweep CONFIG.toml``: a user-defined grid."""
    from neolane.experiments.grid import read_sweep, sweep_runs
    from neolane.experiments.store import Store

    sweep = read_sweep(args.config)
    name, total = sweep.name, sweep.total
    out = Path(args.out)
    _check_out_folder(out, [f"{name}.csv"])
    store_path = out / f"{name}.duckdb"
    if store_path.exists():
        Store(store_path, create=False)  # a foreign file is refused before the grid
    if _progress():
        print(f"neolane: expanding {total:,} runs of {args.config}", file=sys.stderr)
    runs = sweep_runs(sweep)
    n = _execute(runs, store_path, args)
    keys = {r.key for r in runs}
    with Store(store_path) as store:
        csv = store.export(out / f"{name}.csv", keys)
        stored = store.count()
    others = stored - len(keys)
    note = f" (and {others} runs of other grids)" if others > 0 else ""
    print(f"{len(runs)} runs ({n} simulated now); store: {store_path}{note}; "
          f"table of this sweep: {csv}")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    """``neolane ablations | sensitivity``: a study's rows into a preset's folder."""
    import time

    from neolane.experiments import pages, studies
    from neolane.experiments.variations import check_folder

    t0 = time.perf_counter()
    rows, n_runs = studies.runs(args.command, args.preset, args.runs)
    out = Path(args.out)
    _check_out_folder(out, [f"{args.command}.md", f"{args.command}.json"])
    check_folder(out, args.preset)
    studies.record(out, args.command, args.preset, n_runs)
    n = sum(_execute(runs, out / studies.STORE, args) for runs in rows)  # row by row
    runs = [r for row in rows for r in row]
    page = pages.write_pages([out], out, f"neolane {args.command} --preset {args.preset} "
                             f"--runs {n_runs} --out {out}", only=args.command)
    print(f"{len(runs)} runs of the {args.command} of the preset {args.preset} ({n} simulated "
          f"now, {len(runs) - n} already stored) in {time.perf_counter() - t0:.0f} s; page: "
          + ", ".join(map(str, page)))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``neolane report DIR... --out DOCS``: the pages of the studies in preset folders."""
    from neolane.experiments import pages

    folders = [Path(f) for f in args.folders]
    for f in folders:
        if not f.is_dir():
            raise OutputError(f"folders: {f} is not a directory")
    written = pages.write_pages(folders, Path(args.out), "neolane report "
                                + " ".join(args.folders) + f" --out {args.out}")
    if not written:
        raise ParamError("folders: no study found (run neolane reproduce, ablations or "
                         "sensitivity --out DIR first)")
    print("wrote " + ", ".join(map(str, written)))
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """``neolane tune TUNE.toml``: an Optuna study, its held-out evaluation and outputs."""
    from neolane.experiments.tuning import report, run_tune

    try:
        outcome = run_tune(args.config, Path(args.out), args.jobs, progress=_progress())
    except KeyboardInterrupt:
        print("neolane: interrupted; finished trials are stored, rerun the same command to "
              "continue", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None
    print(report(outcome))
    return 0


def cmd_presets(args: argparse.Namespace) -> int:
    """``neolane presets``: each preset's description and the parameters it sets."""
    for name in PRESETS:
        path = PRESETS_DIR / f"{name}.toml"
        text = path.read_text(encoding="utf-8")
        about = [ln[2:] for ln in text.splitlines() if ln.startswith("# ")]
        about[0] = about[0].removeprefix(f"{name}: ")
        flat = resolve.preset(name)
        sets = ", ".join(f"{k}={resolve.toml_value(v)}" for k, v in flat.items()) or \
            "nothing (every setting at its default)"
        print(f"{name}: {' '.join(about)}\n  sets: {sets}\n  file: {path}")
    return 0


def cmd_results(args: argparse.Namespace) -> int:
    """``neolane results export STORE --out FILE``; summary, query and plot in
    neolane.experiments.results."""
    from neolane.experiments.store import Store, check_export_path

    if args.action != "export":
        from neolane.experiments.results import command

        return command(args)
    out = Path(args.out)
    store = Store(args.store, create=False)
    check_export_path(out, store.path)
    check_output_file("export", out)
    path = store.export(out)
    print(f"wrote {store.count()} runs to {path}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """``neolane replay STORE KEY``: neolane.experiments.replay."""
    from neolane.experiments.replay import command

    return command(args, __version__, MAX_RECORDING_BYTES)


def _closed_stdout() -> None:
    """Point stdout at /dev/null: its flush at exit must not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``neolane`` console script."""
    commands = {"run": cmd_run, "reproduce": cmd_reproduce, "sweep": cmd_sweep,
                "results": cmd_results, "presets": cmd_presets, "replay": cmd_replay,
                "view": view_command.cmd_view, "tune": cmd_tune, "ablations": cmd_study,
                "sensitivity": cmd_study, "report": cmd_report}
    warnings.formatwarning = lambda message, *_, **__: f"neolane: warning: {message}\n"
    try:
        args = build_parser().parse_args(argv)
        code = commands[args.command](args)
        sys.stdout.flush()
        return code
    except NeolaneError as e:
        print(f"neolane: error: {one_line(e)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        _closed_stdout()
        print("neolane: error: output: standard output was closed (broken pipe)",
              file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("neolane: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
