"""``neolane view TRAJ.csv|.parquet --out run.html``: the viewer page of written
trajectories. The road geometry comes from ``--config FILE.toml``, else from the resolved
configuration ``neolane run`` writes beside the trajectories (``TRAJ.csv.config.toml``),
else it is inferred from the rows (``RoadMeta.infer``; the page says so)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_view_parser(sub) -> None:
    """Register ``view`` and its handler on the CLI's subparsers."""
    p = sub.add_parser(
        "view", help="write a browser replay viewer (one self-contained HTML file) of "
                     "recorded trajectories",
        description="Write one self-contained HTML page (no network, no server) that "
                    "animates recorded trajectories (neolane run --trajectories) from above: "
                    "lanes, the incident vehicle, the off-ramp, vehicles by class or speed, "
                    "lane changes with their reason (read from TRAJ_lanechanges.csv beside "
                    "the trajectories). The road geometry is read from --config, else from the "
                    "resolved configuration neolane run writes beside the trajectories "
                    "(m.csv.config.toml for m.csv), else inferred from the rows.")
    p.add_argument("trajectories", metavar="TRAJ", help="TRAJ.csv or TRAJ.parquet")
    p.add_argument("--out", required=True, metavar="FILE.html", help="the page to write")
    p.add_argument("--config", metavar="FILE.toml", default=None,
                   help="the run's configuration (default: the one beside TRAJ, if any)")
    p.add_argument("--title", default="", help="title of the page (default: from the "
                   "configuration, else the file name)")
    p.set_defaults(handler=cmd_view)


PARSERS = {"view": add_view_parser}
"""Command name -> the function registering its parser and handler."""


def road_meta(fcd: dict, traj: Path, config: str | None, title: str):
    """The RoadMeta of ``neolane view`` (see the module docstring)."""
    from neolane.outputs import run_title
    from neolane.settings import ParamError, resolve
    from neolane.viewer.encode import codes
    from neolane.viewer.meta import RoadMeta

    beside = Path(f"{traj}.config.toml")
    if config is not None or beside.is_file():
        path = Path(config) if config is not None else beside
        if not path.is_file():
            raise ParamError(f"config: no such file: {path}")
        spec, opts = resolve.resolve(resolve.layer(resolve.load_toml(str(path))))
        return RoadMeta.from_spec(spec, title or run_title(spec, opts.scenario, opts.model),
                                  source=f"config {path.name}")
    return RoadMeta.infer(codes(fcd), title or traj.name)


def cmd_view(args: argparse.Namespace) -> int:
    """``neolane view``: read, check, write the page, print its path."""
    from neolane.outputs import check_output_file
    from neolane.viewer.page import check_out_path, write_viewer
    from neolane.viewer.read import read_trajectories

    check_output_file("out", check_out_path(args.out))
    traj = Path(args.trajectories)
    fcd, lc = read_trajectories(traj)
    meta = road_meta(fcd, traj, args.config, args.title)
    path = write_viewer(fcd, lc, meta, args.out)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB; road geometry: {meta.source})")
    return 0
