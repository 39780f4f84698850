"""The browser replay viewer: one self-contained HTML page per run that animates the road
from above (lanes, the incident vehicle, the off-ramp, vehicles by class or speed, lane
changes with their reason).

- ``write_viewer(fcd, lane_changes, meta, out_path)``: a page from FCD and lane-change
  column dicts and a ``RoadMeta``; ``view_recording(rec, spec, out_path, title)``: from an
  engine ``Recording`` (``neolane run --view``, ``neolane replay``).
- ``neolane view TRAJ.csv|.parquet --out run.html`` (``command``): from written files.
- ``browser``: headless Chromium for the tests, the screenshot (``python -m
  neolane.viewer.screenshot``) and the load-time benchmark.
"""

from neolane.viewer.meta import RoadMeta
from neolane.viewer.page import view_recording, write_viewer

__all__ = ["RoadMeta", "view_recording", "write_viewer"]
