"""Scripted policies: the engine's own lane-change models played through an environment.

A policy is called with the observation and returns the environment's action; these read
the engine's state through the environment (``env.unwrapped.model_actions``), so that
with the same seed a run through the environment is the engine's run of that model bit
for bit (tests/test_gym.py): MOBILPolicy is the ``human`` model (CAVs drive like the
humans), NEOPolicy the ``neo`` model, their CAV section that of
settings.drivers.cav_weights (as scenarios.build(model=...) makes it). With
lc.persistence > 0 or lc.speed_gain_threshold > 0 the run is the engine's only when the
env's CAV model is the policy's (the persistence memory, wanted direction and accumulated
gain, is the engine's).
"""

from __future__ import annotations

from neolane.settings.drivers import cav_weights


class ModelPolicy:
    """The decisions of a named CAV model (settings.drivers.MODELS, with ``overrides`` of
    its weights, e.g. lambda_d=50) for every agent of ``env``."""

    model = "human"

    def __init__(self, env, **overrides):
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.cav = cav_weights(self.model, **overrides)

    def __call__(self, observation=None):
        return self.env.model_actions(self.cav)


class MOBILPolicy(ModelPolicy):
    """Egoistic MOBIL with the humans' weights (the ``human`` model)."""

    model = "human"


class NEOPolicy(ModelPolicy):
    """NEO (the ``neo`` model: lambda_d = lambda_m = 100, realignment on)."""

    model = "neo"
