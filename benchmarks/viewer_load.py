"""The viewer page of a long, busy run: its size, the time to write it and to open it in
headless Chromium, and the time to draw one frame.

    python -m benchmarks.viewer_load

The run: ``neolane run discretionary --incident stopped --inflow 1500 --penetration 0.2
--model neo`` (1200 s, about 1,500 vehicles, recorded every 1 s), seed 0. Load time: from
the start of navigation of the file:// page to its first frame drawn (``ready``), best and
median of ROUNDS fresh pages. Frame: one seek and redraw of the whole road, mean over
SEEKS random times.
"""

from __future__ import annotations

import contextlib
import io
import statistics
import tempfile
import time
from pathlib import Path

ARGS = ["run", "discretionary", "--incident", "stopped", "--inflow", "1500",
        "--penetration", "0.2", "--model", "neo", "--seeds", "1"]
ROUNDS = 5
SEEKS = 200


def main() -> None:
    from neolane.cli import main as cli
    from neolane.viewer.browser import browser_page, open_viewer

    with tempfile.TemporaryDirectory() as tmp:
        traj, page_path = Path(tmp) / "run.csv", Path(tmp) / "run.html"
        with contextlib.redirect_stdout(io.StringIO()):
            assert cli([*ARGS, "--trajectories", str(traj)]) == 0
            t0 = time.perf_counter()
            assert cli(["view", str(traj), "--out", str(page_path)]) == 0
            write_s = time.perf_counter() - t0
        loads, frame_ms = [], 0.0
        for _ in range(ROUNDS):
            with browser_page() as page:
                loads.append(open_viewer(page, page_path))
                frame_ms = page.evaluate(
                    """(n) => { const v = window.neolaneViewer, ts = v.times();
                    const t0 = performance.now();
                    const span = ts[ts.length - 1] - ts[0];
                    for (let i = 0; i < n; i++) v.seek(ts[0] + Math.random() * span);
                    return (performance.now() - t0) / n; }""", SEEKS)
                about = page.locator("#about").inner_text()
        rows = sum(1 for _ in open(traj)) - 1
        print(about)
        print(f"trajectory CSV: {traj.stat().st_size / 1e6:.1f} MB ({rows:,} rows); page: "
              f"{page_path.stat().st_size / 1e6:.2f} MB "
              f"({page_path.stat().st_size / rows:.1f} bytes per row)")
        print(f"neolane view (read the CSV, encode, write): {write_s:.1f} s")
        print(f"load to first frame: best {min(loads):.0f} ms, median "
              f"{statistics.median(loads):.0f} ms over {ROUNDS} fresh pages")
        print(f"one frame (seek + redraw of the whole road): {frame_ms:.2f} ms")


if __name__ == "__main__":
    main()
