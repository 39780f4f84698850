"""``neolane sweep | results | replay``: the parsers and handlers of the commands that run
grids into a store and work with stores."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from neolane.runs.grid import MAX_SWEEP_RUNS
from neolane.runs.launch import add_execution_options, execute_into, progress

TRAJECTORY_FORMATS = {"csv": ".csv", "parquet": ".parquet", "xml": ".xml"}
"""``neolane replay --format``: the suffix of the trajectories it writes."""


def add_sweep_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a user-defined grid from a TOML file",
                       description="Run the factorial grid of a sweep file (name, runs, seed, "
                                   "[base] run settings, [grid] lists of values) into "
                                   "OUT/NAME.duckdb; finished runs are skipped. OUT/NAME.csv "
                                   "gets this sweep's runs; the store may hold more (earlier "
                                   f"grids of the same name). At most {MAX_SWEEP_RUNS:,} runs.")
    p.add_argument("config", metavar="CONFIG.toml")
    p.add_argument("--out", default="results", help="output folder (default: results/)")
    add_execution_options(p)
    p.set_defaults(handler=cmd_sweep)


def add_results_parser(sub) -> None:
    p = sub.add_parser("results", help="work with a result store")
    rsub = p.add_subparsers(dest="action", required=True, parser_class=type(p))
    read_only = " The store is opened read-only."
    e = rsub.add_parser("export", help="write a store's rows to CSV or Parquet",
                        description="Write every row of a neolane store to CSV or Parquet. "
                                    "The store is opened read-only (also while a sweep writes "
                                    "it); any other file is refused and left unchanged.")
    e.add_argument("store", metavar="STORE.duckdb")
    e.add_argument("--out", required=True, metavar="FILE", help="FILE.csv or FILE.parquet")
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
    p.set_defaults(handler=cmd_results)


def add_replay_parser(sub) -> None:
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
    p.add_argument("--format", default="csv", choices=tuple(TRAJECTORY_FORMATS),
                   help="trajectory file format (xml: SUMO FCD XML; default: csv)")
    p.set_defaults(handler=cmd_replay)


PARSERS = {"sweep": add_sweep_parser, "results": add_results_parser,
           "replay": add_replay_parser}
"""Command name -> the function registering its parser and handler."""


def cmd_sweep(args: argparse.Namespace) -> int:
    """``neolane sweep CONFIG.toml``: a user-defined grid."""
    from neolane.outputs import check_out_folder
    from neolane.runs.grid import read_sweep, sweep_runs
    from neolane.runs.store import Store

    sweep = read_sweep(args.config)
    name, total = sweep.name, sweep.total
    out = Path(args.out)
    check_out_folder(out, [f"{name}.csv"])
    store_path = out / f"{name}.duckdb"
    if store_path.exists():
        Store(store_path, create=False)  # a foreign file is refused before the grid
    if progress():
        print(f"neolane: expanding {total:,} runs of {args.config}", file=sys.stderr)
    runs = sweep_runs(sweep)
    n = execute_into(runs, store_path, args)
    keys = {r.key for r in runs}
    with Store(store_path) as store:
        csv = store.export(out / f"{name}.csv", keys)
        stored = store.count()
    others = stored - len(keys)
    note = f" (and {others} runs of other grids)" if others > 0 else ""
    print(f"{len(runs)} runs ({n} simulated now); store: {store_path}{note}; "
          f"table of this sweep: {csv}")
    return 0


def cmd_results(args: argparse.Namespace) -> int:
    """``neolane results export | summary | query | plot`` (neolane.runs.results)."""
    from neolane.runs import results
    from neolane.runs.store import Store, check_export_path

    store = Store(args.store, create=False)
    if args.action == "export":
        from neolane.outputs import check_output_file

        out = Path(args.out)
        check_export_path(out, store.path)
        check_output_file("export", out)
        path = store.export(out)
        print(f"wrote {store.count()} runs to {path}")
    elif args.action == "summary":
        print(results.summary(store))
    elif args.action == "query" and args.out is None:
        names, rows = store.query(args.sql)
        print(results.format_rows(names, rows))
        print(f"({len(rows)} rows)")
    elif args.action == "query":
        print(f"wrote {store.query(args.sql, out=args.out)}")
    else:
        out = args.out or f"{args.y}_over_{args.x}" + (f"_by_{args.by}" if args.by else "") + ".png"
        path, caption = results.plot(store, args.x, args.y, args.by, out, args.where)
        print(f"wrote {path} ({caption})")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """``neolane replay``: 0 when the replay equals the stored run bit for bit (outputs
    written), 1 with the differences printed when not (neolane.runs.replay)."""
    from neolane import __version__
    from neolane.errors import OutputError
    from neolane.outputs import check_recording
    from neolane.runs.replay import difference_report, find, replay, write_outputs
    from neolane.runs.store import Store
    from neolane.settings import ParamError, resolve
    from neolane.settings.schema import is_multiple

    if (args.key is None) == (args.config is None):
        raise ParamError("replay: name the run by KEY or by --config FILE.toml (not both)")
    store = Store(args.store, create=False)
    if args.config is not None:
        spec, opts = resolve.resolve(resolve.layer(resolve.load_toml(args.config)))
        run = find(store, seed=opts.seed if args.seed is None else args.seed, spec=spec)
    else:
        run = find(store, key=args.key, seed=args.seed)
    out = Path(args.out or f"replay_{run.key[:12]}")
    if out.exists() and not out.is_dir():
        raise OutputError(f"out: {out} is not a directory")
    dt = run.spec.sim.dt
    if not (args.record_every > 0 and is_multiple(args.record_every, dt)):
        raise ParamError(f"record_every: must be a positive whole number of steps dt = "
                         f"{dt:g} s, got {args.record_every:g} s")
    every = round(args.record_every / dt)
    check_recording(run.spec, every, "record_every", "use a larger --record-every")
    r = replay(run, every)
    if r.differences:
        print(difference_report(r, __version__), file=sys.stderr)
        return 1
    written = write_outputs(r, out, TRAJECTORY_FORMATS[args.format])
    print(f"run {run.key} (seed {run.seed}): all {len(run.metrics)} metrics equal the stored "
          "ones bit for bit")
    for path in written:
        print(f"wrote {path}")
    return 0
