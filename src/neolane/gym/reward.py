"""Rewards of the environments: functions of the accumulators' change over a step.

A reward is a callable ``reward(before, after) -> ndarray`` of the raw accumulator rows
(layout.py) before and after the step, [R, N_METRICS] each, returning one value per run
[R]; any such callable can be passed as ``reward=`` to the environments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from neolane import layout as L

_CLASSES = (L.HUMAN, L.CAV)


def _total(rows: np.ndarray, column: int) -> np.ndarray:
    return sum(rows[:, c * L.N_PER_CLASS + column] for c in _CLASSES)


@dataclass(frozen=True)
class MeanSpeedReward:
    """The mean speed of all vehicles on the road at the end of the step [m/s] (humans
    and CAVs, the incident vehicle excluded; 0 on an empty road) minus
    ``failure_penalty`` [m/s] per routed vehicle that missed its off-ramp in the step
    (mandatory scenario)."""

    failure_penalty: float = 100.0

    def __call__(self, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        steps = _total(after, L.VEH_STEPS) - _total(before, L.VEH_STEPS)
        speed = _total(after, L.SPEED_SUM) - _total(before, L.SPEED_SUM)
        mean = np.divide(speed, steps, out=np.zeros_like(speed), where=steps > 0)
        failures = _total(after, L.FAILURES) - _total(before, L.FAILURES)
        return mean - self.failure_penalty * failures
