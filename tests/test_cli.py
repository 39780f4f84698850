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


# ---------------------------------------------------------------------------------------
# the corridor road from the command line (issue 24)
# ---------------------------------------------------------------------------------------

CORRIDOR_SWEEP = """name = "corr"
runs = 2

[base]
scenario = "corridor"
preset = "realistic"
horizon = 20

[grid]
penetration = [0.0, 0.3]
"""


def test_corridor_sweep_stores_every_run_once_with_its_demand(tmp_path, capsys):
    """A tiny sweep on `corridor` (2 points x 2 seeds, 20 s, realistic: with its drain)
    through the CLI: one row per run, no duplicate key, every arrival of the schedule
    entered (the main road's and the on-ramps'), every routed vehicle left by its off-ramp
    or failed, and none reached the road end 9 km downstream."""
    from neolane.arrivals import schedule
    from neolane.runs.grid import make_run

    cfg = tmp_path / "corr.toml"
    cfg.write_text(CORRIDOR_SWEEP)
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--jobs", "1"]) == 0
    assert "4 runs (4 simulated now)" in capsys.readouterr().out
    rows = list(csv.DictReader((tmp_path / "o" / "corr.csv").open(newline="")))
    assert len(rows) == 4 and len({r["key"] for r in rows}) == 4
    assert sorted((int(r["seed"]), float(r["penetration"])) for r in rows) == \
        [(0, 0.0), (0, 0.3), (1, 0.0), (1, 0.3)]
    for r in rows:
        assert r["scenario"] == "corridor" and r["preset"] == "realistic"
        run = make_run({"scenario": "corridor", "preset": "realistic", "horizon": 20.0,
                        "penetration": float(r["penetration"])}, int(r["seed"]))
        assert run.key == r["key"]  # the row is that run's
        arr = schedule(run.spec, run.seed)
        n_main = 3  # the main entrances, then the two on-ramps'
        entered, ramp = float(r["entered_all"]), float(r["onramp_entered_all"])
        assert entered == len(arr.times) == 17 + 3 + 3  # 3000 veh/h, 2 x 500 veh/h; 20 s
        assert ramp == int(np.sum(arr.lanes >= n_main)) == 6
        assert float(r["entered_human"]) + float(r["entered_cav"]) == entered
        routed = float(r["routed_all"])
        assert routed > 0
        assert routed == float(r["exited_ramp_all"]) + float(r["failures_all"])
        assert float(r["unresolved_all"]) == 0.0
        assert float(r["exited_all"]) == float(r["exited_ramp_all"])  # 9 km: nobody at the end


def test_corridor_view_draws_the_roads_stretches(tmp_path, capsys):
    """`neolane run corridor --trajectories` then `neolane view`: the page's road is the
    corridor's geometry (its stretches, on-ramps, off-ramps, closure), and every recorded
    row lies on a lane that exists at its position by those stretches."""
    from neolane import scenarios
    from neolane.settings.geometry import Geometry

    traj, page = tmp_path / "c.csv", tmp_path / "c.html"
    assert main(["run", "corridor", "--horizon", "60", "--seeds", "1", "--preset",
                 "realistic", "--trajectories", str(traj)]) == 0
    assert main(["view", str(traj), "--out", str(page)]) == 0
    assert "road geometry: config c.csv.config.toml" in capsys.readouterr().out
    text = page.read_text(encoding="utf-8")
    blob = text.split('<script type="application/json" id="neolane-data">')[1]
    meta = json.loads(blob.split("</script>")[0])["meta"]
    geo = Geometry.of(scenarios.build("corridor"))
    assert meta["stretches"] == geo.lanes_json()
    assert (meta["n_lanes"], meta["aux"], meta["length"]) == (4, 1, 9000.0)
    assert meta["onramps"] == [[1000.0, 250.0, 500.0], [5000.0, 250.0, 500.0]]
    assert meta["offramps"] == [[3000.0, 1], [7500.0, 1]]
    assert meta["closures"] == [[3, 6000.0, 6500.0]]
    rows = list(csv.DictReader(traj.open(newline="")))
    lanes = {int(r["lane"]) for r in rows}
    assert lanes == {0, 1, 2, 3}  # the acceleration lanes are driven too
    for r in rows:
        lane, x = int(r["lane"]), float(r["pos"])
        assert any(ln == lane and a <= x <= b for ln, a, b in meta["stretches"]), r
