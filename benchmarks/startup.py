"""JIT start-up: first call in a fresh process with an empty numba cache, then with the
on-disk cache warm.

    python -m benchmarks.startup
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

SNIPPET = ("from neolane import engine, scenarios; "
           "engine.simulate([scenarios.discretionary('stopped')], [0])")


def timed(env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", SNIPPET], env=env, check=True)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = timed(env)
        warm = min(timed(env) for _ in range(3))
    print(f"first call, empty cache: {cold:.1f} s (compilation + one 1200 s run)")
    print(f"first call, warm cache:  {warm:.1f} s (import + cache load + one run)")
    print(f"ratio cold / warm: {cold / warm:.1f}")


if __name__ == "__main__":
    main()
