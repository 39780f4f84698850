"""The robustness study (issue 25): its shipped rows, the worst degradation each finding
survives on hand-made rows, the figure's content, and the command end to end on a tiny
design."""

from __future__ import annotations

import dataclasses

import pytest

from neolane.cli import main
from neolane.paper import experiments as paper
from neolane.paper import pages, robustness, studies
from neolane.paper.experiments import Design, Results
from neolane.paper.report import Finding
from neolane.paper.variations import DEFAULT, Row, Variation
from neolane.runs.grid import make_run

TINY = Design(inflows=(800.0,), penetrations=(0.2,), noise=((0.0, 0.0), (250.0, 5.0)),
              horizon=10.0)
"""A study design small enough for a test (one inflow, one rate, 10 s runs)."""


# --- the shipped rows ---------------------------------------------------------------------

def test_the_rows_are_the_issues_degradations_for_both_presets():
    rows, n_runs = robustness.variations()
    assert rows[0] == DEFAULT and n_runs == 30
    varied = {}
    for v in rows[1:]:
        (key, value), = v.settings.items()
        varied.setdefault(key, []).append(value)
        assert v.neo_only == key.startswith("detection.")  # only NEO reads the broadcast
    assert varied == {"detection.latency": [0.0, 1.0, 2.0, 5.0, 10.0],
                      "detection.loss": [0.0, 0.3, 0.6, 0.9],
                      "detection.range": ["none", 1000.0, 300.0, 100.0],
                      "detection.profile": ["sidelink", "cellular"],
                      "incident.end": [600.0]}
    assert sorted(p.name for p in robustness.SWEEPS.glob("*.toml")) == \
        sorted(p.name for p in robustness.sweep_files())
    point = paper.points("mandatory", TINY)[0]
    for preset in ("paper", "realistic"):
        for v in rows:
            make_run({**point, "preset": preset, **v.settings}, 0)
    # the least degraded value of each axis is the preset's own: its runs are shared
    for v in rows[1:]:
        (key, value), = v.settings.items()
        if value in (0.0, "none"):
            assert {r.key for r in studies.study_runs([v], "paper", 1, TINY)} == \
                {r.key for r in studies.study_runs([DEFAULT], "paper", 1, TINY)}


# --- the worst degradation each finding survives -------------------------------------------

def _row(key, value, verdicts: dict, complete=True):
    found = [Finding(name, "claim", v, "numbers", "key", 0.0) for name, v in verdicts.items()]
    v = Variation(key.split(".")[-1], {key: value}, neo_only=True) if key else DEFAULT
    return Row(v, None, found, 1, 1 if complete else 2, False)


def _axis(key, values, verdicts, complete=None, name="mandatory"):
    """Rows of one axis, in any order: ``verdicts`` of the finding ``name`` per value."""
    complete = complete or [True] * len(values)
    return [_row(key, x, {name: v}, c) for x, v, c in zip(values, verdicts, complete)]


def test_worst_holding_is_the_last_value_of_an_unbroken_run_of_holds():
    ref = _row(None, None, {"mandatory": "holds"})
    lat = _axis("detection.latency", [5.0, 0.0, 2.0, 1.0, 10.0],
                ["holds", "holds", "holds", "holds", "mixed"])
    rng = _axis("detection.range", [300.0, "none", 100.0, 1000.0],
                ["holds", "holds", "holds", "mixed"])  # 1000 m breaks the run
    loss = _axis("detection.loss", [0.0, 0.3, 0.6, 0.9], ["mixed", "holds", "holds", "holds"])
    rows = [ref, *lat, *rng, *loss]
    w = robustness.worst_holding(rows, "detection.latency")["mandatory"]
    assert (w.n, w.of, w.value, w.first) == (4, 5, 5.0, "holds")
    w = robustness.worst_holding(rows, "detection.range")["mandatory"]
    assert (w.n, w.value) == (1, "none")  # the whole road only
    w = robustness.worst_holding(rows, "detection.loss")["mandatory"]
    assert (w.n, w.value, w.first) == (0, None, "mixed")  # not even at loss 0
    assert robustness.worst_text("detection.latency",
                                 robustness.worst_holding(rows, "detection.latency")
                                 ["mandatory"], 0.0) == "up to 5 s"
    assert robustness.worst_text("detection.range", robustness.worst_holding(
        rows, "detection.range")["mandatory"], "none") == "only the whole road"
    assert robustness.worst_text("detection.loss", robustness.worst_holding(
        rows, "detection.loss")["mandatory"], 0.0) == "none (0: mixed)"


def test_every_value_holding_and_rows_not_run_yet():
    rows = [_row(None, None, {"detection": "holds"}),
            *_axis("detection.loss", [0.0, 0.3], ["holds", "holds"], name="detection")]
    w = robustness.worst_holding(rows, "detection.loss")["detection"]
    assert robustness.worst_text("detection.loss", w, 0.0) == \
        "every tested value (up to 0.3)"
    partial = _axis("detection.loss", [0.0, 0.3, 0.6], ["holds", "holds", "holds"],
                    complete=[True, False, True], name="detection")
    w = robustness.worst_holding([rows[0], *partial], "detection.loss")["detection"]
    assert (w.n, w.read, w.of) == (1, 1, 3)  # the reading stops at the incomplete row
    assert robustness.worst_text("detection.loss", w, 0.0) == "only 0; 2 more not run yet"
    none_run = _axis("detection.loss", [0.0], ["holds"], complete=[False], name="detection")
    w = robustness.worst_holding([rows[0], *none_run], "detection.loss")["detection"]
    assert robustness.worst_text("detection.loss", w, 0.0) == "not run yet"


def test_the_worst_table_has_a_column_per_axis_profile_and_the_clearing_incident():
    rows = [_row(None, None, {"mandatory": "holds", "detection": "mixed"}),
            _row("detection.latency", 0.0, {"mandatory": "holds", "detection": "mixed"}),
            _row("detection.latency", 1.0, {"mandatory": "mixed", "detection": "mixed"}),
            _row("detection.profile", "sidelink", {"mandatory": "holds", "detection": "holds"}),
            _row("detection.profile", "cellular", {"mandatory": "mixed", "detection": "mixed"}),
            dataclasses.replace(_row("incident.end", 600.0, {"mandatory": "holds",
                                                             "detection": "mixed"}),
                                variation=Variation("incident clears", {"incident.end": 600.0}))]
    lines = robustness.worst_table(rows).splitlines()
    assert lines[0] == ("| finding | preset as shipped | V2X latency | loss probability | "
                        "V2X range upstream of the jam tail | profile | incident clears |")
    assert lines[2] == ("| mandatory | holds | only 0 s | n/a | n/a | sidelink: holds; "
                        "cellular: mixed | incident.end = 600: holds |")
    assert lines[3].startswith("| detection | mixed | none (0 s: mixed) |")


# --- the figure --------------------------------------------------------------------------

def _runs(gain: float, fail: float, seeds=range(4)) -> list[dict]:
    """Stored runs of one row: per seed a human baseline at 20 m/s and NEO (λp = 1) at
    20 (1 + gain / 100) m/s in the discretionary task (both incidents), and in the
    mandatory task the CAVs' failures with NEO (λp = 0) at the rate ``fail`` (against 0.2
    human-driven); a per-seed wobble (a factor on both runs of a pair, so the gains are
    exact) keeps the intervals finite."""
    out = []
    for seed in seeds:
        w = 0.01 * (seed % 2 * 2 - 1)
        base = dict(sigma_x=0.0, sigma_v=0.0, inflow=800.0, penetration=0.2, seed=seed)
        for inc in ("stopped", "slow"):
            for model, lp, v in (("human", 0.0, 20.0), ("neo", 1.0, 20.0 * (1 + gain / 100))):
                out.append({**base, "model": model, "lambda_p": lp, "scenario": "discretionary",
                            "incident": inc, "avg_speed_all": v * (1 + w),
                            "avg_speed_cav": v * (1 + w), "failures_cav": 0.0,
                            "exited_ramp_cav": 0.0})
        for model, lp, f in (("human", 0.0, 0.2), ("neo", 0.0, fail)):
            out.append({**base, "model": model, "lambda_p": lp, "scenario": "mandatory",
                        "incident": "slow", "avg_speed_all": 20.0, "avg_speed_cav": 20.0,
                        "failures_cav": 100 * f + 10 * w, "exited_ramp_cav": 100 * (1 - f)})
    return out


def _results_row(key, value, gain, fail):
    runs = _runs(gain, fail)
    table = {k: [r[k] for r in runs] for k in runs[0]}
    table["key"] = [f"{key}{value}{i}" for i in range(len(runs))]
    v = Variation(key, {key: value}, neo_only=True) if key else DEFAULT
    return Row(v, Results(table), [], len(runs), len(runs), False)


def _figure_rows(shift: float) -> list[Row]:
    rows = [_results_row(None, None, 5.0 + shift, 0.05)]
    rows += [_results_row("detection.latency", x, 5.0 + shift - x, 0.05 + 0.01 * x)
             for x in (0.0, 1.0, 2.0)]
    rows += [_results_row("detection.loss", x, 5.0 + shift - 3 * x, 0.05) for x in (0.0, 0.5)]
    rows += [_results_row("detection.range", x, 5.0 + shift, 0.05)
             for x in (100.0, "none", 300.0)]
    return rows


def test_the_figure_draws_one_line_per_preset_against_each_axis():
    fig = robustness.draw({"paper": _figure_rows(0.0), "realistic": _figure_rows(-2.0)})
    axes = fig.axes
    assert len(axes) == len(robustness.QUANTITIES) * len(robustness.AXES) == 9
    for i, (title, label, _) in enumerate(robustness.QUANTITIES):
        row = axes[3 * i: 3 * i + 3]
        assert [ax.get_xlabel() for ax in row] == [
            "V2X latency [s]", "loss probability [-]",
            "V2X range upstream of the jam tail [m] (least degraded left)"]
        assert all(ax.get_ylabel() == label and ax.get_title() == title for ax in row)
        for ax in row:
            assert len(ax.containers) == 2  # one error-bar line per preset
            assert [t.get_text() for t in ax.get_legend().get_texts()] == [
                "paper (4 seeds)", "realistic (4 seeds)"]
    # the lines' points: latency 0, 1, 2 s; the range least degraded first, as categories
    total_vs_latency = axes[0].containers[0].lines[0]
    assert list(total_vs_latency.get_xdata()) == [0.0, 1.0, 2.0]
    assert [round(y, 6) for y in total_vs_latency.get_ydata()] == [5.0, 4.0, 3.0]
    realistic = axes[0].containers[1].lines[0]
    assert [round(y, 6) for y in realistic.get_ydata()] == [3.0, 2.0, 1.0]
    assert [t.get_text() for t in axes[2].get_xticklabels()] == ["the whole road", "300", "100"]
    failures = axes[6].containers[0].lines[0]
    assert [round(y, 6) for y in failures.get_ydata()] == [0.05, 0.06, 0.07]
    assert fig.get_suptitle().startswith("Robustness to the V2X reception")
    import matplotlib.pyplot as plt

    plt.close(fig)


# --- the command, end to end on a tiny design ----------------------------------------------

@pytest.fixture
def tiny_study(monkeypatch):
    for module in (studies, pages):
        monkeypatch.setattr(module, "STUDY_DESIGN", TINY)
    monkeypatch.setattr(robustness, "DEGRADATIONS", {"latency": "latency",
                                                     "incident clears": "incident-clears"})


def test_robustness_command_writes_its_page_and_figure(tiny_study, tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["robustness", "--runs", "2", "--out", str(out), "--jobs", "1"]) == 0
    assert "robustness.md" in capsys.readouterr().out
    page = (out / "robustness.md").read_text()
    assert page.startswith("# Robustness of the findings to the V2X reception")
    assert "detection.latency = 0 (the preset's value)" in page
    assert "| finding | preset as shipped | V2X latency |" in page
    assert "![Robustness to the V2X reception](figures/robustness.png)" in page
    assert (out / "figures" / "robustness.png").stat().st_size > 10_000
    assert "Runs: `neolane robustness --preset paper --runs 2 --out" in page
    assert main(["report", str(out), "--out", str(tmp_path / "docs")]) == 0
    assert (tmp_path / "docs" / "robustness.md").exists()
    assert main(["robustness", "--preset", "realistic", "--out", str(out)]) == 2  # one preset
