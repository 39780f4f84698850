"""SUMO itself: libsumo (imported lazily, so that importing the backend needs only numpy
and numba) and the ``sumo`` binary."""

from __future__ import annotations

import contextlib
import sys

from neolane.settings import ParamError


def import_sumo():
    """``libsumo`` (one simulation per process), or ParamError without the sumo extra."""
    try:
        # libsumo prints a pyarrow-version warning on stdout at import: keep stdout clean
        # (e.g. for JSON output) by sending it to stderr
        with contextlib.redirect_stdout(sys.stderr):
            import libsumo
        import sumolib  # noqa: F401  (part of the extra; the network tools need it)
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ParamError("backend sumo: needs the sumo extra: pip install 'neolane[sumo]'") from exc
    return libsumo


def sumo_binary() -> str:
    """Path of the ``sumo`` binary (for libsumo.start's argument list)."""
    from neolane.backends.sumo_network import sumo_tool

    return sumo_tool("sumo")

