"""``report.md``: each figure, the numbers behind it, and each of the paper's findings next
to what our data shows (holds / does not hold / mixed). The verdict rules are stated in
the report itself, and are fixed before any data is seen."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from neolane.paper.experiments import (
    BASELINE, BASE_PENETRATION, CAV_MODELS, EXPERIMENTS, FULL, MANDATORY_NEO, Design, Results,
)

ALT, NEO0, NEO1 = (CAV_MODELS[k] for k in CAV_MODELS)


def _pos(s):
    return s["n"] > 1 and s["low"] > 0


def _g(s):
    return f"{s['mean']:+.2f}% [{s['low']:+.2f}, {s['high']:+.2f}]" if s["n"] > 1 else "n/a"


def _r(s):
    return f"{_p(s['mean'])} [{_p(s['low'])}, {_p(s['high'])}]" if s["n"] > 1 else "n/a"


def _p(rate: float) -> str:
    """A rate [-] with three decimals; one below 0.0005 but not 0 with two significant
    digits (so that a verdict on a handful of failures does not read '0.000 vs 0.000')."""
    return f"{rate:.1e}" if 0.0 < abs(rate) < 0.0005 else f"{rate:.3f}"


def _verdict(ok: list[bool]) -> str:
    if all(ok):
        return "holds"
    if not any(ok):
        return "does not hold"
    return "mixed"


@dataclass(frozen=True)
class Finding:
    """One of the paper's findings checked against the data.

    name: a short label (a column of the verdict matrices); claim: the finding as the
    paper states it; verdict: holds / does not hold / mixed; numbers: what the verdict
    reads; key: its key number in a few characters; value: that number as a float (the
    quantity ablation and sensitivity rows are compared by)."""

    name: str
    claim: str
    verdict: str
    numbers: str
    key: str
    value: float


FINDING_NAMES = ("Altruistic MOBIL", "NEO (λp = 0)", "NEO (λp = 1)", "penetration",
                 "mandatory", "detection")
"""The six findings' short names, in the order of :func:`findings`."""
KEY_NUMBERS = {
    "Altruistic MOBIL": "its total speed gain [%], stopped / slow incident",
    "NEO (λp = 0)": "its total speed gain [%], stopped / slow incident",
    "NEO (λp = 1)": "its total gain minus Altruistic MOBIL's [percentage points], stopped / "
                    "slow incident",
    "penetration": "rates at which NEO (λp = 1) has the highest total gain; its gain at the "
                   "lowest -> highest rate",
    "mandatory": "the CAVs' off-ramp failure rate with NEO vs the same vehicles human-driven",
    "detection": "NEO (λp = 1)'s total gain without -> with the worst broadcast noise; the "
                 "CAVs' failure rate in the mandatory task, likewise",
}
"""What each finding's key number (Finding.key) is."""


def findings(res: Results, experiments=EXPERIMENTS, design: Design = FULL) -> list[Finding]:
    """Each finding whose experiment ran, checked on the runs of ``design`` (strata pooled
    as the paper pools them: over the design's inflows, incidents, penetrations)."""
    out = []
    if "params" in experiments:
        out += _parameter_findings(res, design)
    if "penetration" in experiments:
        out += _penetration_findings(res, design)
    if "mandatory" in experiments:
        out += _mandatory_findings(res)
    if "detection" in experiments:
        out += _detection_findings(res, design)
    return out


def _pair(values: list[float], unit: str = "%") -> str:
    return "/".join(f"{v:+.2f}" for v in values) + unit


def _parameter_findings(res: Results, design: Design) -> list[Finding]:
    out = []
    d = dict(scenario="discretionary", penetration=BASE_PENETRATION)
    per_inc = {inc: {name: (res.gains(m, "avg_speed_all", incident=inc, **d),
                            res.gains(m, "avg_speed_cav", incident=inc, **d))
                     for name, m in (("alt", ALT), ("neo0", NEO0), ("neo1", NEO1))}
               for inc in design.incidents}

    def nums(key):
        return "; ".join(f"{inc}: all {_g(v[key][0])}, CAVs {_g(v[key][1])}"
                         for inc, v in per_inc.items())

    def total(key):
        return [v[key][0]["mean"] for v in per_inc.values()]

    ok = [_pos(v["alt"][0]) for v in per_inc.values()] + \
         [v["alt"][1]["mean"] < v["alt"][0]["mean"] for v in per_inc.values()]
    out.append(Finding(FINDING_NAMES[0],
                       "Altruistic MOBIL improves the total average speed but at the cost of "
                       "the CAVs (CAV gain below the total gain)", _verdict(ok), nums("alt"),
                       "all " + _pair(total("alt")), _mean(total("alt"))))
    ok = []
    for v in per_inc.values():
        ok.append(abs(v["neo0"][1]["mean"] - v["neo0"][0]["mean"])
                  < abs(v["alt"][1]["mean"] - v["alt"][0]["mean"]))
        ok.append(v["neo0"][0]["mean"] < v["alt"][0]["mean"])
    out.append(Finding(FINDING_NAMES[1],
                       "NEO (λp = 0) gives more balanced (|CAV gain - total gain| smaller than "
                       "Altruistic MOBIL's) but smaller total gains", _verdict(ok),
                       nums("neo0"), "all " + _pair(total("neo0")), _mean(total("neo0"))))
    ok = []
    for v in per_inc.values():
        ok.append(v["neo1"][0]["mean"] >= v["alt"][0]["mean"])
        ok.append(abs(v["neo1"][1]["mean"] - v["neo1"][0]["mean"])
                  < abs(v["alt"][1]["mean"] - v["alt"][0]["mean"]))
    lead = [a - b for a, b in zip(total("neo1"), total("alt"))]
    out.append(Finding(FINDING_NAMES[2],
                       "NEO (λp = 1) gives total gains at least as high as Altruistic MOBIL, "
                       "more balanced between CAVs and all vehicles", _verdict(ok),
                       nums("neo1"), "lead " + _pair(lead, " pts"), _mean(lead)))
    return out


def _penetration_findings(res: Results, design: Design) -> list[Finding]:
    rates = design.penetrations
    alt, neo0, neo1 = ([res.gains(m, "avg_speed_all", scenario="discretionary", penetration=p)
                        for p in rates] for m in (ALT, NEO0, NEO1))
    best = [n1["mean"] >= max(a["mean"], n0["mean"]) for a, n0, n1 in zip(alt, neo0, neo1)]
    grows = neo1[-1]["mean"] > neo1[0]["mean"]
    return [Finding(FINDING_NAMES[3],
                    "With penetration, NEO (λp = 1) outperforms the other models at every "
                    "rate and its gain grows", _verdict([all(best), grows]),
                    "NEO (λp = 1) total gain by penetration: "
                    + ", ".join(f"{p:g}: {s['mean']:+.2f}%" for p, s in zip(rates, neo1))
                    + f"; best at {sum(best)}/{len(best)} rates",
                    f"best {sum(best)}/{len(best)}, {neo1[0]['mean']:+.2f}->"
                    f"{neo1[-1]['mean']:+.2f}%", neo1[-1]["mean"] - neo1[0]["mean"])]


def _mandatory_findings(res: Results) -> list[Finding]:
    m = dict(scenario="mandatory", incident="slow")
    cav_fail = res.failure_rate(MANDATORY_NEO, "cav", **m)
    reference = res.failure_rate(BASELINE, "all", scenario="mandatory", incident="none",
                                 penetration=BASE_PENETRATION)
    same_as_humans = res.failure_rate(BASELINE, "cav", **m)  # the same vehicles, driven human
    speed_gain = res.gains(MANDATORY_NEO, "avg_speed_all", **m)
    ok = [cav_fail["mean"] < 0.5 * same_as_humans["mean"], speed_gain["mean"] > -5.0]
    ratio = cav_fail["mean"] / same_as_humans["mean"] if same_as_humans["mean"] else math.nan
    return [Finding(FINDING_NAMES[4],
                    "Mandatory NEO cuts the CAVs' off-ramp failure rate far (here: by more "
                    "than half) below the rate of the same vehicles driven by humans, at a "
                    "minor (< 5%) cost in average speed", _verdict(ok),
                    f"failure rate of the CAVs {_r(cav_fail)} with NEO, {_r(same_as_humans)} "
                    f"when human-driven; average speed change {_g(speed_gain)} (all "
                    f"penetrations); reference without the slow vehicle: failure rate "
                    f"{_r(reference)} (humans only)",
                    f"CAV failures {_p(cav_fail['mean'])} vs {_p(same_as_humans['mean'])}",
                    ratio)]


def _detection_findings(res: Results, design: Design) -> list[Finding]:
    sx, sv = design.worst_noise
    d = dict(scenario="discretionary", penetration=BASE_PENETRATION)
    clean = res.gains(NEO1, "avg_speed_all", sigma_x=0.0, sigma_v=0.0, **d)
    noisy = res.gains(NEO1, "avg_speed_all", sigma_x=sx, sigma_v=sv, **d)
    md = dict(scenario="mandatory", incident="slow", penetration=BASE_PENETRATION)
    f0 = res.failure_rate(MANDATORY_NEO, "cav", sigma_x=0.0, sigma_v=0.0, **md)
    f1 = res.failure_rate(MANDATORY_NEO, "cav", sigma_x=sx, sigma_v=sv, **md)
    ok = [noisy["mean"] <= clean["mean"], noisy["mean"] > 0, abs(f1["mean"] - f0["mean"]) < 0.05]
    return [Finding(FINDING_NAMES[5],
                    "Detection noise degrades the discretionary gains moderately (still > 0) "
                    "and barely affects the mandatory task (CAV failure rate within 5 points)",
                    _verdict(ok),
                    f"discretionary total gain {_g(clean)} without noise, {_g(noisy)} at "
                    f"σx = {sx:g} m, σv = {sv:g} m/s; mandatory CAV failure "
                    f"rate {_p(f0['mean'])} -> {_p(f1['mean'])}",
                    f"{clean['mean']:+.2f}->{noisy['mean']:+.2f}%, failures "
                    f"{_p(f0['mean'])}->{_p(f1['mean'])}", noisy["mean"] - clean["mean"])]


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else math.nan


def _md_table(rows: list[list[str]]) -> str:
    head, *body = rows
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def write(out: Path, res: Results, figures: dict, n_runs: int, wall: float) -> Path:
    """Write ``report.md`` in ``out``; figures: name -> (paths, table)."""
    lines = ["# neolane reproduction", "",
             f"{n_runs} runs per point; {len(res)} runs; this invocation took "
             f"{wall:.0f} s of wall time.", "",
             "Gains are paired differences against the human-only baseline (same seed: same "
             "arrivals, lanes, routes and noise; common random numbers), in % of the "
             "baseline. Intervals are 95%: for gains and speeds the t-interval over seeds (where "
             "a point pools strata (inflows, incidents, penetrations) each seed is first "
             "averaged over them); failure rates are failures / (failures + ramp exits) pooled "
             "over the point's runs, with the Wilson score interval at the effective sample "
             "size of the counts clustered by seed (inside [0, 1]; docs/model.md, "
             "\"Statistics\"). Tables give the runs (seeds) per point. See docs/model.md for "
             "every modelling choice.", "", "## Findings", "",
             "Verdict rules: *holds* when every stated comparison is true, *does not hold* "
             "when none is, *mixed* otherwise; comparisons use the means, 'improves' needs "
             "the 95% interval above 0.", "",
             "| paper's finding | verdict | our numbers |", "|---|---|---|"]
    for f in findings(res, list(figures)):
        lines.append(f"| {f.claim} | **{f.verdict}** | {f.numbers} |")
    titles = {"params": "Effect of the model parameters", "penetration": "Penetration rate",
              "mandatory": "Mandatory overtaking", "detection": "Detection errors"}
    for name, (paths, table) in figures.items():
        png = [p for p in paths if p.suffix == ".png"][0]
        lines += ["", f"## {titles[name]}", "", f"![{titles[name]}]({png.name})", "",
                  _md_table(table)]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
