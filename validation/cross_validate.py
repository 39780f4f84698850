"""Cross-validation of the neolane engine against Eclipse SUMO (neolane.backends.sumo).

For each case (the paper's: discretionary stopped / slow incident, mandatory scenario,
inflows 800 and 1400 veh/h/lane; the corridor roads, ``--cases onramp,lane-closure,corridor``,
at their scenario's own demand; human-only and NEO at 20% penetration) both backends run
the same seeds with acceleration noise off (SUMO does not reproduce it). Printed per case
and engine: average speed (all vehicles, CAVs), lane changes, the off-ramp failure rate
(roads with off-ramps) and on corridor roads the vehicles that waited at the end of an
acceleration lane (``onramp_stops``) or at a closure (``closure_stops``) and the time
waited at lane ends per vehicle entered (``end_wait_time``), each over the seeds with its
95% interval (``neolane.metrics.interval``, by the metric's kind: t for speeds,
bootstrap for counts, pooled Wilson for the failure rate), and the relative difference
SUMO vs engine. Also: reduced-speed insertions, waiting demand, the share of lane-change
requests SUMO refused and SUMO's collisions (vehicle-steps per run, the
``guard_activations`` column of the SUMO runs).

    python -m validation.cross_validate                 # 10 seeds, full horizon
    python -m validation.cross_validate --seeds 3 --horizon 300
    python -m validation.cross_validate --cases onramp,lane-closure,corridor \
        --insertion engine --seeds 3 --horizon 600       # the corridor roads
    python -m validation.cross_validate --insertion engine   # isolate insertion effects
    python -m validation.cross_validate --insertion engine --execution moveTo
                                          # lane changes at once, unchecked by SUMO
    python -m validation.cross_validate --lc-assertive 1     # SUMO's default gap check
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

import numpy as np

from neolane import scenarios
from neolane.settings import drivers
from neolane.engine import simulate
from neolane.metrics import interval, run_metrics
from neolane.settings import RunSpec
from neolane.settings.geometry import Geometry

INFLOWS = (800.0, 1400.0)
"""The paper's cases' inflows [veh/h/lane] (the corridor cases: their scenario's)."""
CASES = (("disc-stopped", "discretionary", "stopped"), ("disc-slow", "discretionary", "slow"),
         ("mandatory", "mandatory", "slow"))
CORRIDOR_CASES = (("onramp", "onramp", "none"), ("lane-closure", "lane-closure", "none"),
                  ("corridor", "corridor", "none"))
METRICS = (("avg_speed_all", "speed all [m/s]"), ("avg_speed_cav", "speed CAV [m/s]"),
           ("lane_changes_all", "lane changes"), ("failure_rate_all", "failure rate"),
           ("onramp_stops_all", "on-ramp stops"), ("closure_stops_all", "closure stops"),
           ("end_wait_time_all", "lane-end wait [s/veh]"))


def case_metrics(spec: RunSpec, neo: bool) -> list[tuple[str, str]]:
    """The METRICS rows of a case: the CAV speed with CAVs, the failure rate with
    off-ramps, the on-ramp stops with on-ramps, the closure stops with closures and the
    lane-end wait on a corridor road."""
    geo = Geometry.of(spec)
    shown = {"avg_speed_all": True, "avg_speed_cav": neo, "lane_changes_all": True,
             "failure_rate_all": bool(geo.offramps), "onramp_stops_all": bool(geo.onramps),
             "closure_stops_all": bool(geo.closures), "end_wait_time_all": not geo.plain}
    return [(key, label) for key, label in METRICS if shown[key]]


def case_spec(scenario: str, incident: str, inflow: float | None, neo: bool,
              horizon: float | None) -> RunSpec:
    """The scenario spec (inflow [veh/h/lane]; None: the scenario's), noise off, NEO CAVs
    at 20% when ``neo``."""
    spec = scenarios.build(scenario, incident, **({} if inflow is None else {"inflow": inflow}))
    spec = spec.replace(idm=dataclasses.replace(spec.idm, accel_noise=0.0))
    if neo:
        spec = spec.replace(cav=drivers.MODELS["neo"],
                            demand=dataclasses.replace(spec.demand, penetration=0.2))
    if horizon is not None:
        spec = spec.replace(sim=dataclasses.replace(spec.sim, horizon=horizon))
    return spec


def _fmt(ci) -> str:
    mean, lo, hi, n = ci
    if n == 0 or not math.isfinite(mean):
        return "–"
    if abs(mean) >= 100:
        return f"{mean:.0f} [{lo:.0f}, {hi:.0f}]"
    if abs(mean) < 1 and mean != 0:
        return f"{mean:.3f} [{lo:.3f}, {hi:.3f}]"
    return f"{mean:.2f} [{lo:.2f}, {hi:.2f}]"


def _rel(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return "–"
    return f"{100.0 * (a - b) / abs(b):+.1f}%"


def main(argv=None) -> int:
    from neolane.backends import sumo as sb

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per case (default 10)")
    ap.add_argument("--horizon", type=float, default=None,
                    help="simulated time [s] (default: the scenario's 1200 s)")
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES),
                    help="comma-separated subset of "
                         + ", ".join(c[0] for c in CASES + CORRIDOR_CASES)
                         + " (default: the paper's)")
    ap.add_argument("--inflows", default=None,
                    help="comma-separated inflows [veh/h/lane] (default: "
                         + ",".join(f"{i:g}" for i in INFLOWS)
                         + " for the paper's cases, the scenario's for the corridor roads)")
    ap.add_argument("--lc-assertive", type=float, default=sb.LC_ASSERTIVE,
                    help="lcAssertive of SUMO's vTypes (default: backends.sumo.LC_ASSERTIVE "
                         f"= {sb.LC_ASSERTIVE:g})")
    ap.add_argument("--insertion", choices=("sumo", "engine"), default="sumo",
                    help="SUMO-side insertion: SUMO's departSpeed=max (default) or the "
                         "engine's queue and insertion-speed rule")
    ap.add_argument("--execution", choices=("changeLane", "moveTo"), default="changeLane",
                    help="how SUMO executes our lane changes: changeLane requests (default) "
                         "or moveTo at once, before the move, as in the engine")
    args = ap.parse_args(argv)
    seeds = list(range(1, args.seeds + 1))
    given = None if args.inflows is None else [float(x) for x in args.inflows.split(",")]
    wanted = set(args.cases.split(","))
    known = {c[0] for c in CASES + CORRIDOR_CASES}
    if not wanted <= known:
        ap.error(f"--cases: unknown {', '.join(sorted(wanted - known))}")
    assertive = args.lc_assertive
    header = ("| case | inflow | CAVs | metric | engine | SUMO | SUMO vs engine |\n"
              "|---|---|---|---|---|---|---|")
    lines = [header]
    extra = ["| case | inflow | CAVs | reduced insertions engine / SUMO | waiting engine / SUMO"
             " | SUMO refused requests | SUMO collisions |", "|---|---|---|---|---|---|---|"]
    t0 = time.time()
    for name, scenario, incident in CASES + CORRIDOR_CASES:
        if name not in wanted:
            continue
        inflows = given or (list(INFLOWS) if (name, scenario, incident) in CASES else [None])
        for inflow in inflows:
            for neo in (False, True):
                spec = case_spec(scenario, incident, inflow, neo, args.horizon)
                eng = simulate([spec] * len(seeds), seeds)
                me = [run_metrics(row, spec.road.n_lanes) for row in eng]
                ms, refused, requested = [], 0, 0
                for seed in seeds:
                    r = sb.run_one(spec, seed, lc_assertive=assertive, insertion=args.insertion,
                                  execution=args.execution)
                    ms.append(run_metrics(r["metrics"], spec.road.n_lanes))
                    ctl = r["controller"]
                    requested += ctl.requests
                    refused += ctl.requests - int(ctl.lane_changes.sum())
                cav = "NEO 20%" if neo else "none"
                q = spec.demand.inflow
                for key, label in case_metrics(spec, neo):
                    ce = interval(key, {k: [m[k] for m in me] for k in me[0]})
                    cs = interval(key, {k: [m[k] for m in ms] for k in ms[0]})
                    lines.append(f"| {name} | {q:g} | {cav} | {label} | {_fmt(ce)} | "
                                 f"{_fmt(cs)} | {_rel(cs[0], ce[0])} |")
                avg = lambda rows, k: float(np.mean([m[k] for m in rows]))  # noqa: E731
                extra.append(
                    f"| {name} | {q:g} | {cav} | {avg(me, 'reduced_insertions'):.1f} / "
                    f"{avg(ms, 'reduced_insertions'):.1f} | {avg(me, 'waiting'):.1f} / "
                    f"{avg(ms, 'waiting'):.1f} | "
                    f"{100.0 * refused / max(requested, 1):.1f}% of {requested / len(seeds):.0f}"
                    f" per run | {avg(ms, 'guard_activations'):.1f} |")
                print(f"# {name} {q:g} {cav}: done ({time.time() - t0:.0f} s)",
                      file=sys.stderr, flush=True)
    print(f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}), horizon "
          f"{args.horizon if args.horizon else 'scenario default'}, noise off, "
          f"lcAssertive {assertive:g}, SUMO insertion: {args.insertion}, "
          f"lane changes: {args.execution}\n")
    print("\n".join(lines))
    print()
    print("\n".join(extra))
    print(f"\n(wall time {time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
