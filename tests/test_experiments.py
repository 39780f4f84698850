"""Sweeps: grid expansion, the resumable store (kill -9, Ctrl-C), Ray = local, reproduce."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from neolane.cli import main
from neolane.paper import experiments as paper
from neolane.runs.executor import execute
from neolane.runs.grid import expand, load_sweep, make_run, unique
from neolane.runs.store import Store
from neolane.settings import ParamError

BASE = {"scenario": "discretionary", "incident": "slow", "horizon": 60.0}


def test_grid_is_the_factorial_product_times_seeds():
    runs = expand(BASE, {"inflow": [800.0, 1200.0], "penetration": [0.1, 0.2, 0.4],
                         "model": ["neo", "human"]}, seeds=[0, 1])
    assert len(runs) == 2 * 3 * 2 * 2
    assert len({r.key for r in runs}) == len(runs)
    assert {r.spec.demand.inflow for r in runs} == {800.0, 1200.0}
    assert {(r.labels["model"], r.spec.cav.lambda_d) for r in runs} == {("neo", 100.0),
                                                                           ("human", 0.0)}


def test_run_key_is_the_resolved_spec_and_seed():
    a = make_run({**BASE, "inflow": 800.0}, 3)
    assert a.key == make_run({**BASE, "inflow": 800}, 3).key  # same spec, int or float
    assert a.key != make_run({**BASE, "inflow": 800.0}, 4).key
    assert len(unique([a, make_run({**BASE, "inflow": 800.0}, 3)])) == 1


def test_bad_grid_fields():
    with pytest.raises(ParamError, match="inflw: unknown field"):
        make_run({**BASE, "inflw": 3}, 0)
    with pytest.raises(ParamError, match="grid.inflow: must be a non-empty list"):
        expand(BASE, {"inflow": 800}, [0])


def test_paper_grids_have_the_papers_sizes():
    assert len(paper.points("params")) == 2 * 4 * 4
    assert len(paper.points("penetration")) == 2 * 4 * 7 * 4
    assert len(paper.points("mandatory")) == 4 * 7 * 2 + 4  # + the no-incident reference
    assert len(paper.points("detection")) == 9 * 4 * 3 + 4 * 3
    runs = paper.runs(n_runs=1)
    # params is a subset of penetration (p = 0.2), detection's noise-free points too
    assert len(runs) == 2 * 4 * 7 * 4 + 4 * 7 * 2 + 4 + 8 * 4 * 3


def test_store_ignores_duplicates_and_exports(tmp_path):
    runs = expand(BASE, {"inflow": [800.0, 1000.0]}, seeds=[0, 1])
    with Store(tmp_path / "s.duckdb") as store:
        assert execute(runs, store, progress=False) == 4
        assert execute(runs, store, progress=False) == 0  # all finished: skipped
        assert store.count() == 4
        out = store.export(tmp_path / "s.csv")
    lines = out.read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("key,seed,scenario,incident,model,preset,road_length")
    with out.open(newline="") as f:
        exported = [r["key"] for r in csv.DictReader(f)]
    assert sorted(exported) == sorted(r.key for r in runs)


def _sweep_file(tmp_path, n_inflows=12, runs=12):
    cfg = tmp_path / "big.toml"
    inflows = ", ".join(str(800 + 50 * i) for i in range(n_inflows))
    cfg.write_text(f'name = "big"\nruns = {runs}\n[base]\nscenario = "discretionary"\n'
                   f'incident = "stopped"\nhorizon = 600.0\n[grid]\ninflow = [{inflows}]\n')
    return cfg


def _start(cfg, out):
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    # SIGINT at its default in the child: a test run started in the background (nohup, &)
    # inherits SIGINT ignored, and Python then never raises KeyboardInterrupt
    return subprocess.Popen([sys.executable, "-m", "neolane.cli", "sweep", str(cfg), "--out",
                             str(out), "--jobs", "1"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for_first_commit(out: Path, proc, timeout=60.0):
    """Wait until the write-ahead log grows past the table creation: a batch committed."""
    wal = out / "big.duckdb.wal"
    t0 = time.time()
    first = None
    while time.time() - t0 < timeout and proc.poll() is None:
        size = wal.stat().st_size if wal.exists() else 0
        if size > 0 and first is None:
            first = size
        elif first is not None and size > first:
            time.sleep(0.2)
            return
        time.sleep(0.02)
    raise AssertionError("the sweep committed nothing in time")


def _interrupted_sweep(tmp_path, sig):
    """Start the big sweep, wait for its first committed batch, send ``sig``."""
    cfg = _sweep_file(tmp_path)
    out = tmp_path / "out"
    proc = _start(cfg, out)
    _wait_for_first_commit(out, proc)
    proc.send_signal(sig)
    return cfg, out, proc


def test_kill_9_loses_only_runs_in_flight_and_rerun_completes(tmp_path):
    cfg, out, proc = _interrupted_sweep(tmp_path, signal.SIGKILL)
    proc.wait()
    _, runs = load_sweep(str(cfg))
    expected = {r.key for r in runs}
    with Store(out / "big.duckdb") as store:
        partial = store.keys()
    assert 0 < len(partial) < len(expected)
    assert partial <= expected
    assert main(["sweep", str(cfg), "--out", str(out)]) == 0
    with Store(out / "big.duckdb") as store:
        table = store.table()
    assert len(table["key"]) == len(expected) == len(set(table["key"]))
    assert set(table["key"]) == expected
    assert all(v is not None for v in table["avg_speed_all"])


def test_ctrl_c_stops_cleanly_with_exit_130(tmp_path):
    cfg, out, proc = _interrupted_sweep(tmp_path, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "rerun the same command to continue" in err
    assert "Traceback" not in err
    _, runs = load_sweep(str(cfg))
    expected = {r.key for r in runs}
    with Store(out / "big.duckdb") as store:
        assert store.count() > 0
        stored = store.keys()
    assert stored < expected  # only finished runs of this sweep, and not all of them


def test_ray_and_local_executors_give_identical_rows(tmp_path):
    pytest.importorskip("ray")
    import ray

    runs = expand(BASE, {"inflow": [900.0, 1300.0], "penetration": [0.3],
                         "model": ["neo"]}, seeds=[5, 6])
    with Store(tmp_path / "local.duckdb") as a, Store(tmp_path / "ray.duckdb") as b:
        execute(runs, a, progress=False)
        try:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
            execute(runs, b, ray_address="local", progress=False, batch_size=2)
        finally:
            ray.shutdown()
        ta, tb = a.table(), b.table()
    assert len(ta["key"]) == len(tb["key"]) == len(runs)
    skip = {"wall_time"}
    for col in ta:
        if col not in skip:
            assert ta[col] == tb[col], col


def test_reproduce_end_to_end_reduced(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--runs", "2", "--horizon", "120", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert text.count("**holds**") + text.count("**mixed**") + text.count("**does not hold**") == 6
    for name in ("fig1_model_parameters", "fig2_penetration", "fig3_mandatory", "fig4_detection"):
        assert (out / f"{name}.png").stat().st_size > 10_000
        assert (out / f"{name}.svg").exists()
    rows = (out / "runs.csv").read_text().splitlines()
    n = len(paper.runs(n_runs=2, horizon=120.0))
    assert len(rows) - 1 == n
    # a fresh store: every run simulated now, none found stored
    assert f"{n} runs of the preset paper ({n} simulated now, 0 already stored)" in \
        capsys.readouterr().out


def test_sweep_sections_and_stored_columns_follow_the_spec(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text('name = "s"\nruns = 2\n[base]\nscenario = "discretionary"\n'
                   'incident = "slow"\nhorizon = 30.0\n[base.lc]\ncooldown = 5.0\n'
                   '[base.demand]\ninflow = 1400.0\n[grid]\npenetration = [0.0, 0.5]\n')
    _, runs = load_sweep(str(cfg))
    assert {r.spec.lc.cooldown for r in runs} == {5.0}
    with Store(tmp_path / "s.duckdb") as store:
        execute(runs, store, progress=False)
        table = store.table()
    assert set(table["inflow"]) == {1400.0}  # the simulated value, not the default setting
    assert sorted(set(table["penetration"])) == [0.0, 0.5]


def test_store_with_other_columns_is_refused(tmp_path):
    import duckdb

    con = duckdb.connect(str(tmp_path / "old.duckdb"))
    con.execute("CREATE TABLE runs (key VARCHAR PRIMARY KEY, seed BIGINT)")
    con.close()
    with pytest.raises(ParamError, match="written with other columns"):
        Store(tmp_path / "old.duckdb")


def test_gains_are_averaged_per_seed_over_pooled_strata():
    rows = []
    for seed in range(4):
        for q in (800.0, 1400.0):
            for model, lp, v in (("human", 0.0, 10.0), ("neo", 1.0, 11.0 + seed)):
                rows.append({"scenario": "discretionary", "incident": "slow", "inflow": q,
                             "penetration": 0.2, "seed": seed, "model": model, "lambda_p": lp,
                             "sigma_x": 0.0, "sigma_v": 0.0, "avg_speed_all": v})
    res = paper.Results({k: [r[k] for r in rows] for k in rows[0]})
    g = res.gains({"model": "neo", "lambda_p": 1.0}, "avg_speed_all", scenario="discretionary")
    # 4 seeds (not 8 runs): gains 10, 20, 30, 40 %
    assert g["n"] == 4 and g["mean"] == pytest.approx(25.0)
    half = 3.182446 * np.std([10, 20, 30, 40], ddof=1) / 2
    assert g["high"] - g["mean"] == pytest.approx(half)


def test_report_judges_only_the_experiments_run(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--runs", "2", "--horizon", "60", "--experiments", "params",
                 "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert text.count("| **") == 3
    assert not (out / "fig3_mandatory.png").exists()
