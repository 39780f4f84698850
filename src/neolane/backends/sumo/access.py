"""SUMO itself: libsumo (imported lazily, so that importing the backend needs only numpy
and numba), the ``sumo`` binary, the main road's edges."""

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


def edge_index(edges, x: float) -> int:
    """Index in ``edges`` (the main road as (edge id, x of its start [m]) in driving order)
    of the edge holding position x [m]: the last one starting at or before x (the first
    when none does)."""
    k = 0
    for n, (_, start) in enumerate(edges):
        if x >= start:
            k = n
    return k
