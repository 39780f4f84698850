"""Writing trajectories (SUMO FCD-like columns) and lane-change logs to CSV, Parquet or
SUMO's own XML formats (FCD export and lane-change output, read by sumolib and SUMO's
tools)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from neolane.engine import Recording
from neolane.errors import OutputError
from neolane.layout import FCD_COLUMNS, LC_COLUMNS, REASONS
from neolane.settings import ParamError, RunSpec
from neolane.settings.geometry import Geometry
from neolane.sumo_names import LANE_WIDTH, road_layout

CLASS_LABELS = ("human", "cav", "incident")
ROUTE_LABELS = ("main", "ramp", "failed")


def fcd_table(rec: Recording) -> dict:
    """FCD columns time [s], id, lane, pos [m], speed [m/s], accel [m/s2], class, route."""
    t = dict(rec.fcd)
    t["class"] = np.asarray(CLASS_LABELS, dtype=object)[t["class"]]
    t["route"] = np.asarray(ROUTE_LABELS, dtype=object)[t["route"]]
    return {k: t[k] for k in FCD_COLUMNS}


def lane_change_table(rec: Recording) -> dict:
    """Lane-change log columns time [s], id, from, to, pos [m], reason."""
    t = dict(rec.lane_changes)
    t["reason"] = np.asarray(REASONS, dtype=object)[t["reason"]]
    return {k: t[k] for k in LC_COLUMNS}


CSV_CHUNK = 100_000
"""Rows formatted at a time: writing a CSV needs memory for this many rows, not all."""


def _write_csv(path: Path, table: dict) -> None:
    cols = list(table)
    fmt = ["%.3f" if table[c].dtype.kind == "f" else "%s" for c in cols]
    n = len(table[cols[0]])
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(",".join(cols) + "\n")
        for start in range(0, n, CSV_CHUNK):
            rows = np.empty((min(CSV_CHUNK, n - start), len(cols)), dtype=object)
            for j, c in enumerate(cols):
                rows[:, j] = table[c][start:start + CSV_CHUNK]
            np.savetxt(f, rows, fmt=fmt, delimiter=",")


def _write_parquet(path: Path, table: dict) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ParamError("trajectories: .parquet needs pyarrow (pip install 'neolane[parquet]')"
                         ) from None
    arrays = {k: (v.astype(str) if v.dtype == object else v) for k, v in table.items()}
    pq.write_table(pa.table(arrays), path)


def write_table(path: str | Path, table: dict) -> None:
    """Write a column dict to ``path``; the format follows the suffix (.csv or .parquet)."""
    path = Path(path)
    if path.suffix == ".csv":
        _write_csv(path, table)
    elif path.suffix == ".parquet":
        _write_parquet(path, table)
    else:
        raise ParamError(f"trajectories: file must end in .csv or .parquet, got {path.name!r}")


# -- SUMO XML ---------------------------------------------------------------------------------

def sumo_lanes(spec: RunSpec, lane: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SUMO lane ids (``<edge>_<index>``: the edges of the SUMO backend's network on the
    spec's road, neolane.sumo_names, and SUMO's index of neolane's lane there) and
    positions on that edge [m] of neolane lanes and positions [m]."""
    edges = road_layout(spec).main
    starts = np.array([e.start for e in edges])
    # the edge holding each position (a position before 0 counts on the first edge)
    which = np.maximum(np.searchsorted(starts, pos, side="right") - 1, 0)
    names = np.asarray([e.id for e in edges], dtype=object)[which]
    index = np.asarray(lane) - np.array([e.lane0 for e in edges])[which]
    return names + "_" + index.astype(str).astype(object), pos - starts[which]


def lane_y(spec: RunSpec, lane: np.ndarray) -> np.ndarray:
    """y [m] of lane centres in the SUMO network: the road runs along x with its left edge
    at y = 0 and lanes of LANE_WIDTH spread to the right (lane 0, the rightmost, lowest;
    on a road with on-ramps lane 0 is the acceleration lanes'; the full cross-section
    also where an edge leaves a closed outer lane out)."""
    return -(Geometry.of(spec).n_lanes - np.asarray(lane) - 0.5) * LANE_WIDTH


def _xml_lines(path: Path, head: str, tail: str, lines) -> None:
    with open(path, "w", encoding="utf-8") as f:
        f.write('<?xml version="1.0" encoding="UTF-8"?>\n' + head + "\n")
        for start in range(0, len(lines), CSV_CHUNK):
            f.write("".join(lines[start:start + CSV_CHUNK]))
        f.write(tail + "\n")


def write_fcd_xml(path: str | Path, table: dict, spec: RunSpec) -> None:
    """Trajectories (an :func:`fcd_table`) as SUMO FCD export: ``<timestep time>`` elements
    of ``<vehicle id x y angle type speed pos lane acceleration/>`` (SUMO's attribute
    names; type is the class, as the SUMO backend names its vehicle types; x = neolane's
    pos along the straight road, angle 90 = heading along +x). Rows are grouped by time
    (stable: the given order within a timestep)."""
    table = {k: v[np.argsort(table["time"], kind="stable")] for k, v in table.items()}
    lane_ids, edge_pos = sumo_lanes(spec, table["lane"], table["pos"])
    y = lane_y(spec, table["lane"])
    t = table["time"]
    lines = []
    for i in range(len(t)):
        if i == 0 or t[i] != t[i - 1]:
            if i:
                lines.append("    </timestep>\n")
            lines.append(f'    <timestep time="{t[i]:.3f}">\n')
        lines.append(f'        <vehicle id="{table["id"][i]}" x="{table["pos"][i]:.3f}" '
                     f'y="{y[i]:.3f}" angle="90.00" type="{table["class"][i]}" '
                     f'speed="{table["speed"][i]:.3f}" pos="{edge_pos[i]:.3f}" '
                     f'lane="{lane_ids[i]}" acceleration="{table["accel"][i]:.3f}"/>\n')
    if len(t):
        lines.append("    </timestep>\n")
    _xml_lines(Path(path), '<fcd-export xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
               'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/fcd_file.xsd">',
               "</fcd-export>", lines)


def write_lane_changes_xml(path: str | Path, table: dict, spec: RunSpec) -> None:
    """A lane-change log (a :func:`lane_change_table`) as SUMO lane-change output:
    ``<change id time from to dir pos reason/>`` (from/to as SUMO lane ids, dir +1 to the
    left, pos on the edge [m]; reason is neolane's: speed, mandatory or downstream)."""
    src, edge_pos = sumo_lanes(spec, table["from"], table["pos"])
    dst, _ = sumo_lanes(spec, table["to"], table["pos"])
    lines = [f'    <change id="{table["id"][i]}" time="{table["time"][i]:.3f}" '
             f'from="{src[i]}" to="{dst[i]}" dir="{int(table["to"][i] - table["from"][i])}" '
             f'pos="{edge_pos[i]:.3f}" reason="{table["reason"][i]}"/>\n'
             for i in range(len(table["time"]))]
    _xml_lines(Path(path), '<lanechanges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
               'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/lanechanges_file.xsd">',
               "</lanechanges>", lines)


def lane_change_path(path: str | Path) -> Path:
    """FILE.csv -> FILE_lanechanges.csv (same suffix)."""
    path = Path(path)
    return path.with_name(f"{path.stem}_lanechanges{path.suffix}")


def write_recording(path: str | Path, rec: Recording, spec: RunSpec) -> list[Path]:
    """Write trajectories to ``path`` and the lane changes beside it (.csv, .parquet, or
    .xml: SUMO's FCD and lane-change output on the network of ``spec``'s road); the
    paths written."""
    path = Path(path)
    lc_path = lane_change_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".xml":
            write_fcd_xml(path, fcd_table(rec), spec)
            write_lane_changes_xml(lc_path, lane_change_table(rec), spec)
        else:
            write_table(path, fcd_table(rec))
            write_table(lc_path, lane_change_table(rec))
    except OSError as e:
        raise OutputError(f"trajectories: cannot write {path}: {e.strerror or e}") from None
    return [path, lc_path]
