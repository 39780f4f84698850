"""Wall time and peak memory of the full reproduction (all four experiments), against the
issue's budgets (10 minutes on this machine, 2 GB).

    python -m benchmarks.reproduction [--runs 100] [--keep DIR]

Runs `neolane reproduce --runs N` in a fresh process on a fresh store (a temporary
directory unless --keep), so every run is simulated; peak memory is the child's maximum
resident set. The split engine / rest comes from the runs' own wall times in the store.
"""

from __future__ import annotations

import argparse
import csv
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BUDGET_S = 600.0
BUDGET_MB = 2048.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100, help="runs per point (default 100)")
    parser.add_argument("--keep", default=None, help="output directory to keep")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep or tmp)
        cmd = [sys.executable, "-m", "neolane", "reproduce", "--runs", str(args.runs),
               "--out", str(out)]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # KiB
        with open(out / "runs.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    engine_s = sum(float(r["wall_time"]) for r in rows)
    print(f"neolane reproduce --runs {args.runs}: {len(rows)} runs")
    print(f"wall time   {wall:8.1f} s   {wall / BUDGET_S:6.2f} of the 10 min budget "
          f"(engine batches {engine_s / wall:.0%} of it)")
    print(f"peak memory {peak_mb:8.0f} MB  {peak_mb / BUDGET_MB:6.2f} of the 2 GB budget")


if __name__ == "__main__":
    main()
