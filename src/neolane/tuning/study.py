"""``neolane tune``: an Optuna study over settings of the schema (tuning.tune_file),
its held-out evaluation against baselines, and its outputs.

- Paired seeds (common random numbers): every trial, and every baseline, runs the same
  seeds, so differences between trials are differences of settings, not of random inputs.
- Parallel trials: ``batch`` trials are asked from the sampler at once (TPE with the
  constant liar, so that a batch spreads out) and their ``batch * runs`` runs go to the
  engine in one compiled call, spread over its numba threads (``--jobs``). One trial is
  never split across processes: the engine's threads already fill the cores.
- Resumable: the study lives in Optuna's RDB storage, an SQLite file OUT/NAME.db next to
  the outputs; each trial is committed when its batch finishes. Rerunning the same command
  continues to ``trials`` (a larger ``trials`` extends the study); trials cut off by an
  interruption are marked failed and not counted; the sampler is reseeded with the number
  of trials already stored, so a resumed study does not replay the suggestions of its first
  session. A tune file of another definition (TuneFile.definition) is refused.
- Held-out evaluation: the best trial's settings and each baseline are rerun on held-out
  seeds disjoint from the trial seeds, with the paired gain best - baseline and its 95%
  t-interval over those seeds (the trial seeds' best value is biased upwards by the
  selection; the held-out value is not).

Outputs (OUT/NAME*): ``.db`` (the study), ``_best.toml`` (the best settings as a config of
``neolane run --config``, set to rerun the held-out seeds), ``_trials.csv``,
``_holdout.json``, ``_history.png``, ``_importance.png``.
"""

from __future__ import annotations

import csv
import json
import math
import sqlite3
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from neolane.errors import OutputError, StoreError, one_line
from neolane.tuning.tune_file import (
    DEFINITION_ATTR, ERROR_ATTR, VALUES_ATTR, Objective, Param, TuneFile,
)
from neolane.settings import ParamError
from neolane.settings.resolve import SWEEP_OPTIONS, dump_toml, layer, resolve

def _optuna():
    try:
        import optuna
    except ImportError:
        raise ParamError("tune: needs optuna: pip install 'neolane[rl]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


# -- evaluating settings over seeds ----------------------------------------------------------

@dataclass(frozen=True)
class Evaluation:
    """One set of settings over seeds: values[metric] is the per-seed array of each metric
    of the objective (NaN where undefined in a run)."""

    values: dict

    def objective(self, objective: Objective) -> float:
        """sum(weight * mean of the metric over the seeds where it is defined); NaN when a
        metric is defined in no run."""
        total = 0.0
        for metric, w in objective.weights.items():
            v = self.values[metric]
            v = v[np.isfinite(v)]
            if v.size == 0:
                return math.nan
            total += w * float(v.mean())
        return total

    def per_seed(self, objective: Objective) -> np.ndarray:
        """The weighted sum seed by seed (NaN where a metric is undefined)."""
        return objective.per_seed(self.values)


def spec_of(settings: dict):
    """The RunSpec and run options of sweep-point settings (run options of SWEEP_OPTIONS)."""
    return resolve(layer(settings, allowed_options=SWEEP_OPTIONS))


def evaluate(specs: list, seeds: list[int], metrics: list[str],
             progress: bool = False) -> list[Evaluation]:
    """Every spec over the same seeds, all in one engine call."""
    from neolane import engine
    from neolane.metrics import run_metrics

    n = len(seeds)
    raw = engine.simulate([s for s in specs for _ in seeds], list(seeds) * len(specs),
                          progress=progress)
    out = []
    for i, spec in enumerate(specs):
        per_run = [run_metrics(r, spec.road.n_lanes) for r in raw[i * n:(i + 1) * n]]
        out.append(Evaluation({m: np.array([r[m] for r in per_run]) for m in metrics}))
    return out


# -- the study -------------------------------------------------------------------------------

def distribution(p: Param):
    """The Optuna distribution of a parameter."""
    optuna = _optuna()
    d = optuna.distributions
    if p.choices:
        return d.CategoricalDistribution(list(p.choices))
    if p.integer:
        return d.IntDistribution(p.low, p.high, log=p.log, step=p.step or 1)
    return d.FloatDistribution(p.low, p.high, log=p.log, step=p.step)


def _check_store_file(path: Path) -> None:
    """StoreError unless ``path`` is absent or an SQLite file holding Optuna's tables."""
    if not path.exists():
        return
    if path.is_dir():
        raise StoreError(f"tune: {path} is a directory, not a study file")
    with open(path, "rb") as f:
        if f.read(16) != b"SQLite format 3\x00":
            raise StoreError(f"tune: {path} is not an SQLite file (not a study of neolane "
                             "tune); choose another name or --out")
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as con:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
    except sqlite3.Error as e:
        raise StoreError(f"tune: cannot read {path}: {e}") from None
    if "studies" not in tables:
        raise StoreError(f"tune: {path} is an SQLite file without Optuna's tables (not a "
                         "study of neolane tune); choose another name or --out")


def open_study(tune: TuneFile, path: Path):
    """The study NAME in the SQLite file ``path``: created with the tune file's
    definition, or loaded when it holds the same definition (ParamError when it holds
    another)."""
    optuna = _optuna()
    _check_store_file(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        storage = optuna.storages.RDBStorage(f"sqlite:///{path.resolve()}",
                                             engine_kwargs={"connect_args": {"timeout": 60}})
    except OSError as e:
        raise OutputError(f"tune: cannot write {path}: {e.strerror or e}") from None
    except Exception as e:  # noqa: BLE001 - SQLAlchemy / Alembic errors of a damaged file
        raise StoreError(f"tune: cannot open {path} as a study: {one_line(e)}") from None
    definition = json.loads(json.dumps(tune.definition()))
    names = [s.study_name for s in storage.get_all_studies()]
    if tune.name in names:
        study = optuna.load_study(study_name=tune.name, storage=storage)
        stored = study.user_attrs.get(DEFINITION_ATTR)
        if stored != definition:
            differ = sorted(k for k in definition if (stored or {}).get(k) != definition[k])
            raise ParamError(
                f"tune: {path} holds the study {tune.name!r} of another tune file (it differs "
                f"in {', '.join(differ) or 'everything'}); rerun that file, or choose another "
                "name or --out")
    else:
        study = optuna.create_study(study_name=tune.name, storage=storage,
                                    direction=tune.objective.direction)
        study.set_user_attr(DEFINITION_ATTR, definition)
    return study


def _sampler(tune: TuneFile, n_stored: int):
    """Multivariate TPE seeded by the tune file's sampler seed and the number of trials
    already stored (a resumed study draws new suggestions)."""
    optuna = _optuna()
    seed = int(np.random.SeedSequence([tune.sampler_seed, n_stored]).generate_state(1)[0])
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)


def finished(study) -> list:
    """The trials that count towards the total: complete ones and those whose settings or
    objective were invalid (not those cut off by an interruption)."""
    from optuna.trial import TrialState

    return [t for t in study.get_trials(deepcopy=False)
            if t.state == TrialState.COMPLETE
            or (t.state == TrialState.FAIL and ERROR_ATTR in t.user_attrs)]


def _mark_interrupted(study) -> None:
    """Mark trials left running by an interrupted session (``kill -9``) as failed."""
    from optuna.trial import TrialState

    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(t.number, state=TrialState.FAIL)


def optimise(tune: TuneFile, path: Path, progress: bool = False):
    """Run the study in ``path`` up to ``tune.trials`` finished trials; returns (study,
    number of trials run now)."""
    from tqdm import tqdm

    study = open_study(tune, path)
    _mark_interrupted(study)
    done = len(finished(study))
    study.sampler = _sampler(tune, len(study.get_trials(deepcopy=False)))
    dists = {p.name: distribution(p) for p in tune.params}
    ran = 0
    with tqdm(total=tune.trials, initial=min(done, tune.trials), unit="trial",
              desc=f"tuning {tune.name}", disable=not progress) as bar:
        while done < tune.trials:
            asked = [study.ask(dists) for _ in range(min(tune.batch, tune.trials - done))]
            _run_batch(study, tune, asked)
            done += len(asked)
            ran += len(asked)
            bar.update(len(asked))
            best = _best(study)
            if best is not None:
                bar.set_postfix_str(f"best {best.value:.4g} (trial {best.number})")
    return study, ran


def _run_batch(study, tune: TuneFile, asked: list) -> None:
    """Simulate the asked trials in one engine call and tell each its objective; a trial
    whose settings or objective are invalid is told failed with its error. When the batch
    is cut off (Ctrl-C), its trials not yet told are told failed without an error: they do
    not count, and a rerun replaces them."""
    from optuna.trial import TrialState

    metrics = list(tune.objective.weights)
    told = set()

    def tell(trial, value=None, error=None) -> None:
        if error is not None:
            trial.set_user_attr(ERROR_ATTR, error)
        study.tell(trial, value, state=TrialState.FAIL if value is None else None)
        told.add(trial.number)

    try:
        valid = []
        for trial in asked:
            try:
                valid.append((trial, spec_of(tune.settings(trial.params))[0]))
            except ParamError as e:
                tell(trial, error=one_line(e))
        evals = evaluate([s for _, s in valid], tune.seeds, metrics) if valid else []
        for (trial, _), ev in zip(valid, evals):
            trial.set_user_attr(VALUES_ATTR, {m: ev.values[m].tolist() for m in metrics})
            value = ev.objective(tune.objective)
            if math.isnan(value):
                tell(trial, error="objective undefined: a metric has no defined value over "
                     "the seeds")
            else:
                tell(trial, value)
    except BaseException:
        for trial in asked:
            if trial.number not in told:
                study.tell(trial, state=TrialState.FAIL)
        raise


def _best(study):
    from optuna.trial import TrialState

    if not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        return None
    return study.best_trial


# -- held-out evaluation and outputs ---------------------------------------------------------

@dataclass(frozen=True)
class Summary:
    """mean, low, high (95% t-interval) and n of a set of per-seed values."""

    mean: float
    low: float
    high: float
    n: int

    @staticmethod
    def of(values) -> "Summary":
        from neolane.metrics import mean_ci

        return Summary(*mean_ci(values))

    def text(self) -> str:
        if math.isnan(self.mean):
            return "-"
        if math.isnan(self.low):
            return f"{self.mean:.4g}"
        return f"{self.mean:.4g} [{self.low:.4g}, {self.high:.4g}]"


@dataclass(frozen=True)
class Outcome:
    """A finished study: the best trial, each configuration's objective on the trial seeds
    and on the held-out seeds (name -> Summary; 'best' first), the paired held-out gains
    best - baseline (name -> Summary), and the files written."""

    tune: TuneFile
    n_trials: int
    ran: int
    best_number: int
    best_params: dict
    train: dict
    holdout: dict
    gains: dict
    files: list


def conclude(tune: TuneFile, study, out: Path, ran: int, progress: bool = False) -> Outcome:
    """Held-out evaluation of the best trial and the baselines, and every output file."""
    best = _best(study)
    if best is None:
        raise ParamError(f"tune: no trial of {tune.name!r} finished with a defined "
                         "objective (each trial's error is in its user attributes)")
    configs = {"best": tune.settings(best.params)}
    configs.update({n: {**tune.base, **s} for n, s in tune.baselines.items()})
    specs = {n: spec_of(s)[0] for n, s in configs.items()}
    metrics = list(tune.objective.weights)
    names = list(configs)
    base_train = evaluate([specs[n] for n in names[1:]], tune.seeds, metrics)
    train = {"best": Summary.of(tune.objective.per_seed(best.user_attrs[VALUES_ATTR]))}
    train.update({n: Summary.of(ev.per_seed(tune.objective))
                  for n, ev in zip(names[1:], base_train)})
    holdout, gains, held = {}, {}, {}
    if tune.holdout:
        evs = evaluate([specs[n] for n in names], tune.holdout, metrics, progress=progress)
        held = {n: ev.per_seed(tune.objective) for n, ev in zip(names, evs)}
        holdout = {n: Summary.of(v) for n, v in held.items()}
        gains = {n: Summary.of(held["best"] - held[n]) for n in names[1:]}
    outcome = Outcome(tune, len(finished(study)), ran, best.number, dict(best.params), train,
                      holdout, gains, [])
    files = _write(outcome, study, out, specs["best"], configs["best"], held,
                   {n: train[n].mean for n in names[1:]})
    return replace(outcome, files=files)


def _write(outcome: Outcome, study, out: Path, best_spec, best_settings: dict, held: dict,
           baseline_train: dict) -> list[Path]:
    from neolane import __version__
    from neolane.tuning.figures import history, importance

    tune = outcome.tune
    files = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        best_toml = out / f"{tune.name}_best.toml"
        best_toml.write_text(best_config(outcome, best_spec, best_settings, __version__),
                             encoding="utf-8")
        files.append(best_toml)
        files.append(_trials_csv(study, tune, out / f"{tune.name}_trials.csv"))
        if tune.holdout:
            files.append(_holdout_json(outcome, held, out / f"{tune.name}_holdout.json"))
        files.append(history(study, tune, baseline_train, out / f"{tune.name}_history.png"))
        files.append(importance(study, tune, out / f"{tune.name}_importance.png"))
    except OSError as e:
        raise OutputError(f"tune: cannot write to {out}: {e.strerror or e}") from None
    return files


def best_config(outcome: Outcome, spec, settings: dict, version: str) -> str:
    """The best settings as a config file of ``neolane run --config``: every setting
    resolved, with seeds set to the held-out seeds (the trial seeds without a hold-out), so
    that running it reproduces the held-out evaluation."""
    tune = outcome.tune
    seeds = tune.holdout or tune.seeds
    _, opts = spec_of(settings)
    opts = replace(opts, seeds=len(seeds), seed=seeds[0])
    tuned = ", ".join(f"{k} = {_show(v)}" for k, v in outcome.best_params.items())
    head = [f"# neolane tune: best of study {tune.name!r} (trial {outcome.best_number} of "
            f"{outcome.n_trials}), {tune.objective.direction} {tune.objective.label}",
            f"# tuned: {tuned}",
            f"# trial seeds {tune.seeds[0]}..{tune.seeds[-1]}: {outcome.train['best'].text()}"]
    if tune.holdout:
        head.append(f"# held-out seeds {seeds[0]}..{seeds[-1]} (seed, seeds below): "
                    f"{outcome.holdout['best'].text()}")
    return "\n".join(head) + "\n" + dump_toml(spec, opts, version)


def _show(value) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _trials_csv(study, tune: TuneFile, path: Path) -> Path:
    """One row per trial: number, state, each parameter, objective and its 95% interval on
    the trial seeds, error."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        values = t.user_attrs.get(VALUES_ATTR)
        s = Summary.of(tune.objective.per_seed(values)) if values else None
        rows.append([t.number, t.state.name.lower(),
                     *(t.params.get(p.name, "") for p in tune.params),
                     "" if t.value is None else t.value,
                     "" if s is None else s.low, "" if s is None else s.high,
                     t.user_attrs.get(ERROR_ATTR, "interrupted"
                                      if t.state.name == "FAIL" else "")])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["trial", "state", *(p.name for p in tune.params), "objective",
                    "objective_low", "objective_high", "note"])
        w.writerows(rows)
    return path


def _holdout_json(outcome: Outcome, held: dict, path: Path) -> Path:
    tune = outcome.tune

    def plain(s: Summary) -> dict:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in vars(s).items()}

    data = {"study": tune.name, "objective": {"weights": tune.objective.weights,
                                             "direction": tune.objective.direction},
            "best_trial": outcome.best_number, "best_params": outcome.best_params,
            "trial_seeds": [tune.seeds[0], len(tune.seeds)],
            "holdout_seeds": [tune.holdout[0], len(tune.holdout)],
            "configs": {n: {"settings": tune.settings(outcome.best_params) if n == "best"
                            else {**tune.base, **tune.baselines[n]},
                            "trial_seeds": plain(outcome.train[n]),
                            "holdout_seeds": plain(outcome.holdout[n]),
                            "per_seed": [None if math.isnan(v) else v for v in held[n].tolist()]}
                        for n in held},
            "gains": {n: plain(s) for n, s in outcome.gains.items()}}
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return path


def report(outcome: Outcome) -> str:
    """The outcome as text: the best settings and each configuration's objective on the
    trial and held-out seeds, with the paired held-out gain of the best."""
    tune = outcome.tune
    lines = [f"study {tune.name}: {outcome.n_trials} trials ({outcome.ran} run now), "
             f"{len(tune.seeds)} paired seeds each ({tune.seeds[0]}..{tune.seeds[-1]}); "
             f"{tune.objective.direction} {tune.objective.label}",
             f"best: trial {outcome.best_number}: " + ", ".join(
                 f"{k} = {_show(v)}" for k, v in outcome.best_params.items())]
    values = tune.base_values()
    head = ["config", "trial seeds"]
    if tune.holdout:
        head += [f"held-out seeds ({tune.holdout[0]}..{tune.holdout[-1]})",
                 "best - config (held-out, paired)"]
    rows = [head]
    for n in outcome.train:
        row = [n, outcome.train[n].text()]
        if tune.holdout:
            row += [outcome.holdout[n].text(), outcome.gains[n].text() if n in outcome.gains
                    else ""]
        rows.append(row)
    widths = [max(len(r[j]) for r in rows) for j in range(len(head))]
    lines.append("objective: mean [95% CI]")
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.append("base values: " + ", ".join(f"{k} = {_show(v)}" for k, v in values.items()))
    lines += [f"wrote {p}" for p in outcome.files]
    return "\n".join(lines)


def run_tune(path: str, out: Path, jobs: int | None = None, progress: bool = False) -> Outcome:
    """``neolane tune TUNE.toml``: read and check the file, run (or continue) the study in
    OUT/NAME.db, evaluate on the held-out seeds, write the outputs."""
    from neolane.runs.executor import check_jobs
    from neolane.tuning.tune_file import read_tune

    tune = read_tune(path)
    check_jobs(jobs)
    if out.exists() and not out.is_dir():
        raise OutputError(f"out: {out} is not a directory")
    if jobs is not None:
        import numba

        numba.set_num_threads(jobs)
    study, ran = optimise(tune, out / f"{tune.name}.db", progress=progress)
    return conclude(tune, study, out, ran, progress=progress)
