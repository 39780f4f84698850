"""neolane tune: paired seeds, resumable studies, a known optimum, bad tune files, the best
config read back by ``neolane run --config``. Tiny roads (600 m, 60 s) keep each study to a
few seconds."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from optuna.trial import TrialState

from neolane import engine, metrics, scenarios
from neolane.cli import main
from neolane.tuning import study as tuning
from neolane.tuning.tune_file import read_tune
from neolane.settings import ParamError, resolve

TINY_BASE = """
[base]
scenario = "discretionary"
incident = "stopped"
model = "neo"
inflow = 1400
penetration = 0.3
"road.length" = 600.0
"incident.pos" = 450.0
horizon = 60.0
"""


def write(tmp_path, text: str, name: str = "t.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def tune_text(head: str, params: str, base: str = TINY_BASE,
              objective: str = 'metric = "avg_speed_all"\ndirection = "maximize"') -> str:
    return f"{head}\n[objective]\n{objective}\n{base}\n[params]\n{params}\n"


def engine_mean(settings: dict, seeds, metric: str) -> float:
    """The metric's mean over seeds, simulated directly (not through the tuner)."""
    flat = resolve.layer(settings)
    spec, _ = resolve.resolve(flat)
    raw = engine.simulate([spec] * len(seeds), list(seeds))
    return float(np.mean([metrics.run_metrics(r, spec.road.n_lanes)[metric] for r in raw]))


def test_paired_seeds_same_params_same_objective(tmp_path):
    # two choices, six trials: repeated parameters must give bit-identical objectives,
    # which are the engine's own means over the same seeds 5..7
    text = tune_text('name = "paired"\ntrials = 6\nruns = 3\nseed = 5\nbatch = 3',
                     "lambda_p = { choices = [0.0, 1.0] }")
    tune = read_tune(write(tmp_path, text))
    study, ran = tuning.optimise(tune, tmp_path / "paired.db")
    trials = study.get_trials(states=(TrialState.COMPLETE,))
    assert ran == 6 and len(trials) == 6
    by_choice = {}
    for t in trials:
        by_choice.setdefault(t.params["lambda_p"], []).append(t)
    assert len(by_choice) == 2 and any(len(ts) > 1 for ts in by_choice.values())
    for lp, ts in by_choice.items():
        assert len({t.value for t in ts}) == 1
        assert len({tuple(t.user_attrs["seed_values"]["avg_speed_all"]) for t in ts}) == 1
        direct = engine_mean(tune.settings({"lambda_p": lp}), [5, 6, 7], "avg_speed_all")
        assert ts[0].value == pytest.approx(direct, rel=1e-12)
    # the two politeness values do change the runs (the check above is not vacuous)
    assert by_choice[0.0][0].value != by_choice[1.0][0].value


def test_weighted_objective_is_the_weighted_sum_of_seed_means(tmp_path):
    objective = ('weights = { avg_speed_all = 2.0, lane_changes_cav = -0.5 }\n'
                 'direction = "maximize"')
    text = tune_text('name = "w"\ntrials = 2\nruns = 3', "lambda_p = { low = 0.0, high = 1.0 }",
                     objective=objective)
    tune = read_tune(write(tmp_path, text))
    study, _ = tuning.optimise(tune, tmp_path / "w.db")
    for t in study.get_trials(states=(TrialState.COMPLETE,)):
        v = t.user_attrs["seed_values"]
        hand = 2.0 * np.mean(v["avg_speed_all"]) - 0.5 * np.mean(v["lane_changes_cav"])
        assert t.value == pytest.approx(hand, rel=1e-12)
        assert t.value == pytest.approx(
            2.0 * engine_mean(tune.settings(t.params), [0, 1, 2], "avg_speed_all")
            - 0.5 * engine_mean(tune.settings(t.params), [0, 1, 2], "lane_changes_cav"),
            rel=1e-12)


def test_resume_continues_to_the_total_without_repeating(tmp_path, monkeypatch):
    text = tune_text('name = "resume"\ntrials = 6\nruns = 2\nbatch = 2',
                     "lambda_d = { low = 1.0, high = 1000.0, log = true }")
    tune = read_tune(write(tmp_path, text))
    db = tmp_path / "resume.db"
    real = tuning.evaluate
    calls = []

    def interrupted_second_batch(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tuning, "evaluate", interrupted_second_batch)
    with pytest.raises(KeyboardInterrupt):
        tuning.optimise(tune, db)
    monkeypatch.setattr(tuning, "evaluate", real)
    study = tuning.open_study(tune, db)
    first = study.get_trials()
    assert [t.state for t in first] == [TrialState.COMPLETE] * 2 + [TrialState.FAIL] * 2
    # a session killed outright (kill -9) leaves a running trial behind
    study.ask({"lambda_d": tuning.distribution(tune.params[0])})
    study, ran = tuning.optimise(tune, db)
    trials = study.get_trials()
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert ran == 4 and len(complete) == 6 == len(tuning.finished(study))
    assert [t.number for t in trials if t.state == TrialState.FAIL] == [2, 3, 4]
    assert [(t.params, t.value) for t in complete[:2]] == [(t.params, t.value)
                                                           for t in first[:2]]
    values = [t.params["lambda_d"] for t in complete]
    assert len(set(values)) == 6  # the resumed sampler does not replay earlier suggestions
    # the same command again runs nothing; a larger total continues
    assert tuning.optimise(tune, db)[1] == 0
    more = dataclasses.replace(tune, trials=8)
    study, ran = tuning.optimise(more, db)
    assert ran == 2 and len(tuning.finished(study)) == 8


def test_another_tune_file_is_refused_on_an_existing_study(tmp_path):
    params = "lambda_d = { low = 1.0, high = 1000.0, log = true }"
    tune = read_tune(write(tmp_path, tune_text('name = "s"\ntrials = 1\nruns = 2', params)))
    tuning.optimise(tune, tmp_path / "s.db")
    other = read_tune(write(tmp_path, tune_text('name = "s"\ntrials = 1\nruns = 3', params)))
    with pytest.raises(ParamError, match=r"another tune file \(it differs in seeds\)"):
        tuning.optimise(other, tmp_path / "s.db")
    wider = params.replace("1000.0", "2000.0")
    other = read_tune(write(tmp_path, tune_text('name = "s"\ntrials = 1\nruns = 2', wider)))
    with pytest.raises(ParamError, match=r"differs in params"):
        tuning.optimise(other, tmp_path / "s.db")


FREE_FLOW = """
[base]
scenario = "discretionary"
incident = "none"
model = "neo"
inflow = 200
"road.length" = 600.0
horizon = 60.0
"idm.accel_noise" = 0.0
"""


@pytest.mark.parametrize("direction, optimum", [("maximize", 20.0), ("minimize", 12.0)])
def test_known_optimum_free_flow_speed_is_v0(tmp_path, direction, optimum):
    # no incident, light traffic, no noise: vehicles enter at v0 and never exceed it (the
    # IDM's free-road term is <= 0 at v0), and far leaders brake them little: the average
    # speed is in [0.98 v0, v0], so the best trial is the largest (smallest) v0
    text = tune_text('name = "v0"\ntrials = 8\nruns = 2',
                     '"idm.v0" = { choices = [12.0, 16.0, 20.0] }', base=FREE_FLOW,
                     objective=f'metric = "avg_speed_all"\ndirection = "{direction}"')
    tune = read_tune(write(tmp_path, text))
    study, _ = tuning.optimise(tune, tmp_path / "v0.db")
    for t in study.get_trials(states=(TrialState.COMPLETE,)):
        v0 = t.params["idm.v0"]
        assert 0.98 * v0 <= t.value <= v0 * (1 + 1e-12)
    assert study.best_trial.params["idm.v0"] == optimum


def test_best_config_round_trips_through_run(tmp_path, capsys):
    text = tune_text('name = "rt"\ntrials = 4\nruns = 2\nholdout = 3\nholdout_seed = 50',
                     "lambda_p = { low = 0.0, high = 2.0 }\n"
                     '"lc.x_safe" = { low = 50.0, high = 200.0, step = 10.0 }')
    out = tmp_path / "out"
    assert main(["tune", write(tmp_path, text), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    held = json.loads((out / "rt_holdout.json").read_text())
    best = held["configs"]["best"]
    assert held["holdout_seeds"] == [50, 3] and set(held["configs"]) == {"best", "base"}
    # the paired gain over the baseline is the mean of the per-seed differences
    diff = np.array(best["per_seed"]) - np.array(held["configs"]["base"]["per_seed"])
    assert held["gains"]["base"]["mean"] == pytest.approx(diff.mean(), rel=1e-12, abs=1e-12)
    assert "best - config (held-out, paired)" in printed
    for name in ("rt.db", "rt_trials.csv", "rt_history.png", "rt_importance.png"):
        assert (out / name).stat().st_size > 0
    config = out / "rt_best.toml"
    assert main(["run", "--config", str(config), "--json"]) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["seeds"] == [50, 51, 52]
    assert run["summary"]["avg_speed_all"]["mean"] == best["holdout_seeds"]["mean"]
    assert run["spec"]["cav"]["lambda_p"] == held["best_params"]["lambda_p"]
    assert run["spec"]["lc"]["x_safe"] == held["best_params"]["lc.x_safe"]
    x = held["best_params"]["lc.x_safe"]
    assert math.isclose((x - 50.0) / 10.0, round((x - 50.0) / 10.0))  # on the step grid


GOOD_HEAD = 'name = "bad"\ntrials = 2\nruns = 2'
GOOD_PARAMS = "lambda_d = { low = 1.0, high = 1000.0, log = true }"


@pytest.mark.parametrize("head, params, objective, field", [
    (GOOD_HEAD + "\nbogus = 1", GOOD_PARAMS, None, "bogus: unknown field"),
    (GOOD_HEAD, "lambda_d = { low = -1.0, high = 10.0 }", None,
     "params.lambda_d.low: must be a number in [0, 1e+06], got -1.0"),
    (GOOD_HEAD, "lambda_d = { low = 1.0, high = 2e6 }", None, "params.lambda_d.high"),
    (GOOD_HEAD, "lambda_d = { low = 0.0, high = 10.0, log = true }", None,
     "params.lambda_d.low: must be > 0 with log = true"),
    (GOOD_HEAD, "lambda_d = { low = 10.0, high = 1.0 }", None,
     "params.lambda_d: low must be below"),
    (GOOD_HEAD, "lambda_d = { low = 1.0, high = 10.0, step = 20.0 }", None, "params.lambda_d.step"),
    (GOOD_HEAD, "lambda_d = { low = 1.0, hi = 10.0 }", None, "params.lambda_d.hi: unknown field"),
    (GOOD_HEAD, "lambda_x = { low = 1.0, high = 10.0 }", None, "params.lambda_x: unknown setting"),
    (GOOD_HEAD, "seeds = { low = 1, high = 10 }", None, "params.seeds: unknown setting"),
    (GOOD_HEAD, "\"cav.realign\" = { low = 0.0, high = 1.0 }", None,
     "params.cav.realign: bool setting: give its choices"),
    (GOOD_HEAD, "\"road.n_lanes\" = { low = 2, high = 4, int = false }", None,
     "params.road.n_lanes.int"),
    (GOOD_HEAD, "model = { choices = [\"neo\", \"robot\"] }", None, "params.model.choices"),
    (GOOD_HEAD, 'lambda_d = { low = 1.0, high = 10.0 }\n"cav.lambda_d" = { low = 1.0, high = 5.0 }',
     None, "params.cav.lambda_d: the same setting as params.lambda_d"),
    (GOOD_HEAD, "\"incident.pos\" = { low = 100.0, high = 700.0 }", None,
     "params.incident.pos = 700.0 on the base: incident.pos: must be in [0, 600)"),
    (GOOD_HEAD, "", None, "params: name at least one setting"),
    (GOOD_HEAD, GOOD_PARAMS, 'metric = "avg_speed"\ndirection = "maximize"', "objective.metric"),
    (GOOD_HEAD, GOOD_PARAMS, 'metric = "avg_speed_all"\ndirection = "up"', "objective.direction"),
    (GOOD_HEAD, GOOD_PARAMS, 'metric = "avg_speed_all"\nweights = { avg_speed_all = 1.0 }\n'
     'direction = "maximize"', "objective: give exactly one of metric"),
    (GOOD_HEAD, GOOD_PARAMS, 'weights = { avg_speed_all = "a" }\ndirection = "maximize"',
     "objective.weights.avg_speed_all"),
    (GOOD_HEAD + "\nholdout = 5\nholdout_seed = 1", GOOD_PARAMS, None,
     "holdout_seed: the held-out seeds 1..5 must not overlap the trial seeds 0..1"),
    ('name = "../x"', GOOD_PARAMS, None, "name: must be a plain file name"),
    (GOOD_HEAD.replace("trials = 2", "trials = 0"), GOOD_PARAMS, None,
     "trials: must be an integer"),
])
def test_bad_tune_file_exits_2_with_one_line(tmp_path, capsys, head, params, objective, field):
    kwargs = {"objective": objective} if objective else {}
    path = write(tmp_path, tune_text(head, params, **kwargs))
    assert main(["tune", path, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("neolane: error: "), err
    assert field in err, err
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_bad_base_baseline_and_store_exit_2(tmp_path, capsys):
    base = TINY_BASE.replace("inflow = 1400", "inflow = -5")
    assert main(["tune", write(tmp_path, tune_text(GOOD_HEAD, GOOD_PARAMS, base=base))]) == 2
    assert "base: inflow: must be a number in (0, 10000], got -5" in capsys.readouterr().err
    text = tune_text(GOOD_HEAD, GOOD_PARAMS) + "[baselines.b]\nmodel = \"robot\"\n"
    assert main(["tune", write(tmp_path, text)]) == 2
    assert "baselines.b: model: must be one of" in capsys.readouterr().err
    out = tmp_path / "out"
    out.mkdir()
    (out / "bad.db").write_text("not a database")
    assert main(["tune", write(tmp_path, tune_text(GOOD_HEAD, GOOD_PARAMS)), "--out",
                 str(out)]) == 2
    assert "is not an SQLite file" in capsys.readouterr().err
    assert (out / "bad.db").read_text() == "not a database"


def test_example_tune_file_is_valid():
    tune = read_tune(str(Path(__file__).parents[1] / "examples" / "tune_stopped_1400.toml"))
    assert [p.name for p in tune.params] == ["lambda_d", "lambda_p"]
    assert tune.base_values() == {"lambda_d": 100.0, "lambda_p": 0.0}  # the paper's NEO
    assert not set(tune.seeds) & set(tune.holdout)
    spec = scenarios.build("discretionary", "stopped", model="neo")
    assert spec.cav.lambda_d == 100.0 and spec.cav.lambda_s == 1.0


def test_invalid_combination_fails_its_trial_and_counts(tmp_path):
    # each value is valid on the base alone, but b_safe = 6 with b_safe_urgent = 4 breaks
    # lc.b_safe_urgent >= lc.b_safe, which binds with merging on: that trial fails with the
    # message, the study goes on
    base = TINY_BASE + '"lc.b_safe_urgent" = 6.0\n"lc.merge_distance" = 200.0\n'
    params = ('"lc.b_safe" = { choices = [3.0, 6.0] }\n'
              '"lc.b_safe_urgent" = { choices = [4.0, 8.0] }')
    tune = read_tune(write(tmp_path, tune_text('name = "x"\ntrials = 8\nruns = 1', params,
                                               base=base)))
    study, ran = tuning.optimise(tune, tmp_path / "x.db")
    failed = study.get_trials(states=(TrialState.FAIL,))
    assert ran == 8 == len(tuning.finished(study)) and failed
    for t in study.get_trials():
        bad = t.params["lc.b_safe"] > t.params["lc.b_safe_urgent"]
        assert (t.state == TrialState.FAIL) == bad
        if bad:
            assert t.user_attrs["error"].startswith("lc.b_safe_urgent: must be >= lc.b_safe")
