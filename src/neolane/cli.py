"""Command line: ``neolane run | reproduce | ablations | sensitivity | robustness | report |
presets | scenarios | sweep | tune | results | view | replay``. This module is the registry of the
commands (each command package registers its parsers and handlers: runs.command,
paper.command, tuning.command, viewer.command) and owns ``run``, ``presets`` and
``scenarios``.

Bad input (unknown scenario or field, a value out of range, an output that cannot be
written, a file that is not a neolane store) prints one line naming the problem and exits
with code 2 (every ``neolane.errors.NeolaneError``), before anything is simulated or
written; docs/reliability.md lists the hostile inputs tried and their outcomes.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

from neolane import __version__, outputs, scenarios
from neolane.errors import EXIT_INTERRUPTED, EXIT_USAGE, NeolaneError, one_line
from neolane.paper import command as paper_command
from neolane.runs import command as runs_command
from neolane.codes import INCIDENT_KINDS
from neolane.settings import BY_ALIAS, SECTIONS, ParamError, Setting, resolve
from neolane.settings.run import PRESETS, PRESETS_DIR
from neolane.settings.geometry import Geometry
from neolane.settings.schema import is_multiple
from neolane.tuning import command as tuning_command
from neolane.viewer import command as view_command

COMMANDS = ("run", "reproduce", "ablations", "sensitivity", "robustness", "report", "presets",
            "scenarios", "sweep", "tune", "results", "view", "replay")
"""The commands, in the order ``neolane --help`` lists them."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise ParamError(message)


def add_run_parser(sub) -> None:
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
    p.set_defaults(handler=cmd_run)


def add_presets_parser(sub) -> None:
    p = sub.add_parser("presets", help="list the parameter presets",
                       description="List the parameter presets shipped with neolane "
                                   "(--preset NAME, preset = \"NAME\" in config and sweep "
                                   "files) and what they set.")
    p.set_defaults(handler=cmd_presets)


def add_scenarios_parser(sub) -> None:
    p = sub.add_parser("scenarios", help="list the scenarios and their roads",
                       description="List the scenarios (neolane run SCENARIO, scenario = "
                                   "\"NAME\" in config and sweep files): what each is, its "
                                   "incident variants and its road (docs/model.md, "
                                   "\"Scenarios\").")
    p.set_defaults(handler=cmd_scenarios)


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


def build_parser() -> argparse.ArgumentParser:
    """The ``neolane`` argument parser."""
    parser = _Parser(prog="neolane", description="NEO lane-change control for CAVs on a "
                     "fast batched highway microsimulator.")
    parser.add_argument("--version", action="version", version=f"neolane {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    parsers = {"run": add_run_parser, "presets": add_presets_parser,
               "scenarios": add_scenarios_parser, **paper_command.PARSERS,
               **runs_command.PARSERS, **tuning_command.PARSERS, **view_command.PARSERS}
    for name in COMMANDS:
        parsers[name](sub)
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


def cmd_run(args: argparse.Namespace) -> int:
    """``neolane run``: simulate, print the summary, write the optional outputs."""
    from neolane.summary import (
        format_table, json_head, simulate_summaries, summarise_matrix, write_json,
    )

    spec, opts = resolve.resolve(settings_from_args(args))
    files = outputs.output_files(opts)
    if opts.backend == "sumo":
        for key in outputs.SUFFIXES:
            if getattr(opts, key):
                raise ParamError(f"{key}: only with --backend engine")
    every = _recording_period(spec, opts) if files else None
    for key, path in files:
        outputs.check_output_file(key, path)
    detectors = outputs.detector_setup(spec, opts)

    seeds = range(opts.seed, opts.seed + opts.seeds)
    values, names = simulate_summaries(spec, seeds, opts, progress=len(seeds) > 16)
    summary = summarise_matrix(values, names)
    written = []
    if files:
        from neolane import engine

        rec = engine.simulate_recorded(spec, seeds[0], every, detectors)
        title = outputs.run_title(spec, opts.scenario, opts.model, seeds[0])
        written = outputs.write(rec, spec, {k: getattr(opts, k) for k in outputs.SUFFIXES},
                                title)
    for path in written:
        outputs.write_config(Path(f"{path}.config.toml"), spec, opts)
    if opts.json:
        write_json(sys.stdout, json_head(spec, opts, summary), seeds, values, names)
    else:
        print(f"{opts.scenario}: {spec.incident.kind} incident, "
              f"{spec.demand.inflow:g} veh/h/lane, penetration {spec.demand.penetration:g} "
              f"({opts.model}), {len(seeds)} seeds, {opts.backend}; "
              "mean (proportions: pooled) [95% interval]")
        print(format_table(summary))
        for path in written:
            print(f"wrote {path} (configuration: {path}.config.toml)")
    return 0


def _recording_period(spec, opts) -> int:
    """The recording period in steps; ParamError when the recording would not fit."""
    if not is_multiple(opts.record_every, spec.sim.dt):
        raise ParamError(f"record_every: must be a whole number of steps dt = "
                         f"{spec.sim.dt:g} s, got {opts.record_every:g} s")
    every = round(opts.record_every / spec.sim.dt)
    key = next(k for k in outputs.SUFFIXES if getattr(opts, k))
    outputs.check_recording(spec, every, key, "use a larger --record-every, a shorter "
                            "--horizon or a shorter road")
    if opts.trajectories and Path(opts.trajectories).suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ParamError("trajectories: .parquet needs pyarrow (pip install "
                             "'neolane[parquet]')") from None
    return every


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


def cmd_scenarios(args: argparse.Namespace) -> int:
    """``neolane scenarios``: each scenario's description, incidents and road."""
    for name, factory in scenarios.SCENARIOS.items():
        spec = scenarios.build(name)
        about = " ".join(factory.__doc__.split())
        incidents = [_incident_text(scenarios.build(name, kind).incident,
                                    kind == spec.incident.kind) for kind in INCIDENT_KINDS]
        print(f"{name}: {about}\n  incident: {'; '.join(incidents)}\n"
              f"  road: {_road_text(spec)}")
    return 0


def _incident_text(inc, default: bool) -> str:
    """An incident variant in words."""
    where = {"none": "none", "stopped": f"stopped in lane {inc.lane} at {inc.pos:g} m",
             "slow": f"slow in lane {inc.lane} from {inc.pos:g} m at {inc.speed:g} m/s"}
    return where[inc.kind] + (" (default)" if default else "")


def _road_text(spec) -> str:
    """A spec's road in words: length, demand, lanes (stretches [m]), ramps, closures."""
    geo = Geometry.of(spec)
    lanes = ", ".join(f"{ln} [{a:g}, {b:g})" for ln, a, b in geo.stretches)
    parts = [f"{spec.road.length:g} m, {spec.demand.inflow:g} veh/h/lane, lanes {lanes} m"]
    parts += [f"on-ramp at {r.pos:g} m ({r.length:g} m, {r.inflow:g} veh/h)"
              for r in geo.onramps]
    parts += [f"off-ramp at {pos:g} m from lane {ln} ({share:g} routed)"
              for pos, ln, share in geo.offramps]
    parts += [f"lane {c.lane} closed over [{c.start:g}, {c.end:g}) m" for c in geo.closures]
    return "; ".join(parts)


def _closed_stdout() -> None:
    """Point stdout at /dev/null: its flush at exit must not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``neolane`` console script."""
    warnings.formatwarning = lambda message, *_, **__: f"neolane: warning: {message}\n"
    try:
        args = build_parser().parse_args(argv)
        code = args.handler(args)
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
