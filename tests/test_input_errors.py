"""Bad input gives one line naming the option, exit code 2 and no traceback."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from neolane.cli import main
from neolane.errors import ClusterError
from neolane.settings import ParamError

RUN = ["run", "discretionary", "--horizon", "5", "--seeds", "1"]
ROOT = Path(__file__).parent.parent


def _one_line_error(argv: list[str]) -> str:
    proc = subprocess.run([sys.executable, "-m", "neolane.cli", *argv], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    return lines[0]


@pytest.mark.parametrize("value", ["nan", "inf", "0"])
def test_record_every_must_be_finite_and_positive(value):
    line = _one_line_error([*RUN, "--record-every", value, "--plot", "x.png"])
    assert line.startswith("neolane: error: record_every: must be a number in (0, 1e+06]")


def test_record_every_below_dt_is_refused_not_clamped():
    line = _one_line_error([*RUN, "--record-every", "1e-9", "--plot", "x.png"])
    assert line == ("neolane: error: record_every: must be a whole number of steps "
                    "dt = 0.25 s, got 1e-09 s")


@pytest.mark.parametrize("option,name", [("--plot", "x.png"), ("--trajectories", "x.csv")])
def test_unwritable_output_names_the_option(tmp_path, option, name):
    blocker = tmp_path / "file"
    blocker.write_text("")  # a file where the output's folder should be
    line = _one_line_error([*RUN, option, str(blocker / name)])
    assert line.startswith(f"neolane: error: {option[2:]}: cannot write")


def test_set_section_must_be_a_parameter_section():
    line = _one_line_error([*RUN, "--set", "inflow.zzz=900"])
    assert line.startswith("neolane: error: set: SECTION must be one of ")
    assert "idm" in line and "'inflow'" in line


def test_jobs_out_of_range_creates_no_store(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text('name = "s"\nruns = 1\n[base]\nscenario = "discretionary"\n')
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--jobs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("neolane: error: jobs: must be in [1, ")
    assert not (tmp_path / "out").exists()


def test_unreachable_ray_cluster_is_a_cluster_error(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    from neolane.runs.executor import execute
    from neolane.runs.grid import make_run
    from neolane.runs.store import Store

    def refuse(*args, **kwargs):
        raise ConnectionError("Could not find any running Ray instance.")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", refuse)
    run = make_run({"scenario": "discretionary", "horizon": 5.0}, 0)
    with Store(tmp_path / "s.duckdb") as store:
        with pytest.raises(ClusterError, match=r"^ray: cannot connect to 'auto': Could not find"):
            execute([run], store, ray_address="auto", progress=False)
        assert store.count() == 0


# --- issue 13: the defects whose test is not a refused input (tests/test_hostile_inputs.py) --

SWEEP_HEAD = 'name = "s"\nruns = 2\n[base]\nscenario = "discretionary"\nhorizon = 5.0\n'


def test_sweep_csv_holds_only_this_sweeps_grid(tmp_path, capsys):  # 3
    from neolane.runs.store import Store

    cfg = tmp_path / "s.toml"
    out = tmp_path / "o"
    cfg.write_text(SWEEP_HEAD + "[grid]\ninflow = [800, 900]\n")
    assert main(["sweep", str(cfg), "--out", str(out)]) == 0
    cfg.write_text(SWEEP_HEAD + "[grid]\ninflow = [1000]\n")  # same name, another grid
    capsys.readouterr()
    assert main(["sweep", str(cfg), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    with (out / "s.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and {float(r["inflow"]) for r in rows} == {1000.0}
    assert "(and 4 runs of other grids)" in printed
    with Store(out / "s.duckdb") as store:
        assert store.count() == 6  # the store keeps both grids


def test_written_config_reproduces_the_run_and_the_command_line_wins(tmp_path, capsys):  # 4
    traj = tmp_path / "t.csv"
    assert main(["run", "discretionary", "--inflow", "900", "--penetration", "0.3", "--horizon",
                 "30", "--seeds", "2", "--trajectories", str(traj), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    cfg = f"{traj}.config.toml"
    assert "inflow = 900.0" in Path(cfg).read_text()
    assert main(["run", "--config", cfg, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["spec"] == first["spec"] and again["runs"] == first["runs"]
    assert main(["run", "--config", cfg, "--inflow", "1300", "--penetration", "0.1",
                 "--json"]) == 0
    other = json.loads(capsys.readouterr().out)["spec"]
    assert other["demand"]["inflow"] == 1300.0 and other["demand"]["penetration"] == 0.1
    assert {k: v for k, v in other.items() if k != "demand"} == \
        {k: v for k, v in first["spec"].items() if k != "demand"}


def test_integer_options_keep_every_digit(capsys):  # 6
    from neolane.cli import number
    from neolane.settings.run import MAX_SEED, MAX_SEEDS

    top = MAX_SEED - MAX_SEEDS
    assert number(str(top)) == top and isinstance(number(str(top)), int)
    assert float(top) != top  # read as a float it would be another seed
    assert number("1e3") == 1000.0 and number("2.5") == 2.5
    assert main(["run", "discretionary", "--seed", str(top), "--seeds", "1", "--horizon", "1",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["seeds"] == [top]


def test_run_simulates_seeds_in_bounded_batches(monkeypatch, capsys):  # 7
    import numba
    import numpy as np

    from neolane import engine, metrics, summary
    from neolane.settings import resolve

    real = engine.simulate
    sizes = []

    def spy(specs, seeds, progress=False):
        sizes.append(len(specs))
        return real(specs, seeds)

    monkeypatch.setattr(summary, "RUN_BATCH_PER_THREAD", 1)
    monkeypatch.setattr(engine, "simulate", spy)
    assert main(["run", "discretionary", "--horizon", "20", "--seeds", "7", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    threads = numba.get_num_threads()
    assert sum(sizes) == 7 and max(sizes) <= threads and len(sizes) == -(-7 // threads)
    # the same per-run values as one batch of all seeds, and their summary
    spec, _ = resolve.resolve(resolve.layer({"scenario": "discretionary", "horizon": 20.0}))
    expected = [metrics.run_metrics(r, 3) for r in real([spec] * 7, list(range(7)))]
    assert out["runs"] == [{k: (None if v != v else v) for k, v in m.items()} for m in expected]
    speeds = np.array([m["avg_speed_all"] for m in expected])
    assert out["summary"]["avg_speed_all"]["mean"] == pytest.approx(speeds.mean(), rel=1e-12)
    assert out["summary"]["avg_speed_all"]["n"] == 7


def test_memory_per_seed_is_bounded():  # 7: extrapolated, 1e6 seeds stay far below 2 GB
    code = ("import resource, sys; from neolane.cli import main; main(sys.argv[1:]); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)")

    def peak_kib(seeds: int) -> int:
        proc = subprocess.run([sys.executable, "-c", code, "run", "discretionary", "--horizon",
                               "0.25", "--seeds", str(seeds)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        return int(proc.stderr.strip().splitlines()[-1])

    small, large = peak_kib(1000), peak_kib(21000)
    per_seed = (large - small) * 1024 / 20000
    assert per_seed < 1024  # bytes (measured: ~280, the 32 metrics as float64)
    assert small * 1024 + per_seed * 1_000_000 < 2 * 10 ** 9


def test_recording_size_is_the_engines_allocation():  # 8: the refusal's size is real
    import tracemalloc

    from neolane import engine
    from neolane.settings import resolve

    spec, _ = resolve.resolve(resolve.layer({"scenario": "discretionary", "horizon": 120.0}))
    engine.simulate_recorded(spec, 0, 4)  # compiled before measuring
    for every in (1, 4):
        size = engine.recording_bytes(spec, every)
        tracemalloc.start()
        engine.simulate_recorded(spec, 0, every)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert 0.9 * size <= peak <= 1.2 * size


@pytest.mark.parametrize("error", ["ParamError", "StoreError", "OutputError", "ClusterError",
                                   "NotAStore"])
def test_every_neolane_error_is_one_line_and_exit_2(monkeypatch, capsys, error):  # 10
    from neolane import errors
    from neolane.runs import command, store

    cls = {"ParamError": ParamError, "NotAStore": store.NotAStore}.get(error) or \
        getattr(errors, error)
    assert issubclass(cls, errors.NeolaneError)

    def fail(args):
        raise cls("x: the cause\nand a second line from a library")

    monkeypatch.setattr(command, "cmd_results", fail)
    assert main(["results", "export", "s.duckdb", "--out", "o.csv"]) == 2
    assert capsys.readouterr().err == "neolane: error: x: the cause\n"


def test_store_connections_never_install_or_load_extensions(tmp_path):  # 10
    from neolane.runs.store import Store

    store = Store(tmp_path / "s.duckdb")
    for read_only in (True, False):
        with store._connect(read_only=read_only) as con:
            assert con.execute("SELECT current_setting('autoinstall_known_extensions'), "
                               "current_setting('autoload_known_extensions')").fetchone() \
                == (False, False)


def test_settings_are_validated_once_after_the_overrides(capsys):  # 11
    assert main(["run", "discretionary", "--dt", "0.4", "--set", "detection.period=1.2",
                 "--horizon", "4", "--seeds", "1", "--json"]) == 0
    spec = json.loads(capsys.readouterr().out)["spec"]
    assert spec["sim"]["dt"] == 0.4 and spec["detection"]["period"] == 1.2


def test_sweep_is_resolved_once_per_point_and_says_so_first(tmp_path, monkeypatch, capsys):  # 14
    from neolane.runs import grid

    calls = []
    real = grid.resolve_point
    monkeypatch.setattr(grid, "resolve_point", lambda settings: calls.append(1) or real(settings))
    monkeypatch.setenv("NEOLANE_PROGRESS", "1")
    cfg = tmp_path / "s.toml"
    cfg.write_text(SWEEP_HEAD.replace("runs = 2", "runs = 4") + "[grid]\ninflow = [800, 900, 1000]\n")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 0
    assert len(calls) == 3  # per point, not per run
    err = capsys.readouterr().err
    assert err.startswith(f"neolane: expanding 12 runs of {cfg}\n")


def test_version_lives_in_one_place():  # 18
    import tomllib

    from neolane import __version__

    proc = subprocess.run([sys.executable, "-m", "neolane", "--version"], capture_output=True,
                          text=True)
    assert proc.returncode == 0 and proc.stdout == f"neolane {__version__}\n"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "neolane.__version__"}


def test_installs_are_pinned_and_majors_bounded():  # 18
    import tomllib

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    reqs += [Requirement(r) for extra in project["optional-dependencies"].values() for r in extra]
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    for r in reqs:
        assert any(s.operator in ("<", "<=", "==", "~=") for s in r.specifier), r
        assert r.specifier.contains(pins[canonicalize_name(r.name)]), (r, pins[r.name])
    make = (ROOT / "Makefile").read_text()
    assert make.count("pip install --quiet -c $(CONSTRAINTS) -e") == 2  # demo and test


def test_help_shows_percent_signs_as_written():  # 18
    from neolane.cli import build_parser

    parser = build_parser()
    texts = [parser.format_help()]
    for action in parser._subparsers._group_actions:
        for sub in action.choices.values():
            texts.append(sub.format_help())
    assert not any("%%" in t for t in texts)
    assert "mean and 95% interval" in texts[1].replace("\n", " ").replace("  ", " ")
