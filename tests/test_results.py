"""Working with results (issue 14, item 2): ``neolane results summary | query | plot``
read a store without changing it, report what is in it (points, runs, missing seeds),
compute what SQL computes, plot mean and 95% t-interval per group, and refuse bad input
with one line and exit code 2."""

import csv
import hashlib
import math

import numpy as np
import pytest

from neolane.cli import main
from neolane.runs.executor import execute
from neolane.runs.grid import expand
from neolane.runs.results import format_rows, group_stats, plot, summary
from neolane.runs.store import Store
from scipy.stats import t as student_t

BASE = {"scenario": "discretionary", "incident": "stopped", "horizon": 30.0}
DROPPED = ("human", 800.0, 2)
"""The run left out of the grid: (model, inflow, seed)."""


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """2 models x 2 inflows x seeds 0..2, without one run (DROPPED)."""
    runs = expand(BASE, {"inflow": [800.0, 1200.0], "model": ["neo", "human"]}, seeds=[0, 1, 2])
    runs = [r for r in runs
            if (r.labels["model"], r.spec.demand.inflow, r.seed) != DROPPED]
    path = tmp_path_factory.mktemp("results") / "s.duckdb"
    with Store(path) as s:
        assert execute(runs, s, progress=False) == 11
    return path


@pytest.fixture(scope="module")
def table(store):
    return Store(store, create=False).table()


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_summary_counts_points_runs_and_the_missing_seed(store):
    text = summary(Store(store, create=False))
    assert "11 runs in 4 points, seeds 0..2" in text
    assert "group scenario=discretionary, incident=stopped, preset=paper: 4 points, 11 runs" \
        in text
    rows = {tuple(ln.split()[:2]): ln.split()[2:] for ln in text.splitlines()
            if ln.startswith("  ") and ln.split()[0] in ("neo", "human")}
    assert rows == {("human", "800"): ["2", "0..1", "1"], ("human", "1200"): ["3", "0..2", "-"],
                    ("neo", "800"): ["3", "0..2", "-"], ("neo", "1200"): ["3", "0..2", "-"]}
    assert "missing: 1 runs" in text
    # the settings the model sets are named once, not as columns of every point
    assert "set by the model: lambda_d" in text


def test_query_prints_what_the_rows_give(store, table, capsys):
    sql = ("SELECT model, inflow, avg(avg_speed_all) AS v, count(*) AS n FROM runs "
           "GROUP BY ALL ORDER BY ALL;")
    assert main(["results", "query", str(store), sql]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["model", "inflow", "v", "n"] and lines[-1] == "(4 rows)"
    for line in lines[2:-1]:
        model, inflow, v, n = line.split()
        mine = [s for m, i, s in zip(table["model"], table["inflow"], table["avg_speed_all"])
                if m == model and i == float(inflow)]
        assert int(n) == len(mine) and float(v) == pytest.approx(np.mean(mine), rel=1e-5)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_query_out_writes_the_query_rows(store, tmp_path, suffix, capsys):
    sql = "SELECT key, seed, avg_speed_all FROM runs WHERE model = 'neo' ORDER BY key"
    out = tmp_path / f"q{suffix}"
    assert main(["results", "query", str(store), sql, "--out", str(out)]) == 0
    names, rows = Store(store, create=False).query(sql)
    if suffix == ".csv":
        with out.open(newline="") as f:
            got = [(r["key"], int(r["seed"]), float(r["avg_speed_all"])) for r in csv.DictReader(f)]
    else:
        import pyarrow.parquet as pq

        got = [tuple(r.values()) for r in pq.read_table(out).to_pylist()]
    assert got == rows and len(rows) == 6


def test_group_stats_are_the_mean_and_t_interval_of_the_runs(store, table):
    stats = group_stats(Store(store, create=False), "inflow", "avg_speed_all", "model")
    assert set(stats) == {"neo", "human"} and set(stats["neo"]) == {800.0, 1200.0}
    for model, by_x in stats.items():
        for inflow, (mean, low, high, n) in by_x.items():
            ys = np.array([s for m, i, s in zip(table["model"], table["inflow"],
                                                table["avg_speed_all"])
                           if m == model and i == inflow])
            assert n == len(ys) == (2 if (model, inflow) == DROPPED[:2] else 3)
            half = student_t.ppf(0.975, n - 1) * ys.std(ddof=1) / math.sqrt(n)
            assert mean == pytest.approx(ys.mean()) and high - mean == pytest.approx(half)
            assert mean - low == pytest.approx(half)


def test_plot_writes_a_figure_and_names_runs_per_point(store, tmp_path):
    path, caption = plot(Store(store, create=False), "inflow", "avg_speed_all", "model",
                         tmp_path / "p.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert caption == "mean and 95% t-interval over n = 2-3 runs per point"
    # one model only: every point has 3 runs; pooling across models is named
    _, caption = plot(Store(store, create=False), "inflow", "avg_speed_all", None,
                      tmp_path / "q.svg", where="model = 'neo'")
    assert caption == "mean and 95% t-interval over n = 3 runs per point"
    _, caption = plot(Store(store, create=False), "inflow", "avg_speed_all", None,
                      tmp_path / "r.png")
    assert "pooling runs that differ in" in caption and "lambda_d" in caption


def test_reading_leaves_the_store_byte_identical(store, tmp_path, capsys):
    before = _digest(store)
    assert main(["results", "summary", str(store)]) == 0
    assert main(["results", "query", str(store), "SELECT count(*) FROM runs"]) == 0
    assert main(["results", "plot", str(store), "--x", "model", "--y", "outflow_all",
                 "--out", str(tmp_path / "m.png")]) == 0
    for sql in ("DELETE FROM runs", "DROP TABLE runs", "CREATE TABLE x AS SELECT 1",
                "SELECT 1; DELETE FROM runs", f"ATTACH '{tmp_path / 'o.duckdb'}' AS o",
                f"COPY runs TO '{tmp_path / 'o.csv'}'", "UPDATE runs SET seed = 0"):
        assert main(["results", "query", str(store), sql]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("neolane: error: query: must be one SELECT") and "\n" not in err
    assert _digest(store) == before and not (tmp_path / "o.duckdb").exists()
    assert Store(store, create=False).count() == 11


@pytest.mark.parametrize("argv, message", [
    (["plot", "{s}", "--x", "inflow", "--y", "avg_speed_all", "--by", "colour"],
     "by: unknown column 'colour'"),
    (["plot", "{s}", "--x", "inflw", "--y", "avg_speed_all"],
     "x: unknown column 'inflw'; did you mean inflow"),
    (["plot", "{s}", "--x", "inflow", "--y", "model"], "y: column 'model' is not numeric"),
    (["plot", "{s}", "--x", "inflow", "--y", "avg_speed_all", "--where", "nope > 1"],
     "query: Binder Error"),
    (["plot", "{s}", "--x", "inflow", "--y", "avg_speed_all", "--where", "inflow > 1e6"],
     "plot: no runs where inflow > 1e6"),
    (["plot", "{s}", "--x", "inflow", "--y", "avg_speed_all", "--out", "p.txt"],
     "out: file must end in .png, .svg, .pdf"),
    (["query", "{s}", "SELECT nope FROM runs"], "query: Binder Error"),
    (["query", "{s}", "SELEC 1"], "query: Parser Error"),
    (["query", "{s}", "SELECT 1", "--out", "q.txt"], "export: file must end in .csv or .parquet"),
    (["summary", "{missing}"], "store: file not found"),
    (["summary", "{csv}"], "not a neolane store"),
])
def test_bad_input_is_one_line_with_exit_code_2(store, tmp_path, capsys, argv, message):
    foreign = tmp_path / "f.csv"
    foreign.write_text("key,seed\nabc,1\n")
    names = {"s": store, "missing": tmp_path / "none.duckdb", "csv": foreign}
    assert main(["results", *[a.format(**names) for a in argv]]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert foreign.read_text() == "key,seed\nabc,1\n"


def test_format_rows_aligns_columns():
    text = format_rows(["a", "long name"], [(1.0, None), ("xyz", 0.123456789)])
    assert text.splitlines() == ["a    long name", "---  ---------", "1    NULL",
                                 "xyz  0.123457"]


def test_an_empty_store_is_summarised_and_not_plotted(tmp_path, capsys):
    path = tmp_path / "e.duckdb"
    Store(path)  # created empty
    assert summary(Store(path, create=False)).splitlines()[1] == "0 runs in 0 points"
    assert main(["results", "plot", str(path), "--x", "inflow", "--y", "avg_speed_all"]) == 2
    assert "plot: no runs in the store" in capsys.readouterr().err
