"""Running a list of runs from a command (``neolane sweep``, ``reproduce``, ``ablations``,
``sensitivity``): the execution options, the progress switch, and executing into a store
with the interruption's message."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from neolane.errors import EXIT_INTERRUPTED


def add_execution_options(p) -> None:
    """``--jobs`` and ``--ray`` on a command's parser."""
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="local threads (default: all cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run on a Ray cluster instead: 'auto', 'host:port', or 'local' for a "
                        "fresh local Ray instance (needs pip install 'neolane[cluster]')")


def progress() -> bool:
    """Whether to show progress: on a terminal, or with NEOLANE_PROGRESS set."""
    return sys.stderr.isatty() or bool(os.environ.get("NEOLANE_PROGRESS"))


def execute_into(runs, store_path: Path, args) -> int:
    """Execute the runs not yet in the store (``args.jobs``, ``args.ray``); the number
    simulated. Exits with EXIT_INTERRUPTED, saying how to continue, when interrupted."""
    from neolane.runs.executor import Interrupted, check_jobs, execute
    from neolane.runs.store import Store

    check_jobs(args.jobs)  # before the store is created
    with Store(store_path, verify=True) as store:
        try:
            n = execute(runs, store, jobs=args.jobs, ray_address=args.ray, progress=progress())
        except Interrupted as e:
            print(f"neolane: {e}; rerun the same command to continue", file=sys.stderr)
            raise SystemExit(EXIT_INTERRUPTED) from None
    return n
