"""The browser replay viewer: one self-contained HTML page per run that animates the road
from above (lanes, the incident vehicle, the off-ramp, vehicles by class or speed, lane
changes with their reason).

- ``write_viewer(fcd, lane_changes, meta, out_path)``: a page from FCD and lane-change
  column dicts and a ``RoadMeta``; ``view_recording(rec, spec, out_path, title)``: from an
  engine ``Recording`` (``neolane run --view``, ``neolane replay``).
- ``neolane view TRAJ.csv|.parquet --out run.html`` (``command``): from written files.
- ``browser``: headless Chromium for the tests, the screenshot (``python -m
  neolane.viewer.screenshot``) and the load-time benchmark.

Importing the package is cheap (``neolane --help`` registers ``view`` through
``command``): the names below load on first use.
"""

_LAZY = {"RoadMeta": "neolane.viewer.meta", "view_recording": "neolane.viewer.page",
         "write_viewer": "neolane.viewer.page"}
__all__ = list(_LAZY)


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'neolane.viewer' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(_LAZY[name]), name)
