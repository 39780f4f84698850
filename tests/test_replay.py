"""Exact replay (issue 14, item 3): ``neolane replay STORE KEY`` rebuilds a stored run from
its setting columns, simulates it again, finds every metric equal to the stored one bit
for bit, and writes its outputs; a stored metric changed by one ulp is detected."""

import csv

import duckdb
import numpy as np
import pytest
from test_viewer import decode, page_data
from hypothesis import given
from hypothesis import strategies as st

from neolane.cli import main
from neolane.runs.executor import execute
from neolane.runs.grid import expand
from neolane.runs.replay import find, same_bits, spec_of_row
from neolane.runs.store import Store
from neolane.metrics import metric_names

BASE = {"scenario": "mandatory", "horizon": 60.0, "penetration": 0.5}
"""A road with the off-ramp, routed vehicles and CAVs: every metric group is exercised."""


@pytest.fixture
def store(tmp_path):
    runs = expand(BASE, {"inflow": [1000.0, 1400.0]}, seeds=[4, 5])
    path = tmp_path / "s.duckdb"
    with Store(path) as s:
        execute(runs, s, progress=False)
    return path


def _rows(store):
    t = Store(store, create=False).table()
    return [dict(zip(t, vals)) for vals in zip(*t.values())]


def test_stored_rows_rebuild_the_simulated_specs(store):
    runs = {r.key: r for r in expand(BASE, {"inflow": [1000.0, 1400.0]}, seeds=[4, 5])}
    for row in _rows(store):
        assert spec_of_row(row) == runs[row["key"]].spec


def test_replay_is_bitwise_equal_and_writes_the_runs_outputs(store, tmp_path, capsys):
    row = _rows(store)[1]
    out = tmp_path / "replay"
    assert main(["replay", str(store), row["key"][:8], "--out", str(out)]) == 0
    assert f"all {len(metric_names())} metrics equal the stored ones bit for bit" \
        in capsys.readouterr().out
    with (out / "trajectories.csv").open(newline="") as f:
        fcd = list(csv.DictReader(f))
    # the trajectories are of this run: every entered vehicle is in them, each once
    counted = {r["id"] for r in fcd if r["class"] != "incident"}
    assert len(counted) == row["entered_all"] > 20
    assert max(float(r["time"]) for r in fcd) == pytest.approx(row["duration"])
    assert (out / "time_space.png").read_bytes()[:4] == b"\x89PNG"
    # the viewer page shows the same rows: as many, and the same vehicles
    page = decode(page_data(out / "run.html")["fcd"])
    assert len(page["id"]) == len(fcd)
    assert set(page["id"].tolist()) == {int(r["id"]) for r in fcd}
    # the written configuration names the same run again
    assert main(["replay", str(store), "--config", str(out / "run.config.toml"),
                 "--out", str(tmp_path / "again")]) == 0
    assert row["key"] in capsys.readouterr().out


def test_another_seed_of_the_same_point(store, capsys):
    rows = {(r["inflow"], r["seed"]): r for r in _rows(store)}
    run = find(Store(store, create=False), key=rows[1400.0, 4]["key"], seed=5)
    assert run.key == rows[1400.0, 5]["key"]


def test_a_metric_changed_by_one_ulp_is_detected(store, tmp_path, capsys):
    row = _rows(store)[0]
    con = duckdb.connect(str(store))
    con.execute("UPDATE runs SET avg_speed_cav = nextafter(avg_speed_cav, 1e9) WHERE key = ?",
                [row["key"]])
    con.close()
    out = tmp_path / "replay"
    assert main(["replay", str(store), row["key"], "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"1 of {len(metric_names())} metrics" in err and "avg_speed_cav: stored" in err
    stored, replayed = float(np.nextafter(row["avg_speed_cav"], 1e9)), row["avg_speed_cav"]
    assert f"stored {stored!r}" in err and f"replayed {replayed!r}" in err
    assert not out.exists()  # nothing written for a run that does not replay


def test_an_edited_setting_is_refused(store, capsys):
    row = _rows(store)[0]
    con = duckdb.connect(str(store))
    con.execute("UPDATE runs SET inflow = inflow + 1 WHERE key = ?", [row["key"]])
    con.close()
    assert main(["replay", str(store), row["key"]]) == 2
    assert "do not hash to its key" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["abc"], "key: give at least 6 characters"),
    (["ffffffffff"], "key: no run of"),
    ([], "replay: name the run by KEY or by --config"),
    (["{key}", "--seed", "99"], "seed: "),
    (["{key}", "--record-every", "0.15"], "record_every: must be a positive whole number"),
])
def test_bad_names_are_one_line_with_exit_code_2(store, capsys, argv, message):
    key = _rows(store)[0]["key"]
    assert main(["replay", str(store), *[a.format(key=key) for a in argv]]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_same_bits_tells_signed_zeros_apart_and_null_is_nan():
    assert same_bits(None, float("nan")) and not same_bits(None, 0.0)
    assert not same_bits(0.0, -0.0) and same_bits(1.5, np.float64(1.5))
    assert not same_bits(1.0, np.nextafter(1.0, 2.0))


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_same_bits_is_equality_of_the_stored_double(x):
    stored = None if x != x else x  # the store keeps NaN as NULL
    assert same_bits(stored, x)
    if x == x and abs(x) != float("inf"):
        assert not same_bits(stored, float(np.nextafter(x, np.inf)))
