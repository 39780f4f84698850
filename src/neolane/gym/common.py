"""What the three environments share: the RunSpec of their arguments, the spaces."""

from __future__ import annotations

import numpy as np

from neolane.gym.observation import ACTIONS, bounds
from neolane.settings import RunSpec


def make_spec(scenario: str, incident: str | None, model: str, spec: RunSpec | None,
              settings: dict) -> RunSpec:
    """``spec`` if given, else the spec of ``scenario``, ``incident``, ``model`` and
    ``settings`` as a sweep point resolves them (the option ``preset``, then any setting by
    option name or ``"section.name"``); the CAV class's model is what CAVs beyond
    max_agents follow."""
    if spec is not None:
        return spec
    from neolane.settings.resolve import SWEEP_OPTIONS, layer, resolve

    point = {"scenario": scenario, "incident": incident, "model": model, **settings}
    return resolve(layer(point, allowed_options=SWEEP_OPTIONS))[0]


def row_space(spec: RunSpec, view: float):
    """The Box of one CAV's observation row (observation.features(spec))."""
    from gymnasium import spaces

    low, high = bounds(spec, view)
    return spaces.Box(low, high, dtype=np.float32)


def run_spaces(spec: RunSpec, view: float, max_agents: int):
    """(observation, action) spaces of one run: Box [K, n_features] (empty rows zero),
    MultiDiscrete [K] of observation.ACTIONS."""
    from gymnasium import spaces

    low, high = bounds(spec, view)
    shape = (max_agents, len(low))
    low = np.minimum(np.broadcast_to(low, shape), 0.0).astype(np.float32)
    high = np.broadcast_to(high, shape).astype(np.float32)
    return (spaces.Box(low, high, dtype=np.float32),
            spaces.MultiDiscrete(np.full(max_agents, len(ACTIONS))))
