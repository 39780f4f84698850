"""Ablations of NEO: each of its components removed or re-weighted, in both tasks, on NEO's
runs only (the human-only baselines and Altruistic MOBIL are the preset's own runs).

Rows: no downstream term (lambda_d = 0), no mandatory term (lambda_m = 0), no realignment,
each downstream scope, lambda_d for routed CAVs 0 / 100, lambda_d and lambda_m at 30 and
300 (the paper's 100 in between). Each row is checked with the reproduction's verdict
rules on the study design (variations.STUDY_DESIGN); :func:`carriers` says, per finding,
which component's removal moves it most.
"""

from __future__ import annotations

from pathlib import Path

from neolane.paper.variations import DEFAULT, Row, Variation, by_name, shift
from neolane.settings.spec import DOWNSTREAM_SCOPES

REMOVALS = (
    Variation("no downstream term", {"cav.lambda_d": 0.0}, neo_only=True),
    Variation("no mandatory term", {"cav.lambda_m": 0.0}, neo_only=True),
    Variation("no realignment", {"cav.realign": False}, neo_only=True),
)
"""NEO's components, each removed."""
ABLATIONS = (
    DEFAULT, *REMOVALS,
    *(Variation("downstream scope", {"cav.downstream_scope": s}, neo_only=True)
      for s in DOWNSTREAM_SCOPES),
    *(Variation("λd of routed CAVs", {"cav.lambda_d_routed": w}, neo_only=True)
      for w in (0.0, 100.0)),
    *(Variation("λd", {"cav.lambda_d": w}, neo_only=True) for w in (30.0, 300.0)),
    *(Variation("λm", {"cav.lambda_m": w}, neo_only=True) for w in (30.0, 300.0)),
)
"""Every row of the ablation study, the preset itself first."""
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442",
             "#000000")
"""Okabe and Ito's colour-blind-safe palette."""


def carriers(rows: list[Row]) -> list[str]:
    """One sentence per finding: the component whose removal moves its key number most,
    with the numbers and any verdict it changes (computed from ``rows``: the preset
    first, then at least the REMOVALS rows)."""
    removed = [r for r in rows if r.variation in REMOVALS and r.complete]
    if not rows[0].complete or len(removed) < len(REMOVALS):
        return ["The preset's row and the removal rows are not all complete yet: no "
                "component is named."]
    ref = by_name(rows[0])
    out = []
    for name, f0 in ref.items():
        moves = sorted(((shift(by_name(r)[name], f0), r) for r in removed
                        if name in by_name(r)), key=lambda m: -m[0])
        if not moves or moves[0][0] == 0.0:
            out.append(f"**{name}**: no component of NEO moves it ({f0.key} in every "
                       "removal row); it does not depend on NEO.")
            continue
        d, top = moves[0]
        f = by_name(top)[name]
        flip = (f"; its verdict goes from {f0.verdict} to {f.verdict}"
                if f.verdict != f0.verdict else f"; the verdict stays {f0.verdict}")
        others = ", ".join(f"{r.variation.choice}: {by_name(r)[name].key}"
                           for _, r in moves[1:])
        out.append(f"**{name}** is carried by the {_component(top)}: without it the key "
                   f"number is {f.key} instead of {f0.key}{flip} (other removals: "
                   f"{others}).")
    return out


def _component(row: Row) -> str:
    return row.variation.choice.removeprefix("no ")


def figure(rows_by_preset: dict[str, list[Row]], res_by_preset: dict, out: Path,
           name: str = "ablations") -> list[Path]:
    """Per preset, NEO's total speed gain at penetration 0.2 (discretionary, per incident)
    and the CAVs' off-ramp failure rate (mandatory), each ablation row with its 95%
    interval; res_by_preset: preset -> [Results per row]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from neolane.paper.experiments import BASE_PENETRATION, BASELINE, CAV_MODELS, MANDATORY_NEO

    presets = list(rows_by_preset)
    fig, axes = plt.subplots(len(presets), 2, squeeze=False,
                             figsize=(13, (0.4 * len(ABLATIONS) + 1.5) * len(presets)))
    neo1 = CAV_MODELS["NEO (λp = 1)"]
    for i, preset in enumerate(presets):
        rows, results = rows_by_preset[preset], res_by_preset[preset]
        labels = [r.variation.label for r in rows]
        n_runs = max(s["n"] for s in (res.level(neo1, "avg_speed_all") for res in results))
        ys = range(len(rows))
        ax = axes[i][0]
        for j, inc in enumerate(("stopped", "slow")):
            stats = [res.gains(neo1, "avg_speed_all", scenario="discretionary", incident=inc,
                               penetration=BASE_PENETRATION) for res in results]
            _hbars(ax, ys, stats, OKABE_ITO[j], f"{inc} incident", 0.15 * (2 * j - 1))
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_xlabel("NEO (λp = 1) gain in total average speed [%], penetration 0.2")
        ax.set_title(f"{preset}: discretionary task ({n_runs} runs per point)")
        ax.legend(fontsize=8)
        ax = axes[i][1]
        cav = [res.failure_rate(MANDATORY_NEO, "cav", scenario="mandatory", incident="slow")
               for res in results]
        human = results[0].failure_rate(BASELINE, "cav", scenario="mandatory",
                                        incident="slow")
        _hbars(ax, ys, cav, OKABE_ITO[2], "CAVs driven by NEO (λp = 0)", 0.0)
        ax.axvline(human["mean"], color=OKABE_ITO[3], ls="--",
                   label="the same vehicles human-driven")
        ax.set_xlabel("CAVs' off-ramp failure rate [-], all penetrations")
        ax.set_title(f"{preset}: mandatory task ({n_runs} runs per point)")
        ax.legend(fontsize=8)
        for ax in axes[i]:
            ax.set_yticks(list(ys), labels if ax is axes[i][0] else [], fontsize=8)
            ax.invert_yaxis()
    fig.suptitle("Ablations of NEO (mean and 95% interval over seeds)")
    fig.tight_layout()
    paths = [out / f"{name}.png", out / f"{name}.svg"]
    for p in paths:
        fig.savefig(p, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return paths


def _hbars(ax, ys, stats, color, label, offset):
    means = [s["mean"] for s in stats]
    lo = [s["mean"] - s["low"] if s["n"] > 1 else 0.0 for s in stats]
    hi = [s["high"] - s["mean"] if s["n"] > 1 else 0.0 for s in stats]
    ax.errorbar(means, [y + offset for y in ys], xerr=[lo, hi], fmt="o", ms=4, capsize=3,
                color=color, label=label)
