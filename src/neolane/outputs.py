"""The traffic outputs of ``neolane run`` for its first seed: the virtual loop detector
table (``--detectors``), the speed heatmap (``--heatmap``) and the fundamental diagram
(``--fd``)."""

from __future__ import annotations

from pathlib import Path

from neolane.detectors import Detectors, setup, table
from neolane.engine import Recording
from neolane.errors import OutputError
from neolane.settings import ParamError, RunOptions, RunSpec


def detector_setup(spec: RunSpec, opts: RunOptions) -> Detectors | None:
    """The detectors the options ask for (None when no output needs them); ParamError for
    bad positions or lanes, or a .parquet table without pyarrow."""
    if not (opts.detectors or opts.fd):
        return None
    if opts.detectors and Path(opts.detectors).suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ParamError("detectors: .parquet needs pyarrow (pip install "
                             "'neolane[parquet]')") from None
    return setup(spec, opts.detector_spacing, opts.detector_interval, opts.detector_positions,
                 opts.detector_lanes)


def write(rec: Recording, spec: RunSpec, opts: RunOptions, title: str) -> list[Path]:
    """Write the asked outputs of a recorded run; the paths written."""
    from neolane import plots
    from neolane.io import write_table

    written = []
    jobs = []
    if opts.detectors:
        jobs.append(("detectors", lambda p: write_table(p, table(rec, spec.idm.length))))
    if opts.heatmap:
        jobs.append(("heatmap", lambda p: plots.heatmap(
            rec, p, spec.road.n_lanes, spec.road.length, f"Speed heatmap: {title}",
            spec.idm.v0_max, spec.road.ramp_pos)))
    if opts.fd:
        jobs.append(("fd", lambda p: plots.fundamental_diagram(
            table(rec, spec.idm.length), p, title, spec.idm)))
    for key, job in jobs:
        path = Path(getattr(opts, key))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            job(path)
        except OSError as e:
            raise OutputError(f"{key}: cannot write {path}: {e.strerror or e}") from None
        written.append(path)
    return written
