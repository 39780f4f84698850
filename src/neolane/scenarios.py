"""The paper's two scenarios ("Problem setup"), as RunSpec factories; every value overridable.

- ``discretionary``: 3 lanes, 2 km; incident 'stopped' (lane 0 at 1500 m) or 'slow'
  (lane 0, starting at 100 m, 10 m/s).
- ``mandatory``: 3 lanes, 2 km, off-ramp at 1900 m, 20% of entering vehicles routed to
  it, a slow vehicle at 5 m/s in lane 0 starting at 100 m.
"""

from __future__ import annotations

from neolane.params import Demand, Incident, ParamError, Road, RunSpec

SCENARIOS = ("discretionary", "mandatory")
STOPPED_POS = 1500.0
SLOW_POS = 100.0
DISCRETIONARY_SLOW_SPEED = 10.0
MANDATORY_SLOW_SPEED = 5.0


def incident(kind: str, speed: float) -> Incident:
    """The paper's incident vehicle of a kind ('stopped', 'slow' at ``speed``, 'none')."""
    if kind == "stopped":
        return Incident("stopped", lane=0, pos=STOPPED_POS, speed=0.0)
    if kind == "slow":
        return Incident("slow", lane=0, pos=SLOW_POS, speed=speed)
    if kind == "none":
        return Incident("none", lane=0, pos=0.0, speed=0.0)
    raise ParamError(f"incident: must be one of stopped, slow, none, got {kind!r}")


def discretionary(incident_kind: str = "stopped", inflow: float = 1200.0) -> RunSpec:
    """The discretionary lane-change task."""
    return RunSpec(road=Road(length=2000.0, n_lanes=3),
                   demand=Demand(inflow=inflow),
                   incident=incident(incident_kind, DISCRETIONARY_SLOW_SPEED))


def mandatory(incident_kind: str = "slow", inflow: float = 1200.0) -> RunSpec:
    """The mandatory overtaking task (off-ramp at 1900 m, 20% routed)."""
    return RunSpec(road=Road(length=2000.0, n_lanes=3, ramp_pos=1900.0),
                   demand=Demand(inflow=inflow, routed_share=0.2),
                   incident=incident(incident_kind, MANDATORY_SLOW_SPEED))


def build(name: str, incident_kind: str | None = None, inflow: float = 1200.0) -> RunSpec:
    """A scenario by name with its default incident unless ``incident_kind`` is given."""
    if name == "discretionary":
        return discretionary(incident_kind or "stopped", inflow)
    if name == "mandatory":
        return mandatory(incident_kind or "slow", inflow)
    raise ParamError(f"scenario: must be one of {', '.join(SCENARIOS)}, got {name!r}")
