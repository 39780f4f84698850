"""Engine against SUMO 1.28 on the same scenario, measured in the same run (per paper run,
one thread): the discretionary task with a stopped incident, 1200 veh/h/lane, 1200 s.

    python -m benchmarks.vs_sumo [--repeat 3]

(a) SUMO alone: the `sumo` binary with its own IDM and LC2013 lane changing, no TraCI, on
    the same network and arrivals (the floor a SUMO user gets); unlike ``run_sumo`` it runs
    without ``--eager-insert`` (SUMO's default insertion) and without the ``--collision.*``
    options, and its
    vTypes have SUMO's default lcAssertive 1;
(b) SUMO with our controller through libsumo (``neolane.backends.sumo.run_sumo``);
(c) the engine, one run on one thread (human-only and NEO at 20%), 10 runs per round.
All three are measured in rounds (--repeat), best of the rounds.
Needs the sumo extra (pip install 'neolane[sumo]').
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import tempfile
import time
from pathlib import Path

import numba

from benchmarks.engine_throughput import vehicle_steps
from neolane import engine, scenarios
from neolane.arrivals import schedule
from neolane.settings.drivers import MODELS


def sumo_alone_seconds(spec, seed: int) -> tuple[float, str]:
    """Wall time of one `sumo` process (load + 1200 s) and its last statistics line."""
    from neolane.backends import sumo as backend
    from neolane.backends import sumo_network as net

    network = net.build_network(spec)
    arr = schedule(spec, seed)
    with tempfile.TemporaryDirectory() as tmp:
        types = backend.types_file(spec, Path(tmp))
        lines = ["<routes>"]  # the incident vehicle is in the types file (types_file)
        for k in range(len(arr)):
            lines.append(f'  <vehicle id="{backend.vehicle_id(k)}" type="human" route="through" '
                         f'depart="{arr.times[k]:.3f}" departLane="{arr.lanes[k]}" '
                         f'departPos="0" departSpeed="max"/>')
        lines.append("</routes>")
        routes = Path(tmp) / "arrivals.rou.xml"
        routes.write_text("\n".join(lines) + "\n")
        cmd = [backend.sumo_binary(), "-n", str(network), "-r", f"{types},{routes}",
               "--step-length", str(spec.sim.dt), "--step-method.ballistic", "true",
               "--time-to-teleport", "-1", "--end", str(spec.sim.horizon), "--no-step-log",
               "true", "--no-warnings", "true", "--duration-log.statistics", "true"]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    ups = [ln.strip() for ln in res.stdout.splitlines() if "UPS" in ln]
    return wall, (ups[-1] if ups else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="rounds, best of N (default: 3)")
    args = parser.parse_args()
    numba.set_num_threads(1)
    base = scenarios.build("discretionary", "stopped", inflow=1200.0)
    quiet = base.replace(idm=dataclasses.replace(base.idm, accel_noise=0.0))
    neo = base.replace(demand=dataclasses.replace(base.demand, penetration=0.2),
                       cav=MODELS["neo"])
    from neolane.backends.sumo import run_sumo

    cases = {"human-only": (base, quiet), "NEO 20%": (neo, neo.replace(idm=quiet.idm))}
    engine.simulate([base], [0])  # compile / load the cache
    eng = dict.fromkeys(cases, float("inf"))
    ctl = dict.fromkeys(cases, float("inf"))
    alone, ups = float("inf"), ""
    # rounds of everything, so that the VM's slow phases (about a second at half speed) fall
    # on all measurements alike; an engine run is ~50x shorter than SUMO's: 10 per round
    for _ in range(args.repeat):
        for name, (spec, sumo_spec) in cases.items():
            eng[name] = min(eng[name], *(_timed(lambda: engine.simulate([spec], [0]))
                                         for _ in range(10)))
            ctl[name] = min(ctl[name], _timed(lambda: run_sumo(sumo_spec, [0],
                                                               insertion="engine")))
        alone, ups = min((alone, ups), sumo_alone_seconds(quiet, 0))
    steps = {name: vehicle_steps(engine.simulate([spec], [0]))
             for name, (spec, _) in cases.items()}
    print("scenario: discretionary, stopped incident, 1200 veh/h/lane, 1200 s, dt 0.25 s; "
          f"one run, one thread, best of {args.repeat} rounds (engine: of {10 * args.repeat})")
    print(f"SUMO alone (IDM + LC2013, no TraCI): {alone:.2f} s per run  [{ups}]")
    print(f"{'case':<11} {'engine s/run':>12} {'veh-steps/s':>12} {'SUMO+ctrl s/run':>16} "
          f"{'x SUMO alone':>13} {'x SUMO+ctrl':>12}")
    for name, t in eng.items():
        print(f"{name:<11} {t:>12.3f} {steps[name] / t:>12.3e} {ctl[name]:>16.2f} "
              f"{alone / t:>13.0f} {ctl[name] / t:>12.0f}")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
