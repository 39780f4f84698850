"""Headless Chromium for the viewer's tests, screenshot and load-time benchmark: the
system's browser (Debian's ``chromium`` package; ``make test`` installs it) driven by
Playwright (``pip install 'neolane[dev]'``), which downloads no browser of its own."""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path

CHROMIUM_ENV = "NEOLANE_CHROMIUM"
"""Environment variable naming the Chromium executable (default: chromium on the PATH)."""


def chromium_path() -> str | None:
    """The Chromium executable, or None when there is none."""
    given = os.environ.get(CHROMIUM_ENV)
    if given:
        return given if Path(given).is_file() else None
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)


@contextmanager
def browser_page(width: int = 1280, height: int = 800):
    """A fresh page (CSS pixels = device pixels) of a headless Chromium, closed on exit.
    RuntimeError when Chromium or Playwright is missing."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise RuntimeError("the viewer's browser checks need Playwright: pip install "
                           "'neolane[dev]'") from None
    exe = chromium_path()
    if exe is None:
        raise RuntimeError(f"no Chromium found (apt-get install chromium, or set {CHROMIUM_ENV})")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": width, "height": height},
                                    device_scale_factor=1)
            yield page
        finally:
            browser.close()


def open_viewer(page, path: str | Path) -> float:
    """Load a viewer page from its file and wait until it has drawn its first frame; the
    milliseconds from the start of navigation to that moment (the page's load time)."""
    page.goto(Path(path).resolve().as_uri())
    return page.evaluate("window.neolaneViewer.ready")
