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

from neolane.experiments.grid import Run, expand, unique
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

def _rows(table: dict) -> list[dict]:
    names = list(table)
    return [dict(zip(names, vals)) for vals in zip(*(table[n] for n in names))]


def _group(row):
    return (row["model"], row["lambda_p"], row["sigma_x"], row["sigma_v"], row["scenario"])


def _is(row, model):
    return row["model"] == model["model"] and row["lambda_p"] == model.get("lambda_p", 0.0)


class Results:
    """The stored runs, indexed for the paired comparisons of the figures."""

    def __init__(self, table: dict):
        self.rows = _rows(table)
        self.base = {}
        self.groups = {}
        for r in self.rows:
            self.groups.setdefault(_group(r), []).append(r)
            if _is(r, BASELINE):
                self.base[(r["scenario"], r["incident"], r["inflow"], r["penetration"],
                           r["seed"])] = r

    def select(self, model, **where) -> list[dict]:
        """Runs of a model matching ``where`` (noise-free unless sigma_x/sigma_v given)."""
        where.setdefault("sigma_x", 0.0)
        where.setdefault("sigma_v", 0.0)
        out = []
        for key, rows in self.groups.items():
            if key[:2] != (model["model"], model.get("lambda_p", 0.0)):
                continue
            if key[2] != where["sigma_x"] or key[3] != where["sigma_v"]:
                continue
            if "scenario" in where and key[4] != where["scenario"]:
                continue
            out += [r for r in rows if all(r[k] == v for k, v in where.items())]
        return out

    def gains(self, model, metric: str, **where) -> dict:
        """Paired gain [%] of ``metric`` over the baseline: mean, low, high, n (seeds).

        Each seed's gains are first averaged over the strata the point pools (inflows,
        incidents, penetrations): runs of one seed share their random inputs across
        strata, so the independent replicates are the seeds, not the runs.
        """
        per_seed = {}
        for r in self.select(model, **where):
            b = self.base.get((r["scenario"], r["incident"], r["inflow"], r["penetration"],
                               r["seed"]))
            if b is not None and r[metric] is not None and b[metric]:
                per_seed.setdefault(r["seed"], []).append(
                    100.0 * (r[metric] - b[metric]) / b[metric])
        return _over_seeds({s: sum(v) / len(v) for s, v in per_seed.items()})

    def level(self, model, metric: str, **where) -> dict:
        """Mean and 95% interval of a metric: per-seed means over the pooled strata, then
        the t-interval over seeds."""
        per_seed = {}
        for r in self.select(model, **where):
            if r[metric] is not None:
                per_seed.setdefault(r["seed"], []).append(r[metric])
        return _over_seeds({s: sum(v) / len(v) for s, v in per_seed.items()})

    def failure_rate(self, model, group: str, **where) -> dict:
        """Off-ramp failure rate of a vehicle group ('all', 'human', 'cav'): the ratio of
        sums failures / (failures + ramp exits) over every pooled run (each routed vehicle
        weighs the same), with the Wilson interval at the effective size of the counts
        clustered by seed (neolane.stats.pooled_proportion); n: seeds with routed
        vehicles resolved."""
        fails, done = {}, {}
        for r in self.select(model, **where):
            f, e = r[f"failures_{group}"], r[f"exited_ramp_{group}"]
            fails[r["seed"]] = fails.get(r["seed"], 0.0) + f
            done[r["seed"]] = done.get(r["seed"], 0.0) + f + e
        return pooled_proportion([fails[s] for s in fails], [done[s] for s in fails])._asdict()


def _over_seeds(values: dict) -> dict:
    mean, low, high, n = mean_ci(list(values.values()))
    return {"mean": mean, "low": low, "high": high, "n": n}
