"""The compile notice (neolane.engine.notice): printed once when a call will compile, never
when the numba cache serves it."""

import os
import subprocess
import sys

NOTICE = "neolane: compiling"
TINY = """
from numba import njit

@njit(cache=True)
def twice(x):
    return 2.0 * x
"""
CALL_TINY = """
from neolane.engine.notice import before_call
import tiny
before_call(tiny.twice, (1.5,), "tiny", 1)
assert tiny.twice(1.5) == 3.0
before_call(tiny.twice, (1.5,), "tiny", 1)  # compiled now: no notice
"""


def _env(cache, **more):
    return {**os.environ, "NUMBA_CACHE_DIR": str(cache), **more}


def test_notice_once_on_an_empty_cache_then_never(tmp_path):
    (tmp_path / "tiny.py").write_text(TINY)
    env = _env(tmp_path / "cache", PYTHONPATH=os.pathsep.join([str(tmp_path)] + sys.path))
    runs = [subprocess.run([sys.executable, "-c", CALL_TINY], env=env, capture_output=True,
                           text=True, check=True) for _ in range(2)]
    assert runs[0].stderr.count(NOTICE) == 1
    assert "neolane: compiling tiny (first run only, about 1 s) ..." in runs[0].stderr
    assert NOTICE not in runs[1].stderr


def test_engine_run_announces_its_compilation_only_on_an_empty_cache(tmp_path):
    """A fresh cache: the notice comes before the compilation (the run is stopped there);
    the test session's cache, once a run has filled it: no notice."""
    cmd = [sys.executable, "-m", "neolane.cli", "run", "discretionary", "--seeds", "1",
           "--horizon", "60"]
    proc = subprocess.Popen(cmd, env=_env(tmp_path / "cache"), stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    try:
        line = proc.stderr.readline()
        while line and NOTICE not in line:  # whatever else comes first (a warning)
            line = proc.stderr.readline()
    finally:
        proc.kill()
        proc.wait()
    assert line.startswith(f"{NOTICE} the engine (first run only, about ")
    warm = [subprocess.run(cmd, capture_output=True, text=True, check=True) for _ in range(2)]
    assert NOTICE not in warm[1].stderr
