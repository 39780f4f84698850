"""The compact encoding of trajectories for the page: columns as little-endian typed
arrays, gzip-compressed, base64 text (the page inflates them with the browser's own
DecompressionStream).

Per row (rows sorted by time, then id): id (uint32), pos in whole millimetres (int32:
exact for the 3 decimals of the CSV), speed in whole cm/s (uint16: at most 655.35 m/s,
off by at most 5 mm/s), and one byte lane | class << 4 | route << 6. Frames: the distinct
times [s] (float64) and the first row of each (uint32, one more at the end). Lane changes
are few: plain JSON lists.
"""

from __future__ import annotations

import base64
import gzip

import numpy as np

from neolane.codes import REASONS
from neolane.settings import ParamError

MAX_LANES = 16
"""Lanes a row's byte can hold (4 bits), as many as ``road.n_lanes`` allows."""
MAX_SPEED = 655.35
"""Largest speed the uint16 cm/s column holds [m/s]."""


def _codes(column: np.ndarray, labels: tuple, name: str, what: str) -> np.ndarray:
    """Integer codes of a column given as labels (the CSV) or as codes (a Recording)."""
    if column.dtype.kind in "iu":
        codes = column.astype(np.int64)
        bad = (codes < 0) | (codes >= len(labels))
    else:
        lookup = {label: i for i, label in enumerate(labels)}
        codes = np.fromiter((lookup.get(str(v), -1) for v in column), np.int64, len(column))
        bad = codes < 0
    if np.any(bad):
        raise ParamError(f"{what}: column {name} must be one of {', '.join(labels)}, "
                         f"got {column[np.argmax(bad)]!r}")
    return codes


def codes(fcd: dict) -> dict:
    """The FCD columns with class and route as integer codes (``neolane.codes``), checked:
    ParamError naming the column for a value the page cannot show."""
    from neolane.io import CLASS_LABELS, ROUTE_LABELS

    out = {k: np.asarray(fcd[k]) for k in ("time", "id", "lane", "pos", "speed")}
    out["class"] = _codes(np.asarray(fcd["class"]), CLASS_LABELS, "class",
                          "trajectories")
    out["route"] = _codes(np.asarray(fcd["route"]), ROUTE_LABELS, "route", "trajectories")
    checks = (("lane", (out["lane"] >= 0) & (out["lane"] < MAX_LANES), f"[0, {MAX_LANES - 1}]"),
              ("speed", (out["speed"] >= 0) & (out["speed"] <= MAX_SPEED), f"[0, {MAX_SPEED}]"),
              ("pos", np.abs(out["pos"]) < 2e6, "(-2e6, 2e6)"),
              ("id", (out["id"] >= 0) & (out["id"] < 2 ** 32), "[0, 2^32)"),
              ("time", np.isfinite(out["time"]), "finite numbers"))
    for name, ok, allowed in checks:
        if not np.all(ok):
            bad = out[name][np.argmin(ok)]
            raise ParamError(f"trajectories: column {name} must be in {allowed}, got {bad!r}")
    return out


def _pack(values: np.ndarray, dtype: str) -> str:
    return base64.b64encode(gzip.compress(np.ascontiguousarray(values, dtype=dtype).tobytes(),
                                          compresslevel=6, mtime=0)).decode("ascii")


def encode_fcd(fcd: dict) -> dict:
    """The page's trajectory block of FCD columns (codes or labels for class and route)."""
    c = codes(fcd)
    order = np.lexsort((c["id"], c["time"]))
    time = c["time"][order]
    starts = np.flatnonzero(np.r_[True, time[1:] != time[:-1]])
    attr = c["lane"][order] | (c["class"][order] << 4) | (c["route"][order] << 6)
    return {
        "rows": int(len(order)),
        "times": _pack(time[starts], "<f8"),
        "offsets": _pack(np.r_[starts, len(order)], "<u4"),
        "id": _pack(c["id"][order], "<u4"),
        "pos_mm": _pack(np.round(c["pos"][order] * 1000.0), "<i4"),
        "speed_cms": _pack(np.round(c["speed"][order] * 100.0), "<u2"),
        "attr": _pack(attr, "u1"),
    }


def encode_lane_changes(lc: dict | None) -> dict:
    """The page's lane-change block (time [s], id, from, to, pos [m], reason code), sorted
    by time; empty without a log."""
    if lc is None or len(lc["time"]) == 0:
        return {k: [] for k in ("time", "id", "from", "to", "pos", "reason")}
    reason = _codes(np.asarray(lc["reason"]), REASONS, "reason", "lane changes")
    order = np.argsort(np.asarray(lc["time"]), kind="stable")
    col = {k: np.asarray(lc[k])[order] for k in ("time", "id", "from", "to", "pos")}
    return {"time": np.round(col["time"], 3).tolist(), "id": col["id"].astype(int).tolist(),
            "from": col["from"].astype(int).tolist(), "to": col["to"].astype(int).tolist(),
            "pos": np.round(col["pos"], 3).tolist(), "reason": reason[order].tolist()}
