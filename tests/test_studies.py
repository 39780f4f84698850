"""Ablations and sensitivity: the verdict matrix on synthetic results, the shipped sweep
files, the resumable study command, bad input; the two settings the sensitivity study
added (noise scaling, insertion deceleration) against their definitions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import small_spec
from test_reference_parity import both

from neolane.cli import main
from neolane.controller.insertion import insert_speed
from neolane.controller.record import pack_run
from neolane.engine import simulate_recorded
from neolane.paper import ablations
from neolane.paper import pages
from neolane.paper import experiments as paper
from neolane.paper import sensitivity
from neolane.paper import studies
from neolane.paper import variations
from neolane.runs.grid import make_run, read_sweep
from neolane.paper.experiments import Design, Results
from neolane.paper.report import Finding, findings
from neolane.runs.store import Store
from neolane.paper.variations import DEFAULT, Row, Variation
from neolane.settings import IDMParams, RunSpec

TINY = Design(inflows=(800.0,), penetrations=(0.2, 1.0), noise=((0.0, 0.0), (250.0, 5.0)),
              horizon=30.0)
"""A study design small enough for a test (one inflow, two rates, 30 s runs)."""


# --- the verdict matrix on synthetic results ------------------------------------------------

def _table(alt_all, alt_cav, neo0_all, neo0_cav, seeds=range(4)):
    """Synthetic stored runs of the parameter experiment: per incident and seed a baseline
    at 20 m/s (all, CAVs) and each CAV model at the given speeds (+ a per-seed wobble of
    +-0.01 m/s, so intervals are finite); NEO (λp = 1) drives like NEO (λp = 0)."""
    rows = []
    models = {("human", 0.0): (20.0, 20.0), ("altruistic-mobil", 1.0): (alt_all, alt_cav),
              ("neo", 0.0): (neo0_all, neo0_cav), ("neo", 1.0): (neo0_all, neo0_cav)}
    for inc in ("stopped", "slow"):
        for seed in seeds:
            wobble = 0.01 * (seed % 2 * 2 - 1)
            for (model, lp), (va, vc) in models.items():
                rows.append({"key": f"{inc}{seed}{model}{lp}", "model": model, "lambda_p": lp,
                             "sigma_x": 0.0, "sigma_v": 0.0, "scenario": "discretionary",
                             "incident": inc, "inflow": 800.0, "penetration": 0.2,
                             "seed": seed, "avg_speed_all": va + wobble,
                             "avg_speed_cav": vc + wobble})
    return {k: [r[k] for r in rows] for k in rows[0]}


def _row(label, table):
    res = Results(table)
    return Row(Variation(label, {label: 1.0} if label != "default" else {}), res,
               findings(res, ["params"], TINY), len(table["key"]), len(table["key"]),
               label == "default")


def test_verdicts_of_synthetic_rows_and_the_matrix():
    # altruistic: all +5%, CAVs -5% -> holds; NEO λp=0: all +1%, CAVs +1% -> balanced and
    # smaller: holds; NEO λp=1 (= λp=0) below Altruistic MOBIL but balanced -> mixed
    ref = _row("default", _table(21.0, 19.0, 20.2, 20.2))
    assert [f.verdict for f in ref.findings] == ["holds", "holds", "mixed"]
    assert ref.findings[0].key == "all +5.00/+5.00%"
    # altruistic slower than the baseline: no comparison true -> does not hold
    worse = _row("a", _table(19.0, 19.5, 20.2, 20.2))
    assert worse.findings[0].verdict == "does not hold"
    # NEO above Altruistic MOBIL and balanced -> NEO (λp = 1) holds, NEO (λp = 0) mixed
    better = _row("b", _table(20.1, 19.0, 20.6, 20.6))
    assert [f.verdict for f in better.findings] == ["holds", "mixed", "holds"]
    text = variations.matrix([ref, worse, better])
    lines = text.splitlines()
    assert lines[0].startswith("| choice = value | Altruistic MOBIL | NEO (λp = 0) |")
    assert "| preset as shipped | holds (all +5.00/+5.00%) |" in lines[2]
    assert "**does not hold**" in lines[3] and "**holds**" in lines[4]
    assert "| 32 |" in lines[2]  # stored runs: 2 incidents x 4 seeds x 4 models
    assert variations.robust([ref, worse, better]) == []
    assert variations.robust([ref, better]) == ["Altruistic MOBIL"]
    # the row that explains the mixed NEO (λp = 1) verdict is one where it holds; of two,
    # the one that moves its key number (lead over Altruistic MOBIL, -4 pts) most
    row, f = variations.explain("NEO (λp = 1)", [ref, better])
    assert row is better and f.verdict == "holds" and f.key == "lead +2.50/+2.50 pts"
    row, f = variations.explain("NEO (λp = 1)", [ref, better, worse])
    assert row is worse and f.key == "lead +6.00/+6.00 pts"
    assert variations.explain("Altruistic MOBIL", [ref, worse]) is None  # nothing better


# --- the shipped sweep files -----------------------------------------------------------------

ISSUE_CHOICES = {
    "lc.threshold": {0.1, 0.2, 0.3}, "lc.b_safe": {2.0, 4.0, 6.0},
    "lc.cooldown": {1.0, 3.0, 6.0}, "lc.x_safe": {50.0, 100.0, 200.0},
    "detection.queue_speed": {12.0, 16.0}, "detection.queue_gap": {25.0, 40.0, 60.0},
    "detection.period": {0.5, 1.0, 2.0}, "idm.noise_scaling": {"sqrt-dt", "per-step"},
}


def test_sweep_files_parse_and_cover_every_listed_choice():
    shipped = sorted(p.name for p in sensitivity.SWEEPS.glob("*.toml"))
    assert shipped == sorted(p.name for p in sensitivity.sweep_files())
    for path in sensitivity.sweep_files():
        sweep = read_sweep(str(path))
        assert len(sweep.seeds) >= 30 and sweep.name == path.stem
    rows, n_runs = sensitivity.variations()
    assert rows[0] == DEFAULT and n_runs >= 30
    varied = {}
    for v in rows[1:]:
        for k, value in v.settings.items():
            varied.setdefault(k, set()).add(value)
    for key, values in ISSUE_CHOICES.items():
        assert values <= varied[key], key
    assert {"idm.insert_decel", "lc.insert_hold"} <= set(varied)  # the insertion rule
    # only the broadcast's settings are NEO-only
    assert all(v.neo_only == all(k.startswith("detection.") for k in v.settings)
               for v in rows[1:])
    # every row resolves under both presets (e.g. b_safe = 6 with b_safe_urgent >= 6)
    point = paper.points("mandatory", TINY)[0]
    for preset in ("paper", "realistic"):
        for v in rows:
            make_run({**point, "preset": preset, **v.settings}, 0)


def test_preset_values_share_the_presets_runs():
    threshold = [Variation("t", {"lc.threshold": t}) for t in (0.1, 0.2)]
    assert variations.is_preset_value(threshold[0], "paper", TINY)
    assert not variations.is_preset_value(threshold[1], "paper", TINY)
    assert variations.is_preset_value(threshold[1], "realistic", TINY)
    # a NEO-only row changes NEO's runs and shares every other run with the preset
    gap = Variation("g", {"detection.queue_gap": 25.0}, neo_only=True)
    mine = {r.key: r for r in variations.row_runs(gap, "paper", 1, TINY)}
    base = {r.key: r for r in variations.row_runs(DEFAULT, "paper", 1, TINY)}
    shared = mine.keys() & base.keys()
    assert shared and all(mine[k].labels["model"] != "neo" for k in shared)
    assert all(r.spec.detection.queue_gap == 25.0 for k, r in mine.items() if k not in base)


# --- the study command: resumable, bad input --------------------------------------------------

@pytest.fixture
def tiny_study(monkeypatch):
    design = dataclasses.replace(TINY, penetrations=(0.2,), horizon=10.0)
    for module in (studies, pages):
        monkeypatch.setattr(module, "STUDY_DESIGN", design)
    monkeypatch.setattr(sensitivity, "CHOICES", {"MOBIL threshold": ("mobil-threshold",),
                                                 "jam-tail rule": ("queue-gap",)})


def test_sensitivity_resumes_without_duplicates(tiny_study, tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["sensitivity", "--runs", "2", "--out", str(out), "--jobs", "1"]) == 0
    first = capsys.readouterr().out
    with Store(out / "results.duckdb") as store:
        n2 = store.count()
    # the interrupted study is the same study on fewer seeds: rerun with all of them
    assert main(["sensitivity", "--runs", "3", "--out", str(out), "--jobs", "1"]) == 0
    second = capsys.readouterr().out
    with Store(out / "results.duckdb") as store:
        keys = store.table()["key"]
    assert len(keys) == len(set(keys)) == n2 * 3 // 2
    assert f"({n2 // 2} simulated now, {n2} already stored)" in second, (first, second)
    assert main(["sensitivity", "--runs", "3", "--out", str(out), "--jobs", "1"]) == 0
    assert "(0 simulated now" in capsys.readouterr().out
    page = (out / "sensitivity.md").read_text()
    # the default row, 0.1 (paper's own), 0.2, 0.3, queue gaps 25, 40 (own), 60
    assert page.count("\n| ") == 1 + 7
    assert "lc.threshold = 0.1 (the preset's value)" in page
    assert "3 runs (seeds 0-2) per point" in page
    assert main(["report", str(out), "--out", str(tmp_path / "docs")]) == 0
    assert (tmp_path / "docs" / "sensitivity.md").exists()


@pytest.mark.parametrize("argv, message", [
    (["sensitivity", "--preset", "nope"], "argument --preset: invalid choice: 'nope'"),
    (["sensitivity", "--runs", "0"], "runs: must be an integer in [1, "),
    (["ablations", "--runs", "-3"], "runs: must be an integer in [1, "),
    (["report", "no-such-folder"], "folders: no-such-folder is not a directory"),
])
def test_bad_study_input_exits_2_with_one_line(argv, message, capsys, tmp_path,
                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "results").exists()


# --- the settings the study added -------------------------------------------------------------

def test_per_step_noise_is_sqrt_dt_noise_with_sigma_over_sqrt_dt():
    # dt = 0.25: sqrt(dt) = 0.5 exactly, so 0.2 per step is 0.4 m/s^2.5 under sqrt-dt
    per_step = small_spec(idm=IDMParams(accel_noise=0.2, noise_scaling="per-step"),
                          inflow=1500.0)
    scaled = small_spec(idm=IDMParams(accel_noise=0.4), inflow=1500.0)
    a, b = simulate_recorded(per_step, 3, 4), simulate_recorded(scaled, 3, 4)
    assert np.array_equal(a.fcd["speed"], b.fcd["speed"]) and len(a.fcd["speed"]) > 100
    both(per_step, 3)  # and the reference stepper agrees


def test_insertion_speed_grows_with_the_allowed_deceleration():
    specs = [RunSpec(idm=IDMParams(insert_decel=d)) for d in (1.0, 2.0, 4.0)]
    records = [pack_run(s)[()] for s in specs]  # the record as the SUMO backend passes it
    default = pack_run(RunSpec())[()]
    for gap in np.linspace(2.0, 80.0, 40):
        for v_lead in (0.0, 5.0, 15.0):
            v = [insert_speed(gap, v_lead, r, 20.0) for r in records]
            assert v[0] <= v[1] <= v[2]
            assert v[1] == insert_speed(gap, v_lead, default, 20.0)  # none means b = 2 m/s2
    assert insert_speed(20.0, 0.0, records[2], 20.0) > insert_speed(20.0, 0.0, records[0], 20.0)
    both(small_spec(idm=dataclasses.replace(IDMParams(), insert_decel=4.0), inflow=1800.0), 5)


def _synthetic(variation, mandatory_verdict, failures):
    f = Finding("mandatory", "claim", mandatory_verdict, "numbers",
                f"CAV failures {failures:.3f} vs 0.060", failures / 0.060)
    g = Finding("Altruistic MOBIL", "claim", "mixed", "numbers", "all -4.00/-1.00%", -2.5)
    return Row(variation, None, [g, f], 1, 1, False)


def test_the_carrying_component_is_the_removal_that_moves_the_key_number_most():
    removed = dict(zip(("no downstream term", "no mandatory term", "no realignment"),
                       ablations.REMOVALS))
    rows = [_synthetic(DEFAULT, "mixed", 0.062),
            _synthetic(removed["no downstream term"], "holds", 0.020),
            _synthetic(removed["no mandatory term"], "mixed", 0.300),
            _synthetic(removed["no realignment"], "mixed", 0.070)]
    alt, mandatory = ablations.carriers(rows)
    assert alt.startswith("**Altruistic MOBIL**: no component of NEO moves it")
    # |0.300 - 0.062| is the largest move: the mandatory term carries the finding
    assert mandatory.startswith("**mandatory** is carried by the mandatory term: without it "
                                "the key number is CAV failures 0.300 vs 0.060 instead of "
                                "CAV failures 0.062 vs 0.060; the verdict stays mixed")
    assert "no downstream term: CAV failures 0.020 vs 0.060" in mandatory


def test_a_folder_holds_one_presets_studies(tmp_path, capsys):
    variations.write_study_file(tmp_path, "reproduce", "paper", 3)
    assert main(["sensitivity", "--preset", "realistic", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"out: {tmp_path} holds the reproduce runs of the preset paper" in err
    assert not (tmp_path / "results.duckdb").exists()


def test_an_incomplete_row_is_shown_as_such_and_not_compared():
    ref = _row("default", _table(21.0, 19.0, 20.2, 20.2))
    partial = dataclasses.replace(_row("b", _table(20.1, 19.0, 20.6, 20.6)), wanted=40)
    lines = variations.matrix([ref, partial]).splitlines()
    assert lines[3].endswith("| not run yet | not run yet | not run yet | 32/40 |")
    assert variations.explain("NEO (λp = 1)", [ref, partial]) is None
    assert variations.robust([ref, partial]) == ["Altruistic MOBIL", "NEO (λp = 0)"]


def test_reproduction_page_puts_the_presets_side_by_side(tmp_path, capsys):
    folders = []
    for preset in ("paper", "realistic"):
        out = tmp_path / preset
        assert main(["reproduce", "--preset", preset, "--runs", "2", "--horizon", "10",
                     "--experiments", "mandatory", "--out", str(out), "--jobs", "1"]) == 0
        folders.append(str(out))
    capsys.readouterr()
    docs = tmp_path / "docs"
    assert main(["report", *folders, "--out", str(docs)]) == 0
    assert "reproduction.md" in capsys.readouterr().out
    page = (docs / "reproduction.md").read_text()
    assert "| paper's finding | `paper` (2 runs per point) | `realistic` (2 runs per point) |" \
        in page
    row = next(ln for ln in page.splitlines() if ln.startswith("| Mandatory NEO"))
    assert row.count(" | ") == 3  # claim, two presets, the explanation
    assert (docs / "figures" / "realistic" / "report.md").exists()
    assert "[`paper`](figures/paper/report.md)" in page
    assert "![fig3_mandatory](figures/realistic/fig3_mandatory.png)" in page


def test_small_failure_rates_keep_their_digits_in_the_findings():
    from neolane.paper.report import _p

    assert [_p(r) for r in (0.0, 0.00012, 0.00049, 0.0005, 0.062, 0.764)] == [
        "0.000", "1.2e-04", "4.9e-04", "0.001", "0.062", "0.764"]
