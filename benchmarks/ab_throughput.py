"""A/B throughput of the engine at two code versions, measured in the same run.

    python -m benchmarks.ab_throughput --baseline REV [--rounds 5] [--set preset=realistic]
                                       [--paired]

The baseline revision is checked out into a temporary git worktree; each round runs one
child process per version, alternately (so a slow phase of the machine hits both), on one
thread: a batch of 16 paper runs (1200 s) of each case, timed after a warm-up. With
``--set KEY=VALUE`` the working tree is also measured with those sweep settings (e.g. a
preset) in the same rounds. Prints the best vehicle-steps/s per case and version and the
ratios to the baseline.

With ``--paired`` (two cores or more) the baseline and each other version run at the same
time instead, one child per core, pinned, with the cores swapped every round; each child
times every case three times and keeps its best. The ratios are then the medians of the
ratios measured side by side: a slow phase of the machine hits both children of a pair,
which on this project's VM makes them repeatable to about 2% where alternating rounds
can differ by 10% from one run to the next (docs/performance.md, section 0f).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "stopped, human-only": {"scenario": "discretionary", "incident": "stopped",
                            "model": "human"},
    "stopped, NEO 20%": {"scenario": "discretionary", "incident": "stopped", "model": "neo",
                         "penetration": 0.2},
    "mandatory, NEO 20%": {"scenario": "mandatory", "model": "neo", "penetration": 0.2},
}
CHILD = """
import json, sys, time
from neolane import engine
from neolane.experiments.grid import make_run
try:
    from neolane import layout as L
except ImportError:  # versions before the controller layer
    from neolane.engine import layout as L
STEPS = [L.HUMAN * L.N_PER_CLASS + L.VEH_STEPS, L.CAV * L.N_PER_CLASS + L.VEH_STEPS]
cases = json.loads(sys.argv[1])
extra = json.loads(sys.argv[2])
repeats = int(sys.argv[3]) if len(sys.argv) > 3 else 1
out = {}
for name, point in cases.items():
    runs = [make_run({**point, **extra}, s) for s in range(16)]
    specs, seeds = [r.spec for r in runs], [r.seed for r in runs]
    engine.simulate(specs[:1], seeds[:1])  # compile or load the cache
    wall = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        raw = engine.simulate(specs, seeds)
        wall = min(wall, time.perf_counter() - t0)
    steps = float(raw[:, STEPS].sum())  # human + CAV vehicle-steps, a drain's included
    if hasattr(L, "DRAIN_VEH_STEPS"):  # versions before it count none (and have no drain)
        steps += float(raw[:, L.DRAIN_VEH_STEPS].sum())
    out[name] = steps / wall
print(json.dumps(out))
"""


PAIRED_REPEATS = 3
"""Timings per case in each child of a pair (--paired); the best counts."""


def measure(src: Path, extra: dict) -> dict:
    """{case: vehicle-steps/s} of one child process on the package under ``src``."""
    proc = subprocess.run(child(extra, 1), env=child_env(src), capture_output=True,
                          text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure_pair(a: tuple[Path, dict], b: tuple[Path, dict], cpus: tuple[int, int]
                 ) -> tuple[dict, dict]:
    """({case: vehicle-steps/s} of a, of b): two children at the same time, a pinned to
    cpus[0] and b to cpus[1], each the best of PAIRED_REPEATS timings per case."""
    procs = [subprocess.Popen(child(extra, PAIRED_REPEATS), env=child_env(src),
                              stdout=subprocess.PIPE, text=True,
                              preexec_fn=lambda cpu=cpu: os.sched_setaffinity(0, {cpu}))
             for (src, extra), cpu in zip((a, b), cpus)]
    outs = [proc.communicate()[0] for proc in procs]
    for proc in procs:
        if proc.returncode:
            raise subprocess.CalledProcessError(proc.returncode, proc.args)
    return tuple(json.loads(out.strip().splitlines()[-1]) for out in outs)


def child(extra: dict, repeats: int) -> list[str]:
    """The command line of a measuring child."""
    return [sys.executable, "-c", CHILD, json.dumps(CASES), json.dumps(extra), str(repeats)]


def child_env(src: Path) -> dict:
    """A child's environment: the package under ``src``, one thread."""
    return {**os.environ, "PYTHONPATH": str(src), "NUMBA_NUM_THREADS": "1"}


def alternating(versions: list, rounds: int) -> tuple[dict, dict]:
    """(best rate, rate ratio to the baseline): {version: {case: value}}, best of the
    alternating rounds, ratio of the bests."""
    best = {name: {} for name, _, _ in versions}
    for _ in range(rounds):
        for version, src, ex in versions:
            for case, rate in measure(src, ex).items():
                best[version][case] = max(best[version].get(case, 0.0), rate)
    base = best[versions[0][0]]
    return best, {name: {c: r / base[c] for c, r in rates.items()}
                  for name, rates in best.items()}


def paired(versions: list, rounds: int) -> tuple[dict, dict]:
    """(best rate, median ratio to the baseline measured side by side; the baseline has
    no ratio), as alternating: every other version runs against the baseline on the two
    first cores, both ways round, every round."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise SystemExit("ab_throughput: --paired needs two cores (this process may use "
                         f"{len(cpus)})")
    best = {name: {} for name, _, _ in versions}
    ratios = {name: {} for name, _, _ in versions[1:]}
    base_name, base_src, base_ex = versions[0]
    for _ in range(rounds):
        for version, src, ex in versions[1:]:
            for pair in ((cpus[0], cpus[1]), (cpus[1], cpus[0])):
                ra, rb = measure_pair((base_src, base_ex), (src, ex), pair)
                for case in ra:
                    best[base_name][case] = max(best[base_name].get(case, 0.0), ra[case])
                    best[version][case] = max(best[version].get(case, 0.0), rb[case])
                    ratios[version].setdefault(case, []).append(rb[case] / ra[case])
    return best, {name: {c: statistics.median(r) for c, r in by_case.items()}
                  for name, by_case in ratios.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git revision to compare against")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a sweep setting for the current version only (e.g. a preset's)")
    parser.add_argument("--paired", action="store_true",
                        help="run each version side by side with the baseline, one per core")
    args = parser.parse_args()
    extra = {}
    for text in args.set:
        key, _, value = text.partition("=")
        extra[key] = json.loads(value) if value[:1].isdigit() or value in ("true", "false") \
            else value
    with tempfile.TemporaryDirectory(prefix="neolane-ab-") as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree),
                        args.baseline], check=True, capture_output=True)
        try:
            versions = [("baseline", tree / "src", {}), ("current", ROOT / "src", {})]
            if extra:
                versions.append(("current " + " ".join(args.set), ROOT / "src", extra))
            best, ratio = (paired if args.paired else alternating)(versions, args.rounds)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           check=False, capture_output=True)
    protocol = (f"each version side by side with the baseline on two pinned cores, both ways "
                f"round, {args.rounds} rounds; best of {PAIRED_REPEATS} timings per child; "
                "ratio: median of the paired ratios" if args.paired else
                f"best of {args.rounds} alternating rounds; ratio: of the bests")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus; "
          f"one thread per child, batches of 16 runs of 1200 s, {protocol}")
    print(f"baseline {args.baseline}; current: the working tree; vehicle-steps/s "
          "(ratio to the baseline)")
    names = list(best)
    print("\n| case | " + " | ".join(names) + " |\n|---|" + "---|" * len(names))
    for case in CASES:
        cells = [f"{best[n][case]:.3e}" + ("" if n == "baseline" else
                                            f" ({ratio[n][case]:.3f})") for n in names]
        print(f"| {case} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
