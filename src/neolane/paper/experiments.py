"""The paper's four experiments ("Numerical Results") as sweeps, and the numbers behind
each figure: paired gains over the human-only baseline with 95% confidence intervals.

Baseline: every vehicle drives the human model (``model = "human"``) with the same seed,
hence the same arrivals, lanes, routes and noise (common random numbers), and the same
penetration, so the vehicles labelled CAV are the same vehicles in both runs. A gain is
the paired difference 100 (v_model - v_baseline) / v_baseline [%] per seed; its interval
is the t-interval over seeds: where the paper averages over inflows / incidents /
penetrations, each seed's gains are averaged over those strata first (the strata of one
seed share its random inputs, so seeds, not runs, are the independent replicates).
Pairing is valid because both runs of a pair share every random input; the runs diverge
only through the models' different lane changes. Failure rates are ratios of sums over the
pooled runs (failures / (failures + ramp exits)), never means of per-run ratios, with the
Wilson interval of the counts clustered by seed (docs/model.md, "Statistics").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from neolane.runs.grid import Run, expand, unique
from neolane.metrics import mean_ci
from neolane.stats import pooled_proportion

INFLOWS = (800.0, 1000.0, 1200.0, 1400.0)
PENETRATIONS = (0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)
INCIDENTS = ("stopped", "slow")
SIGMA_X = (0.0, 50.0, 250.0)
SIGMA_V = (0.0, 1.0, 5.0)
BASE_PENETRATION = 0.2
CAV_MODELS = {
    "Altruistic MOBIL": {"model": "altruistic-mobil", "lambda_p": 1.0},
    "NEO (λp = 0)": {"model": "neo", "lambda_p": 0.0},
    "NEO (λp = 1)": {"model": "neo", "lambda_p": 1.0},
}
BASELINE = {"model": "human", "lambda_p": 0.0}
MANDATORY_NEO = {"model": "neo", "lambda_p": 0.0}


@dataclass(frozen=True)
class Design:
    """The values an experiment's grid runs over: inflows [veh/h/lane], penetration rates,
    incidents, the broadcast-noise pairs (sigma_x [m], sigma_v [m/s]) of the detection
    experiment, and the horizon. FULL is the paper's; the ablation and sensitivity studies run the
    same experiments on a smaller design that holds every value their verdicts read."""

    inflows: tuple = INFLOWS
    penetrations: tuple = PENETRATIONS
    incidents: tuple = INCIDENTS
    noise: tuple = tuple(itertools.product(SIGMA_X, SIGMA_V))
    horizon: float | None = None
    """Simulated time of every run [s] (None: the scenario's, 1200 s; shorter for tests)."""

    @property
    def worst_noise(self) -> tuple[float, float]:
        """The largest (sigma_x, sigma_v) of the design."""
        return max(sx for sx, _ in self.noise), max(sv for _, sv in self.noise)


FULL = Design()


def _disc(incident, inflow, pen, model, sx=0.0, sv=0.0):
    return {"scenario": "discretionary", "incident": incident, "inflow": inflow,
            "penetration": pen, **model, "sigma_x": sx, "sigma_v": sv}


def _mand(inflow, pen, model, sx=0.0, sv=0.0):
    return {"scenario": "mandatory", "inflow": inflow, "penetration": pen, **model,
            "sigma_x": sx, "sigma_v": sv}


def _params(d: Design) -> list[dict]:
    """Fig. 1: the CAV models at penetration 0.2, both incidents, every inflow."""
    return [_disc(inc, q, BASE_PENETRATION, m) for inc in d.incidents for q in d.inflows
            for m in (BASELINE, *CAV_MODELS.values())]


def _penetration(d: Design) -> list[dict]:
    """Fig. 2: the CAV models over the penetration rates."""
    return [_disc(inc, q, p, m) for inc in d.incidents for q in d.inflows
            for p in d.penetrations for m in (BASELINE, *CAV_MODELS.values())]


def _mandatory(d: Design) -> list[dict]:
    """Fig. 3: NEO (lambda_p = 0) against humans in the off-ramp task, and the reference
    without the slow vehicle (humans only): the failures the incident does not cause."""
    reference = [{**_mand(q, BASE_PENETRATION, BASELINE), "incident": "none"}
                 for q in d.inflows]
    return [_mand(q, p, m) for q in d.inflows for p in d.penetrations
            for m in (BASELINE, MANDATORY_NEO)] + reference


def _detection(d: Design) -> list[dict]:
    """Fig. 4: NEO under broadcast noise (sigma_x, sigma_v) in both tasks."""
    neo = CAV_MODELS["NEO (λp = 1)"]
    out = []
    for sx, sv in d.noise:
        for q in d.inflows:
            for inc in d.incidents:
                out.append(_disc(inc, q, BASE_PENETRATION, neo, sx, sv))
            out.append(_mand(q, BASE_PENETRATION, MANDATORY_NEO, sx, sv))
    for q in d.inflows:  # baselines: noise does not touch human drivers
        for inc in d.incidents:
            out.append(_disc(inc, q, BASE_PENETRATION, BASELINE))
        out.append(_mand(q, BASE_PENETRATION, BASELINE))
    return out


EXPERIMENTS = {"params": _params, "penetration": _penetration, "mandatory": _mandatory,
               "detection": _detection}
"""The paper's experiments (Numerical Results): name -> the settings of its points."""


def points(experiment: str, design: Design = FULL) -> list[dict]:
    """Settings of every point of an experiment (baselines included)."""
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment: must be one of {', '.join(EXPERIMENTS)}")
    pts = EXPERIMENTS[experiment](design)
    return pts if design.horizon is None else [{**p, "horizon": design.horizon} for p in pts]


def runs(experiments=tuple(EXPERIMENTS), n_runs: int = 100, horizon: float | None = None,
         preset: str = "paper", design: Design = FULL) -> list[Run]:
    """Every run of the given experiments under a preset (settings/presets), seeds
    0..n_runs-1, without duplicates; each point is resolved once (its runs share its
    spec)."""
    seeds = list(range(n_runs))
    out = []
    for e in experiments:
        for pt in points(e, design):
            pt = {**pt, "preset": preset}
            if horizon is not None:
                pt = {**pt, "horizon": horizon}
            out += expand(pt, {}, seeds)
    return unique(out)


# --- analysis -----------------------------------------------------------------------------

GROUP = ("model", "lambda_p", "sigma_x", "sigma_v", "scenario")
"""Columns of a group of runs: a model under a broadcast noise in a scenario."""
PAIR = ("scenario", "incident", "inflow", "penetration", "seed")
"""Columns a run shares with its baseline run."""
READ = (*dict.fromkeys(GROUP + PAIR), *(f"avg_speed_{g}" for g in ("all", "human", "cav")),
        *(f"{m}_{g}" for m in ("failures", "exited_ramp") for g in ("all", "human", "cav")))
"""Columns a Results reads when made (those of the figures and findings, where the table
has them); any other column is read when a selection first names it."""


class Results:
    """The stored runs, indexed for the paired comparisons of the figures.

    ``table``: column -> values of every run (a Store.table, whose columns are read from the
    store as needed, or a dict of lists; None or NaN is a missing value). A point's runs are
    taken by group (GROUP, in the order the groups first appear), then in the table's order:
    the order each seed's values are summed in."""

    def __init__(self, table):
        self._table = table
        self._cols = {}
        self._load([n for n in READ if n in table])
        groups = {}
        for i, g in enumerate(zip(*(self._col(c).tolist() for c in GROUP))):
            groups.setdefault(g, []).append(i)
        self._groups = {g: np.array(ix, dtype=np.int64) for g, ix in groups.items()}
        pairs = list(zip(*(self._col(c).tolist() for c in PAIR)))
        is_base = (self._col("model") == BASELINE["model"]) & \
            (self._col("lambda_p") == BASELINE["lambda_p"])
        base = {}
        for i in np.flatnonzero(is_base).tolist():  # the last of equal pairs, as stored
            base[pairs[i]] = i
        self._base = np.array([base.get(p, -1) for p in pairs], dtype=np.int64)

    def __len__(self) -> int:
        """Number of runs."""
        return len(self._base)

    def _load(self, names) -> None:
        missing = [n for n in names if n not in self._cols]
        if not missing:
            return
        if hasattr(self._table, "arrays"):  # a Store.table: the columns in one query
            self._cols.update(self._table.arrays(missing))
        else:
            self._cols.update({n: _array(self._table[n]) for n in missing})

    def _col(self, name: str) -> np.ndarray:
        self._load([name])
        return self._cols[name]

    def _runs(self, model, where: dict) -> np.ndarray:
        """Indices of the runs of a model matching ``where`` (noise-free unless sigma_x /
        sigma_v given), in summation order (see Results)."""
        where = {"sigma_x": 0.0, "sigma_v": 0.0, **where}
        head = (model["model"], model.get("lambda_p", 0.0), where["sigma_x"], where["sigma_v"])
        parts = [ix for g, ix in self._groups.items()
                 if g[:4] == head and ("scenario" not in where or g[4] == where["scenario"])]
        if not parts:
            return np.empty(0, dtype=np.int64)
        idx = np.concatenate(parts)
        keep = np.ones(len(idx), dtype=bool)
        for k, v in where.items():
            keep &= self._col(k)[idx] == v
        return idx[keep]

    def gains(self, model, metric: str, **where) -> dict:
        """Paired gain [%] of ``metric`` over the baseline: mean, low, high, n (seeds).

        Each seed's gains are first averaged over the strata the point pools (inflows,
        incidents, penetrations): runs of one seed share their random inputs across
        strata, so the independent replicates are the seeds, not the runs.
        """
        idx = self._runs(model, where)
        values, base = self._col(metric), self._base[idx]
        v = values[idx]
        b = np.where(base >= 0, values[base], np.nan)
        ok = ~np.isnan(v) & ~np.isnan(b) & (b != 0.0)
        gain = 100.0 * (v[ok] - b[ok]) / b[ok]
        return _over_seeds(_seed_means(self._col("seed")[idx][ok], gain))

    def level(self, model, metric: str, **where) -> dict:
        """Mean and 95% interval of a metric: per-seed means over the pooled strata, then
        the t-interval over seeds."""
        idx = self._runs(model, where)
        v = self._col(metric)[idx]
        ok = ~np.isnan(v)
        return _over_seeds(_seed_means(self._col("seed")[idx][ok], v[ok]))

    def failure_rate(self, model, group: str, **where) -> dict:
        """Off-ramp failure rate of a vehicle group ('all', 'human', 'cav'): the ratio of
        sums failures / (failures + ramp exits) over every pooled run (each routed vehicle
        weighs the same), with the Wilson interval at the effective size of the counts
        clustered by seed (neolane.stats.pooled_proportion); n: seeds with routed
        vehicles resolved."""
        idx = self._runs(model, where)
        f = self._col(f"failures_{group}")[idx]
        e = self._col(f"exited_ramp_{group}")[idx]
        seed, order = _seeds(self._col("seed")[idx])
        fails = np.bincount(seed, weights=f, minlength=len(order))
        # each seed's failures + ramp exits summed run by run, failures first
        done = np.bincount(np.repeat(seed, 2), weights=np.column_stack([f, e]).ravel(),
                           minlength=len(order))
        return pooled_proportion(fails[order], done[order])._asdict()


def _array(values) -> np.ndarray:
    """A column of a dict table as an array: numbers as floats (None: NaN)."""
    a = np.asarray(values)
    if a.dtype == object:
        try:
            return np.array(values, dtype=np.float64)
        except (TypeError, ValueError):  # strings
            return a
    return a


def _seeds(seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each value's seed as an index, and the seeds' indices in order of first appearance."""
    _, first, inverse = np.unique(seeds, return_index=True, return_inverse=True)
    return inverse.ravel(), np.argsort(first)


def _seed_means(seeds: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Each seed's mean of ``values`` (summed in their order), seeds in order of first
    appearance."""
    seed, order = _seeds(seeds)
    sums = np.bincount(seed, weights=values, minlength=len(order))
    return (sums / np.bincount(seed, minlength=len(order)))[order]


def _over_seeds(values: np.ndarray) -> dict:
    mean, low, high, n = mean_ci(values)
    return {"mean": mean, "low": low, "high": high, "n": n}
