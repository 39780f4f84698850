"""Engine throughput on the paper's discretionary scenario (stopped incident, 1200 veh/h/lane,
1200 s), in vehicle-steps per second, with the ratio to the plain-Python reference stepper
measured in the same run on the same scenario; with per-CAV V2X reception (profile sidelink:
0.1 s latency, 500 m range, reception falling with distance; 20% and 100% NEO CAVs); and on
the corridor road of issue 24 (9 km, two on-ramps, two off-ramps, a closure; 1000
veh/h/lane, preset realistic, humans only).

    python -m benchmarks.engine_throughput [--quick] [--corridor-only]

A vehicle-step is one vehicle advanced by one time step (lane-change decision included).
JIT compilation is excluded (a warm-up call runs first); batches run in parallel over runs.
Seconds per paper run: see benchmarks.vs_sumo (one run, one thread).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numba
import numpy as np

from neolane import engine, scenarios
from neolane.runs.grid import make_run
from neolane.settings.drivers import MODELS
from neolane.settings.geometry import Closure, OffRamp, OnRamp
from neolane import layout as L


def corridor_spec():
    """The corridor road (issue 24): 9000 m, 3 main lanes and the acceleration lane,
    on-ramps at 1000 and 5000 m (250 m, 500 veh/h), off-ramps at 3000 and 7500 m (10% each),
    lane 3 closed over [6000, 6500) m; 1000 veh/h/lane, no incident, preset realistic."""
    spec = make_run({"scenario": "discretionary", "incident": "none", "preset": "realistic",
                     "inflow": 1000.0}, 0).spec
    return spec.replace(road=dataclasses.replace(
        spec.road, length=9000.0,
        onramps=(OnRamp(1000.0, 250.0, 500.0), OnRamp(5000.0, 250.0, 500.0)),
        offramps=(OffRamp(3000.0, 0.1), OffRamp(7500.0, 0.1)),
        closures=(Closure(3, 6000.0, 6500.0),)))


def vehicle_steps(raw: np.ndarray) -> float:
    """Total vehicle-steps of a batch (incident vehicle excluded, a drain's included)."""
    return float(raw[:, L.HUMAN * L.N_PER_CLASS + L.VEH_STEPS].sum()
                 + raw[:, L.CAV * L.N_PER_CLASS + L.VEH_STEPS].sum()
                 + raw[:, L.DRAIN_VEH_STEPS].sum())


def batch_rate(spec, batch: int, threads: int, r: int) -> float:
    """Vehicle-steps/s of batch number r (seeds r * batch ...) on ``threads`` threads."""
    numba.set_num_threads(threads)
    t0 = time.perf_counter()
    raw = engine.simulate([spec] * batch, list(range(r * batch, (r + 1) * batch)))
    return vehicle_steps(raw) / (time.perf_counter() - t0)


def reference_rate(spec, horizon: float) -> float:
    """Vehicle-steps/s of the plain-Python reference stepper over a shorter horizon."""
    from neolane.reference import run_reference

    short = spec.replace(sim=dataclasses.replace(spec.sim, horizon=horizon))
    t0 = time.perf_counter()
    rec = run_reference(short, seed=0, record_every=10 ** 9)
    return vehicle_steps(rec.metrics[None, :]) / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="batch sizes 1 and 16 only")
    parser.add_argument("--corridor-only", action="store_true",
                        help="the corridor case only (no paper case, no reference)")
    args = parser.parse_args()
    cores = numba.config.NUMBA_NUM_THREADS
    base = scenarios.build("discretionary", "stopped", inflow=1200.0)
    cases = {} if args.corridor_only else {
        "human-only": base,
        "NEO 20%": base.replace(demand=dataclasses.replace(base.demand, penetration=0.2),
                                cav=MODELS["neo"]),
    }
    paper_cases = list(cases)
    if not args.corridor_only:
        for share in (0.2, 1.0):
            neo = cases["NEO 20%"]
            cases[f"sidelink {share:.0%}"] = neo.replace(
                demand=dataclasses.replace(neo.demand, penetration=share),
                detection=neo.detection.replace(profile="sidelink"))
    cases["corridor"] = corridor_spec()
    batches = (1, 16) if args.quick else (1, 16, 256)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"numba {numba.__version__}, numpy {np.__version__}")
    print("scenario: discretionary, stopped incident, 1200 veh/h/lane, 1200 s, dt 0.25 s; "
          "corridor: 9 km, 1000 veh/h/lane, realistic, 1200 s")
    ref = {name: reference_rate(cases[name], horizon=120.0) for name in paper_cases}
    configs = [(name, batch, threads) for name in cases for batch in batches
               for threads in sorted({1, cores})]
    for spec in cases.values():
        engine.simulate([spec], [0])  # compile / load the cache
    # best of 5 rounds (2 for batches of 256) over all configurations: the machine's timing
    # noise is one-sided and comes in slow phases, which rounds spread over the table
    best = dict.fromkeys(configs, 0.0)
    for r in range(5):
        for cfg in configs:
            if cfg[1] < 64 or r < 2:
                best[cfg] = max(best[cfg], batch_rate(cases[cfg[0]], cfg[1], cfg[2], r))
    print(f"\n{'case':<14} {'batch':>5} {'threads':>7} {'veh-steps/s':>12} {'per core':>10} "
          f"{'x reference':>12}")
    for (name, batch, threads), rate in best.items():
        times = f"{rate / ref[name]:>12.0f}" if name in ref else f"{'-':>12}"
        print(f"{name:<14} {batch:>5} {threads:>7} {rate:>12.3e} {rate / threads:>10.3e} "
              f"{times}")
    if ref:
        print("\nreference stepper (plain Python, first 120 s): "
              + ", ".join(f"{k} {v:.3e} veh-steps/s" for k, v in ref.items()))


if __name__ == "__main__":
    main()
