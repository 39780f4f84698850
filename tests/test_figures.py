"""The reproduction figures plot the numbers the report judges: line data against the
Results' intervals on a synthetic store (no simulation), titles state the runs per point."""

import numpy as np
import pytest

from neolane.paper import figures
from neolane.paper import experiments as paper

SEEDS = 3


@pytest.fixture(scope="module")
def res():
    rng = np.random.default_rng(7)
    rows = []
    for e in paper.EXPERIMENTS:
        for pt in paper.points(e):
            for seed in range(SEEDS):
                row = {"incident": "slow", **pt, "seed": seed}
                for g in ("all", "human", "cav"):
                    row[f"avg_speed_{g}"] = float(rng.uniform(15, 25))
                    row[f"failures_{g}"] = float(rng.integers(0, 4))
                    row[f"exited_ramp_{g}"] = float(rng.integers(0, 10))
                rows.append(row)
    keys = sorted({k for r in rows for k in r})
    return paper.Results({k: [r.get(k) for r in rows] for k in keys})


@pytest.fixture()
def drawn(monkeypatch):
    """The figures the functions draw, kept open instead of saved."""
    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, out, name: figs.append(fig) or [])
    yield figs
    figures._plt().close("all")


def _line(ax, label):
    """The data line of the error-bar series ``label``."""
    lines = [c.lines[0] for c in ax.containers if c.get_label() == label]
    assert len(lines) == 1, label
    return lines[0]


def _means(stats):
    return [s["mean"] for s in stats]


def test_fig3_compares_with_the_same_vehicles_human_driven(res, drawn, tmp_path):
    _, table = figures.mandatory(res, tmp_path)
    axes = drawn[0].axes
    m = dict(scenario="mandatory", incident="slow")
    for j, g in enumerate(("all", "human", "cav")):
        speed, fail = axes[j], axes[3 + j]
        for label, model in (("NEO", paper.MANDATORY_NEO),
                             ("same vehicles, human-driven", paper.BASELINE)):
            expect = [res.failure_rate(model, g, penetration=p, **m) for p in paper.PENETRATIONS]
            assert list(_line(fail, label).get_ydata()) == pytest.approx(_means(expect))
            expect = [res.level(model, f"avg_speed_{g}", penetration=p, **m)
                      for p in paper.PENETRATIONS]
            assert list(_line(speed, label).get_ydata()) == pytest.approx(_means(expect))
        low, high = speed.get_ylim()
        assert low >= 0.0 and high - low >= figures.SPEED_SPAN and fail.get_ylim()[0] == 0.0
    assert f"{SEEDS} runs per point" in drawn[0]._suptitle.get_text()
    assert table[0][-1] == "runs" and {r[-1] for r in table[1:]} == {str(SEEDS)}


def test_fig4_draws_one_line_per_sigma_v_over_sigma_x(res, drawn, tmp_path):
    figures.detection(res, tmp_path)
    ax = drawn[0].axes[0]  # discretionary gain, all vehicles
    neo = paper.CAV_MODELS["NEO (λp = 1)"]
    for sv in paper.SIGMA_V:
        line = _line(ax, f"σv = {sv:g} m/s")
        expect = [res.gains(neo, "avg_speed_all", scenario="discretionary", penetration=0.2,
                            sigma_x=sx, sigma_v=sv) for sx in paper.SIGMA_X]
        assert list(line.get_ydata()) == pytest.approx(_means(expect))
        assert np.ptp(np.diff(line.get_xdata())) == pytest.approx(0.0)  # sigma_x in order
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == [f"{sx:g}" for sx in paper.SIGMA_X]
    low, high = drawn[0].axes[3].get_ylim()  # mandatory speed: 0.1 m/s does not fill it
    assert high - low >= figures.SPEED_SPAN


def test_fig2_has_one_row_per_incident(res, drawn, tmp_path):
    _, table = figures.penetration(res, tmp_path)
    axes = drawn[0].axes
    for i, inc in enumerate(paper.INCIDENTS):
        ax = axes[2 * i]
        assert ax.get_title().startswith(inc)
        model = paper.CAV_MODELS["NEO (λp = 1)"]
        expect = [res.gains(model, "avg_speed_all", scenario="discretionary", incident=inc,
                            penetration=p) for p in paper.PENETRATIONS]
        assert list(_line(ax, "NEO (λp = 1)").get_ydata()) == pytest.approx(_means(expect))
    assert {r[0] for r in table[1:]} == set(paper.INCIDENTS)


def test_every_figure_uses_the_okabe_ito_palette_and_states_runs(res, drawn, tmp_path):
    from matplotlib.colors import to_hex

    for make in figures.FIGURES.values():
        make(res, tmp_path)
    assert len(drawn) == len(figures.FIGURES)
    for fig in drawn:
        assert "runs per point" in fig._suptitle.get_text()
        colours = {to_hex(c.lines[0].get_color()) for ax in fig.axes for c in ax.containers}
        assert colours <= {c.lower() for c in figures.OKABE_ITO}, colours
