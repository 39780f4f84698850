"""The names SUMO gives a neolane road, shared by the SUMO backend's network
(``backends.sumo_network``) and the SUMO XML outputs (``io``): the main-road edges (``main``;
with an off-ramp ``main`` to ramp_pos and ``main2`` after it), the off-ramp edge and the
lane width."""

from __future__ import annotations

from neolane.settings import RunSpec

MAIN_EDGE = "main"
MAIN2_EDGE = "main2"
RAMP_EDGE = "ramp"
LANE_WIDTH = 3.2
"""Width of every lane [m]."""


def main_edges(spec: RunSpec) -> list[tuple[str, float]]:
    """The main-road edges in driving order with the x of their start [m]."""
    if spec.road.ramp_pos is None or spec.road.ramp_pos >= spec.road.length:
        return [(MAIN_EDGE, 0.0)]
    return [(MAIN_EDGE, 0.0), (MAIN2_EDGE, float(spec.road.ramp_pos))]


def has_ramp_edge(spec: RunSpec) -> bool:
    """Whether the network has the off-ramp edge."""
    return len(main_edges(spec)) > 1
