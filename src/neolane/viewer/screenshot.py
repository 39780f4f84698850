"""The README's picture of the viewer (docs/figures/viewer.png):

    python -m neolane.viewer.screenshot [OUT.png]

Simulates the README's run (``neolane run mandatory --penetration 0.2 --model neo --view
run.html``: the first seed, 0), writes its page, opens it in headless Chromium
(``neolane.viewer.browser``), seeks to TIME, zooms to the section before the off-ramp,
hovers one routed vehicle and saves the page as a PNG.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

TIME = 250.0
"""Shown time [s]: the slow incident vehicle (5 m/s from 100 m) is at about 1350 m."""
SECTION = (1150.0, 1950.0)
"""Shown section [m]: the incident vehicle, the queue behind it and the off-ramp."""


def simulate_page(out: Path) -> Path:
    """The README run's viewer page, written to ``out``."""
    from neolane import engine
    from neolane.outputs import run_title
    from neolane.settings import resolve
    from neolane.viewer import view_recording

    spec, opts = resolve.resolve(resolve.layer({"scenario": "mandatory", "penetration": 0.2,
                                                "model": "neo"}))
    rec = engine.simulate_recorded(spec, opts.seed, round(opts.record_every / spec.sim.dt))
    return view_recording(rec, spec, out, run_title(spec, opts.scenario, opts.model, opts.seed))


def screenshot(page_path: Path, png: Path, time: float = TIME,
               section: tuple = SECTION) -> Path:
    """Save the page at ``time`` [s], zoomed to ``section`` [m], hovering the routed
    vehicle furthest downstream outside lane 0 (at least 400 m before the section's end,
    so that its tooltip leaves the off-ramp visible), as ``png``."""
    from neolane.viewer.browser import browser_page, open_viewer

    with browser_page(width=1280, height=720) as page:
        open_viewer(page, page_path)
        page.evaluate("([t, a, b]) => { window.neolaneViewer.seek(t); "
                      "window.neolaneViewer.setView(a, b); }", [time, *section])
        routed = [v for v in page.evaluate("window.neolaneViewer.drawn()")
                  if v["route"] == "ramp" and v["lane"] > 0 and v["pos"] < section[1] - 400]
        if routed:
            v = max(routed, key=lambda v: v["pos"])
            p = page.evaluate("([x, l]) => window.neolaneViewer.toScreen(x, l)",
                              [v["pos"] - 2.5, v["lane"]])
            box = page.locator("#road").bounding_box()
            page.mouse.move(box["x"] + 1 + p["x"], box["y"] + 1 + p["y"])
        height = page.evaluate("document.body.scrollHeight") + 12
        png.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(png), clip={"x": 0, "y": 0, "width": 1280,
                                             "height": min(height, 720)})
    return png


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m neolane.viewer.screenshot",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("out", nargs="?", default="docs/figures/viewer.png", help="the PNG")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        page = simulate_page(Path(tmp) / "run.html")
        png = screenshot(page, Path(args.out))
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
