"""The environments registered with Gymnasium under ``neolane/LaneChange-v0``.

``import neolane.gym`` registers them (Gymnasium 1.x reads no plugin entry points), as does
naming the module in the id: ``gymnasium.make("neolane.gym:neolane/LaneChange-v0")``.
Keywords are LaneChangeEnv's: ``scenario``, ``incident``, ``model``, ``preset`` and every
setting by option name or ``"section.name"``; ``gymnasium.make_vec`` gives the
LaneChangeVectorEnv (one compiled call per step) unless another vectorization mode is asked.
"""

from __future__ import annotations

import importlib.util

ENV_ID = "neolane/LaneChange-v0"


def register_envs() -> None:
    """Register ENV_ID with Gymnasium when it is installed (again: nothing)."""
    if importlib.util.find_spec("gymnasium") is None:
        return
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="neolane.gym.env:LaneChangeEnv",
                           vector_entry_point="neolane.gym.vector:LaneChangeVectorEnv")
