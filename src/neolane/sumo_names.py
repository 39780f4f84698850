"""The names SUMO gives a neolane road, shared by the SUMO backend's network
(``backends.sumo_network``, which builds it) and the SUMO XML outputs (``io``): the
main-road edges, split at every breakpoint of the road's geometry and named ``main``,
``main2``, ... in driving order (the paper's road: ``main``, or ``main`` to ramp_pos and
``main2`` after it), each with the lanes that exist along it (SUMO's lane i of an edge is
neolane's lane ``lane0 + i``), the off-ramp edges ``ramp``, ``ramp2``, ..., the on-ramp
edges ``onramp``, ``onramp2``, ... and the lane width (backends.sumo_network's docstring
says how the network is laid out)."""

from __future__ import annotations

from dataclasses import dataclass

from neolane.settings import ParamError, RunSpec
from neolane.settings.geometry import Geometry

MAIN_EDGE = "main"
RAMP_EDGE = "ramp"
ONRAMP_EDGE = "onramp"
LANE_WIDTH = 3.2
"""Width of every lane [m]."""


@dataclass(frozen=True)
class Edge:
    """A main-road edge: its id, start and end x [m], ``lane0`` (neolane's lane of SUMO's
    lane 0), ``n_lanes`` (SUMO's lanes) and ``closed`` (neolane's lanes among them that
    are disallowed: closed lanes between open ones)."""

    id: str
    start: float
    end: float
    lane0: int
    n_lanes: int
    closed: tuple = ()

    def lanes(self) -> range:
        """neolane's lanes of SUMO's lanes 0..n_lanes - 1."""
        return range(self.lane0, self.lane0 + self.n_lanes)

    def open(self, lane: int) -> bool:
        """Whether neolane's lane ``lane`` is a lane of this edge that vehicles may use."""
        return lane in self.lanes() and lane not in self.closed


@dataclass(frozen=True)
class Layout:
    """The SUMO edges of a road: ``main`` (Edge, in driving order), ``offramps`` (edge id,
    index of the main edge it diverges after, neolane's lane feeding it) per off-ramp of
    Geometry.offramps, ``onramps`` (edge id, index of the main edge whose lane 0 it feeds)
    per on-ramp of Geometry.onramps."""

    main: tuple
    offramps: tuple
    onramps: tuple

    def edge_at(self, x: float) -> int:
        """Index of the main edge holding x [m] (its start <= x < its end; the last edge
        from its start on)."""
        k = 0
        for i, e in enumerate(self.main):
            if x >= e.start:
                k = i
        return k

    def lane_offsets(self) -> dict:
        """{edge id: (x of its start [m], lane0)} of the main edges: neolane's x = x0 +
        SUMO's lane position, neolane's lane = lane0 + SUMO's lane index."""
        return {e.id: (e.start, e.lane0) for e in self.main}

    def route(self, x: float, ramp: int | None = None) -> list[str]:
        """The edges from the main edge holding x [m] to the road end, or (``ramp``: an
        index of Geometry.offramps) to that off-ramp's edge."""
        first = self.edge_at(x)
        if ramp is None:
            return [e.id for e in self.main[first:]]
        edge, after, _ = self.offramps[ramp]
        return [e.id for e in self.main[first:after + 1]] + [edge]


def _numbered(base: str, k: int) -> str:
    """``base`` for k = 0, then base2, base3, ... (main, main2: the paper's names)."""
    return base if k == 0 else f"{base}{k + 1}"


def layout(geo: Geometry) -> Layout:
    """The edges of the road ``geo`` (module docstring)."""
    cuts = {x for _, a, b in geo.stretches for x in (a, b) if 0.0 < x < geo.length}
    cuts |= {pos for pos, _, _ in geo.offramps if 0.0 < pos < geo.length}
    bounds = [0.0] + sorted(cuts) + [geo.length]
    edges = []
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        there = [ln for ln in range(geo.n_lanes) if geo.exists(ln, a)]
        if not there:
            raise ParamError(f"road.closures: no lane is open at {a:g} m")
        lo, hi = there[0], there[-1]
        closed = tuple(ln for ln in range(lo, hi + 1) if ln not in there)
        edges.append(Edge(_numbered(MAIN_EDGE, k), a, b, lo, hi - lo + 1, closed))
    offramps = []
    for j, (pos, lane, _) in enumerate(geo.offramps):
        after = next(i for i, e in enumerate(edges) if e.end >= pos)
        offramps.append((_numbered(RAMP_EDGE, j), after, lane))
    onramps = tuple((_numbered(ONRAMP_EDGE, j), next(i for i, e in enumerate(edges)
                                                     if e.start == r.pos))
                    for j, r in enumerate(geo.onramps))
    return Layout(tuple(edges), tuple(offramps), onramps)


def road_layout(spec: RunSpec) -> Layout:
    """The edges of a spec's road."""
    return layout(Geometry.of(spec))
