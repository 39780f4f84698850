"""The paper's configurations give bitwise the results stored before the controller
layer (tests/data/make_reference.py: sampled runs of all four experiments, commit
369b741): refactors of the code must not change a single bit of them."""

import json
from pathlib import Path

import pytest

from neolane import engine, metrics
from neolane.runs.grid import make_run

DATA = json.loads((Path(__file__).parent / "data" / "paper_reference.json").read_text())


@pytest.fixture(scope="module")
def simulated():
    cases = DATA["runs"]
    runs = [make_run(c["settings"], c["seed"]) for c in cases]
    raw = engine.simulate([r.spec for r in runs], [r.seed for r in runs])
    return cases, runs, raw


def test_sampled_paper_runs_are_bitwise_identical(simulated):
    cases, runs, raw = simulated
    assert {c["experiment"] for c in cases} == {"params", "penetration", "mandatory",
                                                "detection"}
    for case, run, row in zip(cases, runs, raw):
        got = metrics.run_metrics(row, run.spec.road.n_lanes)
        for name, value in case["metrics"].items():
            assert float(got[name]).hex() == value, (case["settings"], case["seed"], name)


def test_recorded_trajectory_is_bitwise_identical(simulated):
    _, runs, _ = simulated
    ref = DATA["recorded"]
    run = runs[ref["index"]]
    rec = engine.simulate_recorded(run.spec, run.seed, ref["every"])
    for column, values in ref["fcd_every_97th"].items():
        assert [float(v).hex() for v in rec.fcd[column][::97]] == values, column
