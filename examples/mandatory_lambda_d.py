"""Off-ramp failure rate of routed CAVs at 20% penetration: NEO with and without the
downstream incentive, and the same vehicles driven by humans (docs/reproduction.md).

    python examples/mandatory_lambda_d.py [--seeds 40]

Mandatory scenario, inflows 800-1400 veh/h/lane; failure rate = failures / (failures +
ramp exits) of the CAV class, pooled over seeds and inflows (a ratio of sums).
"""

import argparse
import dataclasses

from neolane import engine, scenarios
from neolane.settings.drivers import cav_weights
from neolane.paper.experiments import INFLOWS
from neolane.metrics import run_metrics

CASES = {
    "NEO, lambda_d = 100 (default)": cav_weights("neo"),
    "NEO, lambda_d = 0": cav_weights("neo", lambda_d=0.0),
    "human-driven": cav_weights("human"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=40, help="seeds per inflow")
    seeds = list(range(parser.parse_args().seeds))
    for name, weights in CASES.items():
        failures = exits = 0.0
        for inflow in INFLOWS:
            base = scenarios.build("mandatory", inflow=inflow)
            spec = base.replace(demand=dataclasses.replace(base.demand, penetration=0.2),
                                cav=weights)
            for row in engine.simulate([spec] * len(seeds), seeds):
                m = run_metrics(row, spec.road.n_lanes)
                failures += m["failures_cav"]
                exits += m["exited_ramp_cav"]
        print(f"{name:<30} CAV failure rate {failures / (failures + exits):.3f} "
              f"({failures:.0f} of {failures + exits:.0f})")


if __name__ == "__main__":
    main()
