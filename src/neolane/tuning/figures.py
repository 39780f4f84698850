"""Figures of a tuning study (PNG): the optimisation history and the parameters'
importance with the objective against each parameter. Okabe-Ito colours (colour-blind
safe), every axis with its unit."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from neolane.tuning.tune_file import VALUES_ATTR, TuneFile

OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
             "#000000")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _complete(study) -> list:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def _interval(trial, tune: TuneFile) -> tuple[float, float]:
    """The 95% t-interval of a trial's objective over its seeds (NaN for one seed)."""
    from neolane.metrics import mean_ci

    _, low, high, _ = mean_ci(tune.objective.per_seed(trial.user_attrs[VALUES_ATTR]))
    return low, high


def _param_label(p) -> str:
    unit = p.setting.unit or "-"
    return f"{p.name} [{unit}]"


def history(study, tune: TuneFile, baselines: dict, path: Path) -> Path:
    """Objective of every complete trial (mean over its paired seeds, 95% interval), the
    best so far, and each baseline on the same seeds."""
    plt = _plt()
    trials = _complete(study)
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    xs = [t.number for t in trials]
    ys = [t.value for t in trials]
    ci = [_interval(t, tune) for t in trials]
    lo = [y - c[0] if math.isfinite(c[0]) else 0.0 for y, c in zip(ys, ci)]
    hi = [c[1] - y if math.isfinite(c[1]) else 0.0 for y, c in zip(ys, ci)]
    ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", ms=4, capsize=2, color=OKABE_ITO[0],
                ecolor="#9ecae1", label="trial (mean, 95% CI over seeds)")
    pick = np.maximum.accumulate if tune.objective.direction == "maximize" \
        else np.minimum.accumulate
    if ys:
        ax.step(xs, pick(np.array(ys)), where="post", color=OKABE_ITO[1], lw=2,
                label="best so far")
    for (name, value), color in zip(baselines.items(), OKABE_ITO[2:]):
        ax.axhline(value, ls="--", color=color, lw=1.5, label=f"baseline {name!r}")
    ax.set_xlabel("trial number")
    ax.set_ylabel(tune.objective.label)
    ax.set_title(f"{tune.name}: {tune.objective.direction} {tune.objective.label}\n"
                 f"mean over {len(tune.seeds)} paired seeds per trial "
                 f"({len(trials)} complete trials)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def importances(study, tune: TuneFile) -> dict | None:
    """PED-ANOVA importance of each parameter (sums to 1; no scikit-learn needed), or None
    with one parameter or too few trials."""
    import optuna

    if len(tune.params) < 2 or len(_complete(study)) < 4:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
    except (ValueError, RuntimeError, ZeroDivisionError):
        return None


def importance(study, tune: TuneFile, path: Path) -> Path:
    """Left: the parameters' importance (PED-ANOVA); then the objective of every complete
    trial against each parameter, coloured by trial number, the best starred and the base
    value marked."""
    plt = _plt()
    trials = _complete(study)
    n = len(tune.params)
    fig, axes = plt.subplots(1, n + 1, figsize=(4.5 * (n + 1), 4.2), squeeze=False,
                             layout="constrained")
    axes = axes[0]
    imp = importances(study, tune)
    ax = axes[0]
    if imp:
        names = list(imp)[::-1]
        ax.barh(names, [imp[k] for k in names], color=OKABE_ITO[0])
        ax.set_xlim(0, 1)
        ax.set_xlabel("importance (PED-ANOVA, sums to 1) [-]")
    else:
        ax.text(0.5, 0.5, "importance needs two or more\nparameters and four trials",
                ha="center", va="center", transform=ax.transAxes)
        ax.set_xticks([])
        ax.set_yticks([])
    ax.set_title("parameter importance", fontsize=10)
    best = min(trials, key=lambda t: -t.value if tune.objective.direction == "maximize"
               else t.value) if trials else None
    base = tune.base_values()
    for ax, p in zip(axes[1:], tune.params):
        x = [t.params[p.name] for t in trials]
        y = [t.value for t in trials]
        if p.choices:
            labels = [str(c) for c in p.choices]
            x = [labels.index(str(v)) for v in x]
            ax.set_xticks(range(len(labels)), labels)
        sc = ax.scatter(x, y, c=[t.number for t in trials], cmap="viridis", s=18)
        if best is not None:
            bx = best.params[p.name]
            bx = [str(c) for c in p.choices].index(str(bx)) if p.choices else bx
            ax.scatter([bx], [best.value], marker="*", s=200, color=OKABE_ITO[1],
                       edgecolor="k", zorder=3, label=f"best (trial {best.number})")
        if not p.choices and base[p.name] is not None and p.low <= base[p.name] <= p.high:
            ax.axvline(base[p.name], ls="--", color=OKABE_ITO[2],
                       label=f"base value {base[p.name]:g}")
        if p.log:
            ax.set_xscale("log")
        ax.set_xlabel(_param_label(p))
        ax.set_ylabel(tune.objective.label)
        ax.set_title(f"objective against {p.name}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    if trials:
        fig.colorbar(sc, ax=list(axes[1:]), label="trial number", shrink=0.8)
    fig.suptitle(f"{tune.name}: what the parameters do (mean over {len(tune.seeds)} paired "
                 "seeds per trial)", fontsize=11)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
