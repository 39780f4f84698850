"""Command line: ``neolane run SCENARIO [options]``.

Bad input (unknown scenario or field, a value out of range) prints one line naming the
field and what is allowed, and exits with code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from neolane import config, scenarios
from neolane.params import ParamError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise ParamError(message)


def _add_run_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="simulate a scenario over several seeds and print its metrics",
        description="Simulate a scenario for N seeds with the fast engine and print every "
                    "metric (mean and 95%% interval over seeds) for all vehicles, humans and "
                    "CAVs. Units are SI; see docs/model.md for every definition.")
    p.add_argument("scenario", nargs="?", choices=None,
                   help=f"scenario: {', '.join(scenarios.SCENARIOS)} (or from --config)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="read settings from a TOML file (option names as keys, parameter "
                        "sections as tables, e.g. [idm] T = 1.5); options given on the "
                        "command line win")
    for opt in config.OPTIONS:
        flag = "--" + opt.name.replace("_", "-")
        if opt.type is bool:
            p.add_argument(flag, action="store_const", const=True, default=None, help=opt.help)
        else:
            p.add_argument(flag, type=opt.type, default=None, help=opt.help,
                           metavar=opt.name.upper())
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override any parameter, e.g. --set idm.T=1.5 --set lc.cooldown=5 "
                        f"(sections: {', '.join(config.SECTIONS)})")


def build_parser() -> argparse.ArgumentParser:
    """The ``neolane`` argument parser."""
    parser = _Parser(prog="neolane", description="NEO lane-change control for CAVs on a "
                     "fast batched highway microsimulator.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_run_parser(sub)
    return parser


def settings_from_args(args: argparse.Namespace) -> dict:
    """Defaults, then the config file, then the options given, then ``--set``."""
    settings = config.defaults()
    if args.config:
        settings = config.merge(settings, config.load_toml(args.config))
    given = {o.name: getattr(args, o.name) for o in config.OPTIONS
             if getattr(args, o.name) is not None}
    if args.scenario is not None:
        given["scenario"] = args.scenario
    settings = config.merge(settings, given)
    for text in args.set:
        section, fname, value = config.parse_assignment(text)
        settings = config.merge(settings, {section: {fname: value}} if section in config.SECTIONS
                                else {section: value})
    return settings


def _fmt(stat: dict) -> str:
    mean, low, high = stat["mean"], stat["low"], stat["high"]
    if math.isnan(mean):
        return "-"
    if math.isnan(low):
        return f"{mean:.4g}"
    return f"{mean:.4g} [{low:.4g}, {high:.4g}]"


def format_table(summary: dict) -> str:
    """A plain-text table: metrics by row, all / human / CAV by column."""
    from neolane.metrics import CLASS_NAMES, PER_CLASS, PER_RUN, UNITS

    rows = [("metric", *CLASS_NAMES)]
    for m in PER_CLASS:
        unit = f" [{UNITS[m]}]" if m in UNITS else ""
        rows.append((m + unit, *(_fmt(summary[f"{m}_{c}"]) for c in CLASS_NAMES)))
    for m in PER_RUN:
        unit = f" [{UNITS[m]}]" if m in UNITS else ""
        rows.append((m + unit, _fmt(summary[m]), "", ""))
    widths = [max(len(r[j]) for r in rows) for j in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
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


def cmd_run(args: argparse.Namespace) -> int:
    """``neolane run``: simulate, print the summary, write the optional outputs."""
    settings = settings_from_args(args)
    spec = config.resolve(settings)
    for key in ("trajectories", "plot"):
        if settings[key] and Path(settings[key]).suffix not in (
                (".csv", ".parquet") if key == "trajectories" else (".png", ".svg", ".pdf")):
            allowed = ".csv, .parquet" if key == "trajectories" else ".png, .svg, .pdf"
            raise ParamError(f"{key}: file must end in {allowed}, got {settings[key]!r}")

    from neolane import engine, metrics

    seeds = list(range(settings["seed"], settings["seed"] + settings["seeds"]))
    raw = engine.simulate([spec] * len(seeds), seeds, progress=len(seeds) > 16)
    runs = [metrics.run_metrics(row, spec.road.n_lanes) for row in raw]
    summary = metrics.summarise(runs)
    written = []
    if settings["trajectories"] or settings["plot"]:
        every = max(1, round(settings["record_every"] / spec.sim.dt))
        rec = engine.simulate_recorded(spec, seeds[0], every)
        if settings["trajectories"]:
            from neolane.io import write_recording

            written += write_recording(settings["trajectories"], rec)
        if settings["plot"]:
            from neolane.plots import time_space

            path = Path(settings["plot"])
            path.parent.mkdir(parents=True, exist_ok=True)
            title = (f"{settings['scenario']} ({spec.incident.kind} incident), "
                     f"{spec.demand.inflow:g} veh/h/lane, penetration {spec.demand.penetration:g}"
                     f" ({settings['model']}), seed {seeds[0]}")
            time_space(rec, path, spec.road.n_lanes, title, spec.idm.v0)
            written.append(path)
    for path in written:
        cfg = Path(f"{path}.config.toml")
        cfg.write_text(config.dump_toml(settings, spec), encoding="utf-8")
    if settings["json"]:
        print(json.dumps(_clean({"settings": {k: v for k, v in settings.items()},
                                 "spec": spec.to_dict(), "seeds": seeds,
                                 "summary": summary, "runs": runs}), indent=2))
    else:
        print(f"{settings['scenario']}: {spec.incident.kind} incident, "
              f"{spec.demand.inflow:g} veh/h/lane, penetration {spec.demand.penetration:g} "
              f"({settings['model']}), {len(seeds)} seeds; mean [95% CI]")
        print(format_table(summary))
        for path in written:
            print(f"wrote {path} (configuration: {path}.config.toml)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``neolane`` console script."""
    try:
        args = build_parser().parse_args(argv)
        return {"run": cmd_run}[args.command](args)
    except ParamError as e:
        print(f"neolane: error: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
