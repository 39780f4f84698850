"""The arrival schedule of a run: times, lanes, classes, routes and desired speeds of
entering vehicles.

Drawn once per (spec, seed) with NumPy's PCG64, in a fixed order that does not depend on
the penetration rate or the routed share: lane, then u_cav, then u_route for every
arrival, then (only with idm.v0_spread > 0) the desired-speed factors. A vehicle is a CAV
when u_cav < penetration and routed when u_route < routed_share, so two runs with the same
seed see the same arrivals in the same lanes with the same desired speeds (common random
numbers), and the CAVs at penetration p are a subset of those at p' > p.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from neolane.codes import CAV, HUMAN, MAIN, RAMP
from neolane.settings import RunSpec
from neolane.settings.spec import V0_TRUNCATION


@dataclass(frozen=True)
class Arrivals:
    """times [s] (ascending), lanes, classes (HUMAN / CAV), routes (MAIN / RAMP) and desired
    speeds v0 [m/s]; shape [A]."""

    times: np.ndarray
    lanes: np.ndarray
    classes: np.ndarray
    routes: np.ndarray
    desired_speeds: np.ndarray

    def __len__(self) -> int:
        return len(self.times)


def headway(spec: RunSpec) -> float:
    """Time between two entering vehicles, 3600 / (inflow * n_lanes) [s]."""
    return 3600.0 / (spec.demand.inflow * spec.road.n_lanes)


def schedule(spec: RunSpec, seed: int) -> Arrivals:
    """The arrivals at t = k * headway for 0 <= t < horizon."""
    h = headway(spec)
    n = int(np.ceil(spec.sim.horizon / h - 1e-9))
    times = np.arange(n) * h
    rng = np.random.default_rng(seed)
    lanes = rng.integers(0, spec.road.n_lanes, size=n)
    u_cav = rng.random(n)
    u_route = rng.random(n)
    classes = np.where(u_cav < spec.demand.penetration, CAV, HUMAN).astype(np.int64)
    routes = np.where(u_route < spec.demand.routed_share, RAMP, MAIN).astype(np.int64)
    v0 = np.full(n, spec.idm.v0)
    if spec.idm.v0_spread > 0.0:
        v0 *= speed_factors(rng, n, spec.idm.v0_spread)
    return Arrivals(times, lanes.astype(np.int64), classes, routes, v0)


def speed_factors(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    """n desired-speed factors f ~ N(1, spread), each redrawn until it lies in
    [1 - 2 spread, 1 + 2 spread] (SUMO's ``normc`` speedFactor distribution, truncated at
    V0_TRUNCATION = 2 standard deviations)."""
    f = rng.normal(1.0, spread, n)
    while True:
        out = np.abs(f - 1.0) > V0_TRUNCATION * spread
        if not out.any():
            return f
        f[out] = rng.normal(1.0, spread, int(out.sum()))
