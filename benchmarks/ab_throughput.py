"""A/B throughput of the engine at two code versions, measured in the same run.

    python -m benchmarks.ab_throughput --baseline REV [--rounds 5] [--set preset=realistic]

The baseline revision is checked out into a temporary git worktree; each round runs one
child process per version, alternately (so a slow phase of the machine hits both), on one
thread: a batch of 16 paper runs (1200 s) of each case, timed after a warm-up. With
``--set KEY=VALUE`` the working tree is also measured with those sweep settings (e.g. a
preset) in the same rounds. Prints the best vehicle-steps/s per case and version and the
ratios to the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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
out = {}
for name, point in cases.items():
    runs = [make_run({**point, **extra}, s) for s in range(16)]
    specs, seeds = [r.spec for r in runs], [r.seed for r in runs]
    engine.simulate(specs[:1], seeds[:1])  # compile or load the cache
    t0 = time.perf_counter()
    raw = engine.simulate(specs, seeds)
    wall = time.perf_counter() - t0
    steps = float(raw[:, STEPS].sum())  # human + CAV vehicle-steps, a drain's included
    if hasattr(L, "DRAIN_VEH_STEPS"):  # versions before it count none (and have no drain)
        steps += float(raw[:, L.DRAIN_VEH_STEPS].sum())
    out[name] = steps / wall
print(json.dumps(out))
"""


def measure(src: Path, extra: dict) -> dict:
    """{case: vehicle-steps/s} of one child process on the package under ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src), "NUMBA_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(CASES), json.dumps(extra)],
                          env=env, capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git revision to compare against")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a sweep setting for the current version only (e.g. a preset's)")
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
            best = {name: {} for name, _, _ in versions}
            for _ in range(args.rounds):
                for version, src, ex in versions:
                    for case, rate in measure(src, ex).items():
                        best[version][case] = max(best[version].get(case, 0.0), rate)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                           check=False, capture_output=True)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus; "
          f"one thread, batches of 16 runs of 1200 s, best of {args.rounds} alternating rounds")
    print(f"baseline {args.baseline}; current: the working tree; vehicle-steps/s "
          "(ratio to the baseline)")
    names = list(best)
    print("\n| case | " + " | ".join(names) + " |\n|---|" + "---|" * len(names))
    for case in CASES:
        b = best["baseline"][case]
        cells = [f"{best[n][case]:.3e}" + ("" if n == "baseline" else
                                            f" ({best[n][case] / b:.3f})") for n in names]
        print(f"| {case} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
