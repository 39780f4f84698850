"""The paper's scenarios ("Problem setup") in a registry of RunSpec factories; every value
can be overridden by settings.

- ``discretionary``: 3 lanes, 2 km; incident 'stopped' (lane 0 at 1500 m, the default) or
  'slow' (lane 0, starting at 100 m, 10 m/s).
- ``mandatory``: 3 lanes, 2 km, off-ramp at 1900 m, 20% of entering vehicles routed to
  it, a slow vehicle at 5 m/s in lane 0 starting at 100 m (the default incident).

Adding a scenario: a function ``name(incident: str | None) -> RunSpec`` decorated with
``@scenario("name")`` (docs/architecture.md).
"""

from __future__ import annotations

from typing import Callable

from neolane.settings import Demand, Incident, ParamError, Road, RunSpec
from neolane.settings.drivers import cav_weights
from neolane.settings.flat import apply, layer

SCENARIOS: dict[str, Callable[[str | None], RunSpec]] = {}
"""Scenario name -> factory of its RunSpec for an incident kind (None: its default)."""
STOPPED_POS = 1500.0
SLOW_POS = 100.0
DISCRETIONARY_SLOW_SPEED = 10.0
MANDATORY_SLOW_SPEED = 5.0


def scenario(name: str):
    """Register a scenario factory under ``name``."""
    def register(factory):
        SCENARIOS[name] = factory
        return factory
    return register


def incident(kind: str, speed: float) -> Incident:
    """The paper's incident vehicle of a kind ('stopped', 'slow' at ``speed`` [m/s],
    'none')."""
    if kind == "stopped":
        return Incident("stopped", lane=0, pos=STOPPED_POS)
    if kind == "slow":
        return Incident("slow", lane=0, pos=SLOW_POS, speed=speed)
    if kind == "none":
        return Incident("none", lane=0, pos=0.0)
    raise ParamError(f"incident: must be one of stopped, slow, none, got {kind!r}")


@scenario("discretionary")
def discretionary(incident_kind: str | None = None) -> RunSpec:
    """The discretionary lane-change task (default incident: stopped)."""
    return RunSpec(road=Road(length=2000.0, n_lanes=3),
                   incident=incident(incident_kind or "stopped", DISCRETIONARY_SLOW_SPEED))


@scenario("mandatory")
def mandatory(incident_kind: str | None = None) -> RunSpec:
    """The mandatory overtaking task (off-ramp at 1900 m, 20% routed; default incident:
    slow)."""
    return RunSpec(road=Road(length=2000.0, n_lanes=3, ramp_pos=1900.0),
                   demand=Demand(routed_share=0.2),
                   incident=incident(incident_kind or "slow", MANDATORY_SLOW_SPEED))


def build(name: str, incident_kind: str | None = None, model: str | None = None,
          **settings) -> RunSpec:
    """A scenario by name, with its default incident unless ``incident_kind`` is given,
    the CAVs of a named model (settings.drivers) when ``model`` is given, and any
    parameters set by option name or dotted key, e.g.
    ``build("mandatory", model="neo", inflow=1400, **{"lc.x_safe": 150})``."""
    if name not in SCENARIOS:
        raise ParamError(f"scenario: must be one of {', '.join(SCENARIOS)}, got {name!r}")
    spec = SCENARIOS[name](incident_kind)
    if model is not None:
        spec = spec.replace(cav=cav_weights(model))
    return apply(spec, layer(settings, allowed_options=()))
