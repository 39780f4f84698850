"""``neolane tune``: the parser and handler of a tuning study (neolane.tuning.study)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_tune_parser(sub) -> None:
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
    p.set_defaults(handler=cmd_tune)


PARSERS = {"tune": add_tune_parser}
"""Command name -> the function registering its parser and handler."""


def cmd_tune(args: argparse.Namespace) -> int:
    """``neolane tune TUNE.toml``: an Optuna study, its held-out evaluation and outputs."""
    from neolane.errors import EXIT_INTERRUPTED
    from neolane.runs.launch import progress
    from neolane.tuning.study import report, run_tune

    try:
        outcome = run_tune(args.config, Path(args.out), args.jobs, progress=progress())
    except KeyboardInterrupt:
        print("neolane: interrupted; finished trials are stored, rerun the same command to "
              "continue", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None
    print(report(outcome))
    return 0
