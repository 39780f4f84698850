"""Command line: tables, JSON, outputs with their resolved configuration, bad input."""

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from neolane.settings import resolve
from neolane.cli import main

FAST = ["--horizon", "60", "--seeds", "3"]


def test_json_summary_has_ci_per_class(capsys):
    assert main(["run", "discretionary", "--incident", "stopped", "--inflow", "1200",
                 "--penetration", "0.3", "--json", *FAST]) == 0
    out = json.loads(capsys.readouterr().out)
    speed = out["summary"]["avg_speed_all"]
    assert speed["n"] == 3 and speed["low"] <= speed["mean"] <= speed["high"]
    assert 0 < speed["mean"] <= 21
    # the summary is the mean and 95% t-interval of the per-run values printed beside it
    per_run = np.array([r["avg_speed_all"] for r in out["runs"]], dtype=float)
    assert per_run.size == 3 and np.all(np.isfinite(per_run))
    assert speed["mean"] == pytest.approx(per_run.mean(), rel=1e-12)
    half = 4.302653 * per_run.std(ddof=1) / math.sqrt(3)  # t_{0.975, 2}
    assert half > 0  # the seeds differ
    assert speed["high"] - speed["mean"] == pytest.approx(half, rel=1e-6)
    assert speed["mean"] - speed["low"] == pytest.approx(half, rel=1e-6)
    assert out["seeds"] == [0, 1, 2]
    assert out["spec"]["demand"]["penetration"] == 0.3
    cav = [r["entered_cav"] for r in out["runs"]]
    human = [r["entered_human"] for r in out["runs"]]
    assert all(c > 0 for c in cav) and all(h > c for h, c in zip(human, cav))


def test_table_output(capsys):
    assert main(["run", "mandatory", *FAST]) == 0
    text = capsys.readouterr().out
    assert "failure_rate" in text and "avg_speed [m/s]" in text
    assert text.splitlines()[1].split()[0] == "metric"


def test_outputs_and_resolved_config_round_trip(tmp_path, capsys):
    traj = tmp_path / "fcd.csv"
    plot = tmp_path / "ts.png"
    assert main(["run", "discretionary", "--incident", "slow", "--set", "idm.T=1.4",
                 "--trajectories", str(traj), "--plot", str(plot), *FAST]) == 0
    capsys.readouterr()
    header = traj.read_text().splitlines()[0]
    assert header == "time,id,lane,pos,speed,accel,class,route"
    lc_header = (tmp_path / "fcd_lanechanges.csv").read_text().splitlines()[0]
    assert lc_header == "time,id,from,to,pos,reason"
    # the contents: physical speeds, lanes of the 3-lane road, changes to an adjacent lane
    with traj.open(newline="") as f:
        fcd = list(csv.DictReader(f))
    assert len(fcd) > 100
    assert all(float(r["speed"]) >= 0.0 for r in fcd)
    assert {int(r["lane"]) for r in fcd} <= {0, 1, 2}
    with (tmp_path / "fcd_lanechanges.csv").open(newline="") as f:
        changes = list(csv.DictReader(f))
    assert changes
    assert all(abs(int(r["to"]) - int(r["from"])) == 1 for r in changes)
    assert plot.stat().st_size > 10_000
    cfg = tmp_path / "fcd.csv.config.toml"
    assert cfg.exists() and (tmp_path / "ts.png.config.toml").exists()
    # the saved configuration resolves to the same spec
    spec, opts = resolve.resolve(resolve.layer(resolve.load_toml(str(cfg))))
    assert spec.idm.T == 1.4 and spec.incident.kind == "slow" and spec.sim.horizon == 60.0
    assert opts.seeds == 3 and opts.model == "neo"
    # exactly the spec that was simulated
    expected, _ = resolve.resolve(resolve.layer({"scenario": "discretionary", "incident": "slow",
                                                 "horizon": 60.0, "idm": {"T": 1.4}}))
    assert spec == expected


def test_config_file_sets_options_and_sections(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('scenario = "mandatory"\ninflow = 800\nseeds = 2\nhorizon = 50\njson = true\n'
                   '[lc]\ncooldown = 5.0\n')
    assert main(["run", "--config", str(cfg)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["spec"]["demand"]["inflow"] == 800.0
    assert out["spec"]["lc"]["cooldown"] == 5.0
    assert out["spec"]["road"]["ramp_pos"] == 1900.0
    assert len(out["runs"]) == 2


@pytest.mark.parametrize("argv,field", [
    (["run", "highway"], "scenario"),
    (["run", "discretionary", "--inflow", "-5"], "inflow"),
    (["run", "discretionary", "--penetration", "1.5"], "penetration"),
    (["run", "discretionary", "--dt", "0"], "dt"),
    (["run", "discretionary", "--model", "greedy"], "model"),
    (["run", "discretionary", "--incident", "fire"], "incident"),
    (["run", "discretionary", "--seeds", "0"], "seeds"),
    (["run", "discretionary", "--set", "idm.q=1"], "idm.q"),
    (["run", "discretionary", "--set", "idm.T=-1"], "idm.T"),
    (["run", "discretionary", "--trajectories", "x.txt"], "trajectories"),
    (["run", "discretionary", "--inflow", "abc"], "inflow"),
])
def test_bad_input_is_one_line_naming_the_field(argv, field, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_unknown_config_field(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('scenario = "discretionary"\ninflw = 3\n')
    assert main(["run", "--config", str(cfg)]) == 2
    assert "inflw: unknown field" in capsys.readouterr().err


def test_console_script_exits_2_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "neolane.cli", "run", "discretionary",
                           "--penetration", "-1"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "neolane: error: penetration: must be a number in [0, 1], got -1.0"


def test_help_states_units_and_defaults(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for needle in ("[veh/h/lane]", "default: 1200)", "[m]", "[m/s]", "[s]"):
        assert needle in text


def test_importing_the_package_and_cli_loads_no_heavy_dependency():
    code = ("import sys, neolane, neolane.cli; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'numba', 'numpy', 'matplotlib', 'pyarrow', 'tqdm'}))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.strip() == "[]"


def test_backend_choice_is_validated(capsys):
    assert main(["run", "discretionary", "--backend", "vissim"]) == 2
    assert "backend: must be one of engine, sumo" in capsys.readouterr().err
    assert main(["run", "discretionary", "--backend", "sumo", "--plot", "x.png"]) == 2
    assert "plot: only with --backend engine" in capsys.readouterr().err


def test_horizon_must_be_whole_steps(capsys):
    assert main(["run", "discretionary", "--horizon", "100.1"]) == 2
    assert "horizon: must be a whole number of steps" in capsys.readouterr().err


def test_presets_are_listed_with_what_they_set(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    assert "paper:" in out and "realistic:" in out
    assert "nothing (every setting at its default)" in out  # paper = the defaults
    assert 'human.lc_model="mobil-keep-right"' in out and "sim.drain=true" in out


def test_preset_sits_below_the_command_line(capsys):
    assert main(["run", "mandatory", "--preset", "realistic", "--set", "lc.cooldown=3",
                 "--json", *FAST]) == 0
    spec = json.loads(capsys.readouterr().out)["spec"]
    assert spec["lc"]["cooldown"] == 3.0  # --set wins over the preset
    assert spec["lc"]["merge_distance"] == 300.0 and spec["sim"]["drain"] is True
