"""Tune files (``neolane tune TUNE.toml``): what to tune, on which base, towards which
objective, over which seeds; every field checked before anything is simulated (one-line
ParamError naming the field, exit code 2).

A tune file::

    name = "stopped-1400"     # the study: OUT/NAME.db (Optuna's SQLite storage) and outputs
    trials = 60               # trials of the study in all (a rerun continues to this many)
    runs = 20                 # seeds per trial, seed .. seed + runs - 1, the same for every trial
    seed = 0
    holdout = 100             # held-out seeds for the final evaluation (disjoint; 0: none)
    holdout_seed = 100000     # default: seed + runs
    batch = 4                 # trials simulated together in one engine call
    sampler_seed = 0          # seed of the TPE sampler

    [objective]
    metric = "avg_speed_all"  # any key of neolane.metrics.metric_names(), or
    # weights = { avg_speed_all = 1.0, failure_rate_cav = -10.0 }   a weighted sum
    direction = "maximize"    # or "minimize"

    [base]                    # as a sweep file's [base]: run options and any parameter
    scenario = "discretionary"
    model = "neo"

    [params]                  # the settings tuned: names as in [base]
    lambda_d = { low = 1.0, high = 1000.0, log = true }
    lambda_p = { low = 0.0, high = 2.0 }
    "lc.cooldown" = { low = 0.0, high = 10.0, step = 0.5 }
    model = { choices = ["neo", "altruistic-mobil"] }

    [baselines.paper]         # settings over [base] compared with the best on held-out
                              # seeds (default: one baseline "base", the base itself)

A parameter is a range ``low``/``high`` (both inside the setting's declared range), with
``log`` (log-uniform), ``step`` (a grid low, low + step, ...) or ``int`` (whole numbers
only; integer settings always are), or a list of ``choices`` (any setting, strings and
booleans included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from neolane.runs.grid import SWEEP_NAME, resolve_point
from neolane.settings import BY_ALIAS, BY_KEY, SECTIONS, ParamError, RunSpec, Setting
from neolane.settings.resolve import SWEEP_OPTIONS, load_toml
from neolane.settings.run import MAX_SEED

TUNE_FIELDS = ("name", "trials", "runs", "seed", "holdout", "holdout_seed", "batch",
               "sampler_seed", "objective", "base", "params", "baselines")
PARAM_FIELDS = ("low", "high", "log", "step", "int", "choices")
OBJECTIVE_FIELDS = ("metric", "weights", "direction")
DIRECTIONS = ("maximize", "minimize")
MAX_TRIALS = 100_000
MAX_RUNS = 100_000
"""Most seeds per trial and held-out seeds."""
MAX_BATCH = 256

DEFINITION_ATTR = "neolane_definition"
"""Study user attribute: TuneFile.definition of the study."""
ERROR_ATTR = "error"
VALUES_ATTR = "seed_values"
"""Trial user attributes: why its settings or objective were invalid (a failed trial
without it was cut off by an interruption), and its per-seed metric values."""


@dataclass(frozen=True)
class Param:
    """One tuned setting. name: as written in the file (``lambda_d``, ``lc.x_safe``);
    setting: its schema declaration; low/high: the range (None with choices); log: sampled
    log-uniformly; step: grid spacing (None: continuous); integer: whole numbers only;
    choices: the allowed values (empty for a range)."""

    name: str
    setting: Setting
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    integer: bool = False
    choices: tuple = ()

    def describe(self) -> dict:
        """The parameter as plain data (the study's identity and the outputs)."""
        return {"name": self.name, "key": self.setting.key, "low": self.low, "high": self.high,
                "log": self.log, "step": self.step, "int": self.integer,
                "choices": list(self.choices)}


@dataclass(frozen=True)
class Objective:
    """weights: metric -> weight (one metric: weight 1); direction: maximize or minimize.
    The objective of a set of runs is sum(weight * mean over seeds of the metric), the mean
    taken over the seeds where the metric is defined (as ``neolane run`` summarises)."""

    weights: dict
    direction: str

    @property
    def label(self) -> str:
        """The objective in words, with its unit where it has one."""
        from neolane.metrics import UNITS

        if list(self.weights.values()) == [1.0]:
            metric = next(iter(self.weights))
            unit = UNITS.get(metric.removesuffix("_all").removesuffix("_human")
                             .removesuffix("_cav"), "")
            return f"{metric} [{unit}]" if unit else metric
        return " + ".join(f"{w:g} * {m}" for m, w in self.weights.items())

    def per_seed(self, values: dict):
        """The weighted sum seed by seed of per-seed metric values (metric -> values; NaN
        where a metric is undefined)."""
        return sum(w * np.asarray(values[m], dtype=float) for m, w in self.weights.items())


@dataclass(frozen=True)
class TuneFile:
    """A checked tune file (see the module docstring). seeds / holdout: the trial seeds and
    the held-out seeds; base: the raw [base] table; baselines: name -> settings over base."""

    name: str
    trials: int
    seeds: list
    holdout: list
    batch: int
    sampler_seed: int
    objective: Objective
    base: dict
    params: tuple
    baselines: dict

    def settings(self, values: dict) -> dict:
        """The sweep-point settings of a trial: the base with the tuned values over it."""
        return {**self.base, **values}

    def base_values(self) -> dict:
        """Each tuned parameter's value in the base (what the baseline uses)."""
        spec, labels = resolve_point(self.base)
        return {p.name: value_of(spec, labels, p.setting) for p in self.params}

    def definition(self) -> dict:
        """What makes the study's trials comparable (stored with the study; a rerun with
        another definition is refused): the resolved base, the parameters, the objective,
        the trial seeds and the sampler seed. trials, batch, holdout and baselines may change
        between reruns."""
        spec, labels = resolve_point(self.base)
        return {"base": {"labels": labels, "spec": spec.to_dict()},
                "params": [p.describe() for p in self.params],
                "objective": {"weights": self.objective.weights,
                              "direction": self.objective.direction},
                "seeds": [self.seeds[0], len(self.seeds)],
                "sampler_seed": self.sampler_seed}


def value_of(spec: RunSpec, labels: dict, s: Setting):
    """A setting's value in a resolved sweep point (run options from its labels)."""
    if s.section == "run":
        return labels[s.name]
    return getattr(getattr(spec, s.section), s.name)


def read_tune(path: str) -> TuneFile:
    """A tune file, checked: known fields, seeds in range and held-out seeds disjoint from
    the trial seeds, the objective's metrics, each parameter's range or choices inside its
    setting's declared range, and the base, every baseline and every parameter bound
    resolving on the base (checks across fields included)."""
    raw = load_toml(path, "tune")
    _known(raw, TUNE_FIELDS, "")
    name = raw.get("name", "tune")
    if not isinstance(name, str) or not SWEEP_NAME.fullmatch(name):
        raise ParamError("name: must be a plain file name (letters, digits, '_', '.', '-', "
                         f"starting with a letter or digit, at most 100), got {name!r}")
    trials = _integer(raw, "trials", 50, 1, MAX_TRIALS)
    runs = _integer(raw, "runs", 10, 1, MAX_RUNS)
    first = _integer(raw, "seed", 0, 0, MAX_SEED - runs)
    seeds = list(range(first, first + runs))
    n_hold = _integer(raw, "holdout", 0, 0, MAX_RUNS)
    hold_first = _integer(raw, "holdout_seed", first + runs, 0, MAX_SEED - n_hold)
    if n_hold and hold_first < first + runs and first < hold_first + n_hold:
        raise ParamError(f"holdout_seed: the held-out seeds {hold_first}..{hold_first + n_hold - 1}"
                         f" must not overlap the trial seeds {first}..{first + runs - 1}")
    batch = _integer(raw, "batch", 1, 1, MAX_BATCH)
    sampler_seed = _integer(raw, "sampler_seed", 0, 0, 2 ** 32 - 1)
    base = _table(raw, "base")
    try:
        resolve_point(base)
    except ParamError as e:
        raise ParamError(f"base: {e}") from None
    objective = _objective(_table(raw, "objective"))
    params = _params(_table(raw, "params"), base)
    baselines = {}
    for bname, settings in (_table(raw, "baselines") or {"base": {}}).items():
        if not isinstance(settings, dict):
            raise ParamError(f"baselines.{bname}: must be a table of settings, got {settings!r}")
        if not SWEEP_NAME.fullmatch(bname) or bname == "best":
            raise ParamError(f"baselines.{bname}: a name of letters, digits, '_', '.', '-' "
                             "other than 'best'")
        try:
            resolve_point({**base, **settings})
        except ParamError as e:
            raise ParamError(f"baselines.{bname}: {e}") from None
        baselines[bname] = settings
    return TuneFile(name, trials, seeds, list(range(hold_first, hold_first + n_hold)), batch,
                    sampler_seed, objective, base, params, baselines)


def _known(table: dict, fields: tuple, where: str) -> None:
    for key in table:
        if key not in fields:
            raise ParamError(f"{where}{key}: unknown field (allowed: "
                             f"{', '.join(sorted(fields))})")


def _integer(raw: dict, key: str, default: int, lo: int, hi: int) -> int:
    value = raw.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ParamError(f"{key}: must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def _table(raw: dict, key: str) -> dict:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise ParamError(f"{key}: must be a table, got {value!r}")
    return value


def _objective(raw: dict) -> Objective:
    from neolane.metrics import metric_names

    _known(raw, OBJECTIVE_FIELDS, "objective.")
    names = metric_names()
    direction = raw.get("direction")
    if direction not in DIRECTIONS:
        raise ParamError(f"objective.direction: must be one of {', '.join(DIRECTIONS)}, "
                         f"got {direction!r}")
    if ("metric" in raw) == ("weights" in raw):
        raise ParamError("objective: give exactly one of metric (one metric) or weights "
                         "(a weighted sum of metrics)")
    weights = {raw["metric"]: 1.0} if "metric" in raw else raw["weights"]
    where = "objective.metric" if "metric" in raw else "objective.weights"
    if not isinstance(weights, dict) or not weights:
        raise ParamError(f"{where}: must be a table metric = weight, got {weights!r}")
    for metric, w in weights.items():
        if metric not in names:
            raise ParamError(f"{where}: must be a metric of neolane.metrics.metric_names() "
                             f"({', '.join(names)}), got {metric!r}")
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) \
                or w == 0:
            raise ParamError(f"objective.weights.{metric}: must be a finite non-zero number, "
                             f"got {w!r}")
    return Objective({m: float(w) for m, w in weights.items()}, direction)


def _params(raw: dict, base: dict) -> tuple:
    flat = {}
    for name, value in raw.items():
        if name in SECTIONS and isinstance(value, dict) \
                and all(isinstance(v, dict) for v in value.values()):
            flat.update({f"{name}.{k}": v for k, v in value.items()})
        else:
            flat[name] = value
    if not flat:
        raise ParamError("params: name at least one setting to tune, e.g. "
                         "lambda_d = { low = 1.0, high = 1000.0, log = true }")
    params, keys = [], {}
    for name, table in flat.items():
        p = _param(name, table)
        if p.setting.key in keys:
            raise ParamError(f"params.{name}: the same setting as params.{keys[p.setting.key]}")
        keys[p.setting.key] = name
        for bound in (p.choices or (p.low, p.high)):
            try:
                resolve_point({**base, name: bound})
            except ParamError as e:
                raise ParamError(f"params.{name} = {bound!r} on the base: {e}") from None
        params.append(p)
    return tuple(params)


def _setting(name: str) -> Setting:
    s = BY_ALIAS.get(name) or BY_KEY.get(name)
    if s is None or (s.section == "run" and s.name not in SWEEP_OPTIONS):
        names = [n for n, a in BY_ALIAS.items() if a.section != "run"] + list(SWEEP_OPTIONS)
        raise ParamError(f"params.{name}: unknown setting (allowed: {', '.join(names)}, or "
                         "section.name of docs/settings.md)")
    return s


def _param(name: str, table) -> Param:
    where = f"params.{name}"
    if not isinstance(table, dict):
        raise ParamError(f"{where}: must be a table such as {{ low = 0.0, high = 1.0 }} or "
                         f"{{ choices = [...] }}, got {table!r}")
    _known(table, PARAM_FIELDS, f"{where}.")
    s = _setting(name)
    if "choices" in table:
        extra = [k for k in table if k != "choices"]
        if extra:
            raise ParamError(f"{where}.{extra[0]}: not allowed with choices")
        choices = table["choices"]
        if not isinstance(choices, list) or not choices:
            raise ParamError(f"{where}.choices: must be a non-empty list, got {choices!r}")
        checked = tuple(s.check(c, f"{where}.choices") for c in choices)
        if len(set(checked)) != len(checked):
            raise ParamError(f"{where}.choices: must not repeat a value, got {choices!r}")
        return Param(name, s, choices=checked)
    if s.type not in (int, float):
        raise ParamError(f"{where}: {s.type.__name__} setting: give its choices "
                         f"({s.allowed()})")
    for key in ("low", "high"):
        if key not in table:
            raise ParamError(f"{where}.{key}: required (or give choices)")
    low, high = (s.check(table[k], f"{where}.{k}") for k in ("low", "high"))
    if low is None or high is None:
        raise ParamError(f"{where}: low and high must be numbers")
    if not low < high:
        raise ParamError(f"{where}: low must be below high, got low = {low!r}, high = {high!r}")
    if not math.isfinite(high - low):
        raise ParamError(f"{where}: low and high must be finite, got {low!r}, {high!r}")
    log, integer = table.get("log", False), table.get("int", s.type is int)
    for key, flag in (("log", log), ("int", integer)):
        if not isinstance(flag, bool):
            raise ParamError(f"{where}.{key}: must be true or false, got {flag!r}")
    if s.type is int and not integer:
        raise ParamError(f"{where}.int: {s.key} is an integer setting")
    if log and low <= 0:
        raise ParamError(f"{where}.low: must be > 0 with log = true, got {low!r}")
    if integer and not (float(low).is_integer() and float(high).is_integer()):
        raise ParamError(f"{where}: low and high must be whole numbers with int = true")
    step = table.get("step")
    if step is not None:
        if log:
            raise ParamError(f"{where}.step: not allowed with log = true")
        ok = isinstance(step, (int, float)) and not isinstance(step, bool) \
            and 0 < step <= high - low and (not integer or float(step).is_integer())
        if not ok:
            kind = "a whole number" if integer else "a number"
            raise ParamError(f"{where}.step: must be {kind} in (0, high - low = "
                             f"{high - low:g}], got {step!r}")
    if integer:
        low, high = int(low), int(high)
        step = int(step) if step is not None else None
    else:
        low, high = float(low), float(high)
        step = float(step) if step is not None else None
    return Param(name, s, low, high, log, step, integer)
