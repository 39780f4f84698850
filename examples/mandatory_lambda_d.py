"""Off-ramp failure rate of routed CAVs at 20% penetration: NEO with and without the
downstream incentive, and the same vehicles driven by humans (docs/reproduction.md).

    python examples/mandatory_lambda_d.py [--seeds 40]

Mandatory scenario, inflows 800-1400 veh/h/lane; failure rate = failures / (failures +
ramp exits) of the CAV class, pooled over seeds and inflows (a ratio of sums).
"""

import argparse
import dataclasses

from neolane import engine, scenarios
from neolane.drivers import cav_weights
from neolane.engine import layout as L
from neolane.experiments.paper import INFLOWS

CASES = {
    "NEO, lambda_d = 100 (default)": cav_weights("neo"),
    "NEO, lambda_d = 0": cav_weights("neo", lambda_d=0.0),
    "human-driven": cav_weights("human"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=40, help="seeds per inflow")
    seeds = list(range(parser.parse_args().seeds))
    cav = L.CAV * L.N_PER_CLASS
    for name, weights in CASES.items():
        failures = exits = 0.0
        for inflow in INFLOWS:
            base = scenarios.mandatory(inflow=inflow)
            spec = base.replace(demand=dataclasses.replace(base.demand, penetration=0.2),
                                cav=weights)
            raw = engine.simulate([spec] * len(seeds), seeds)
            failures += raw[:, cav + L.FAILURES].sum()
            exits += raw[:, cav + L.EXITED_RAMP].sum()
        print(f"{name:<30} CAV failure rate {failures / (failures + exits):.3f} "
              f"({failures:.0f} of {failures + exits:.0f})")


if __name__ == "__main__":
    main()
