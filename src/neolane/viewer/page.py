"""Writing the viewer page: one self-contained HTML file (template, style, script and the
encoded data inline; it loads nothing from the network and needs no server)."""

from __future__ import annotations

import html
import json
from importlib import resources
from pathlib import Path

from neolane import __version__
from neolane.codes import REASONS
from neolane.errors import OutputError
from neolane.settings import ParamError
from neolane.viewer.encode import encode_fcd, encode_lane_changes
from neolane.viewer.meta import RoadMeta
from neolane.viewer.palette import CATEGORY_COLOURS, REASON_COLOURS, speed_colours

HIGHLIGHT_SECONDS = 3.0
"""A lane change stays highlighted for this long after it [s of simulated time]."""


def _asset(name: str) -> str:
    return resources.files("neolane.viewer").joinpath(name).read_text(encoding="utf-8")


def page_html(fcd: dict, lane_changes: dict | None, meta: RoadMeta) -> str:
    """The page's text: FCD columns (time [s], id, lane, pos [m], speed [m/s], class,
    route as labels or codes), the lane-change log (time [s], id, from, to, pos [m],
    reason; None: none shown) and the road."""
    data = {"version": __version__, "meta": meta.to_dict(), "fcd": encode_fcd(fcd),
            "lane_changes": encode_lane_changes(lane_changes),
            "has_lane_changes": lane_changes is not None, "reasons": list(REASONS),
            "palette": {"category": CATEGORY_COLOURS, "reason": REASON_COLOURS,
                        "speed": speed_colours()},
            "highlight_s": HIGHLIGHT_SECONDS}
    # inside <script>, "<" is escaped so that no "</script>" can close the block early
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    title = html.escape(meta.title or "neolane replay")
    return (_asset("template.html").replace("__NEOLANE_TITLE__", title)
            .replace("/*NEOLANE_CSS*/", _asset("viewer.css"))
            .replace("/*NEOLANE_JS*/", _asset("viewer.js"))
            .replace("__NEOLANE_DATA__", blob))


def check_out_path(path: str | Path) -> Path:
    """The page's path; ParamError unless it ends in .html."""
    path = Path(path)
    if path.suffix != ".html":
        raise ParamError(f"view: file must end in .html, got {str(path)!r}")
    return path


def write_viewer(fcd: dict, lane_changes: dict | None, meta: RoadMeta,
                 out_path: str | Path) -> Path:
    """Write the viewer page of one run to ``out_path`` (.html); the path written."""
    path = check_out_path(out_path)
    text = page_html(fcd, lane_changes, meta)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as e:
        raise OutputError(f"view: cannot write {path}: {e.strerror or e}") from None
    return path


def view_recording(rec, spec, out_path: str | Path, title: str = "") -> Path:
    """Write the viewer page of a ``neolane.engine.Recording`` of ``spec`` (one line for
    ``neolane run --view`` and ``neolane replay``); the path written."""
    return write_viewer(rec.fcd, rec.lane_changes, RoadMeta.from_spec(spec, title), out_path)
