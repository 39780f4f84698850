"""Write tests/data/paper_reference.json: the metrics of sampled runs of the paper's four
experiments, as exact hex floats, so that refactors can be checked to be bitwise neutral
(tests/test_paper_reference.py). Generated once on commit 369b741 (before the controller
layer) with ``python tests/data/make_reference.py``; regenerate only when a change of the
paper preset's results is intended, and say so in the commit."""

import json
import random
from pathlib import Path

from neolane import engine, metrics
from neolane.paper import experiments as paper
from neolane.runs.grid import make_run

SAMPLES_PER_EXPERIMENT = 12
SEEDS = (0, 7)


def main() -> None:
    rng = random.Random(2026)
    cases = []
    for exp in paper.EXPERIMENTS:
        pts = paper.points(exp)
        for pt in rng.sample(pts, SAMPLES_PER_EXPERIMENT):
            for seed in SEEDS:
                cases.append((exp, pt, seed))
    runs = [make_run(pt, seed) for _, pt, seed in cases]
    raw = engine.simulate([r.spec for r in runs], [r.seed for r in runs])
    out = []
    for (exp, pt, seed), run, row in zip(cases, runs, raw):
        m = metrics.run_metrics(row, run.spec.road.n_lanes)
        out.append({"experiment": exp, "settings": pt, "seed": seed,
                    "metrics": {k: float(v).hex() for k, v in m.items()}})
    rec = engine.simulate_recorded(runs[0].spec, runs[0].seed, 4)
    trace = {k: [float(v).hex() for v in rec.fcd[k][::97]] for k in ("time", "pos", "speed")}
    path = Path(__file__).with_name("paper_reference.json")
    path.write_text(json.dumps({"runs": out, "recorded": {"index": 0, "every": 4,
                                                           "fcd_every_97th": trace}}, indent=1))
    print(f"wrote {path}: {len(out)} runs")


if __name__ == "__main__":
    main()
