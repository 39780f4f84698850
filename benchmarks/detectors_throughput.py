"""Throughput of the engine with the virtual loop detectors on against off, in the same run.

    python -m benchmarks.detectors_throughput [--rounds 7]

One thread, no trajectory recording: each round times ``engine.kernel.simulate_run`` on 8
paper runs (1200 s) per case, once without detectors and once with the default ones (every
250 m, all lanes, 60 s), alternately. Prints the best vehicle-steps/s of each and the ratio
on / off (the issue's budget: >= 0.90).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from neolane import layout as L
from neolane.arrivals import schedule
from neolane.controller.record import pack_run, pack_weights
from neolane.detectors import setup
from neolane.engine import detector_arrays
from neolane.engine.kernel import simulate_run
from neolane.experiments.grid import make_run

CASES = {
    "stopped, NEO 20%": {"scenario": "discretionary", "incident": "stopped", "model": "neo",
                         "penetration": 0.2},
    "mandatory, NEO 20%": {"scenario": "mandatory", "model": "neo", "penetration": 0.2},
}
RUNS = 8


def timed(runs, with_detectors: bool) -> float:
    """Vehicle-steps/s of the runs, simulated one after the other."""
    steps = 0.0
    wall = 0.0
    for run in runs:
        spec, seed = run.spec, run.seed
        arr = schedule(spec, seed)
        det = setup(spec, 250.0, 60.0) if with_detectors else None
        det_x, acc = detector_arrays(spec, det)
        out = np.zeros(L.N_METRICS)
        rec, lcl, n = np.zeros((0, 8)), np.zeros((0, 6)), np.zeros(1, np.int64)
        args = (pack_run(spec)[()], pack_weights(spec), arr.times, arr.lanes, arr.classes,
                arr.routes, np.int64(seed), out, 0, rec, n, lcl, n, det_x,
                det.interval if det else 1.0, acc)
        t0 = time.perf_counter()
        simulate_run(*args)
        wall += time.perf_counter() - t0
        steps += out[L.HUMAN * L.N_PER_CLASS + L.VEH_STEPS] + out[L.CAV * L.N_PER_CLASS
                                                                   + L.VEH_STEPS]
    return steps / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {platform.python_version()}")
    print("| case | detectors off [veh-steps/s] | on | on / off |")
    print("|---|---|---|---|")
    for name, point in CASES.items():
        runs = [make_run(point, s) for s in range(RUNS)]
        timed(runs[:1], False), timed(runs[:1], True)  # compile or load the cache
        off = on = 0.0
        for _ in range(args.rounds):
            off = max(off, timed(runs, False))
            on = max(on, timed(runs, True))
        print(f"| {name} | {off:.3e} | {on:.3e} | {on / off:.3f} |")


if __name__ == "__main__":
    main()
