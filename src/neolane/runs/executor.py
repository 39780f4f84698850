"""Running the pending runs of a sweep: in batches through the compiled engine on local
cores, or as Ray tasks on a cluster; each finished batch is committed to the store.

Batches grow: the first holds one run per thread and each next one twice as many, so the
progress bar and the store show results within seconds. Local batches stop growing at
about BATCH_SECONDS of simulation (a commit reopens the store, ~50-100 ms, so that other
processes can read it between commits) or MAX_RUNS_PER_THREAD runs per thread; Ray batches
at BATCH_RUNS_PER_THREAD runs per local thread."""

from __future__ import annotations

import time

import numpy as np

from neolane import __version__
from neolane.errors import ClusterError, one_line
from neolane.runs.grid import Run
from neolane.runs.store import Store, row, spec_columns
from neolane.settings import ParamError

ENGINE = "neolane-numba"
BATCH_RUNS_PER_THREAD = 32
"""Runs per local thread of a full Ray batch."""
BATCH_SECONDS = 4.0
"""Wall time a local batch grows to (commits stay a few percent of the time)."""
MAX_RUNS_PER_THREAD = 256
"""Most runs per thread of a local batch (its arrival schedules stay a few MB)."""


class Interrupted(Exception):
    """A sweep stopped by Ctrl-C; the message says how many runs were committed."""

    def __init__(self, done: int, pending: int):
        super().__init__(f"interrupted: {done} runs committed, {pending} not run")


def check_jobs(jobs: int | None) -> None:
    """ParamError unless ``jobs`` (local threads) is None or in [1, cores]."""
    import numba

    cores = numba.config.NUMBA_NUM_THREADS
    if jobs is not None and not 1 <= jobs <= cores:
        raise ParamError(f"jobs: must be in [1, {cores}], got {jobs}")


def simulate_batch(specs: list, seeds: list[int]) -> tuple[np.ndarray, float]:
    """Raw engine metrics of a batch and its wall time [s] (also the Ray task body)."""
    from neolane import engine

    t0 = time.perf_counter()
    raw = engine.simulate(specs, seeds)
    return raw, time.perf_counter() - t0


def _rows(batch: list[Run], raw: np.ndarray, wall: float, points: dict) -> list[dict]:
    """Store rows of a finished batch; ``points``: (id of spec, id of labels) -> their
    spec_columns, filled as points come (the runs of a point share both objects)."""
    from neolane.metrics import run_metrics

    per_run = wall / len(batch)
    out = []
    for r, raw_row in zip(batch, raw):
        point = (id(r.spec), id(r.labels))
        cols = points.get(point)
        if cols is None:
            cols = points[point] = spec_columns(r)
        out.append(row(r, run_metrics(raw_row, r.spec.road.n_lanes), __version__, ENGINE,
                       per_run, cols))
    return out


def batch_sizes(total: int, size: int, first: int) -> list[int]:
    """Sizes of the batches of ``total`` runs: ``first``, then doubling, up to ``size``."""
    sizes, n = [], max(1, min(first, size))
    while total > 0:
        sizes.append(min(n, total))
        total -= sizes[-1]
        n = min(2 * n, size)
    return sizes


def _by_cost(pending: list[Run]) -> list[Run]:
    # runs of one scenario/incident/horizon cost about the same: keep them together
    return sorted(pending, key=lambda r: (r.labels["scenario"], r.spec.incident.kind,
                                          r.spec.sim.horizon, r.key))


def _batches(pending: list[Run], size: int, first: int) -> list[list[Run]]:
    pending = _by_cost(pending)
    out, start = [], 0
    for n in batch_sizes(len(pending), size, first):
        out.append(pending[start:start + n])
        start += n
    return out


def execute(runs: list[Run], store: Store, jobs: int | None = None, ray_address: str | None = None,
            progress: bool = True, batch_size: int | None = None) -> int:
    """Simulate the runs not yet in ``store``; returns how many were run now.

    jobs: local threads (default: all cores). ray_address: a Ray cluster ('auto' or
    'host:port', or 'local' for a fresh local instance) instead of local threads.
    Raises Interrupted on Ctrl-C; every batch finished before it is kept.
    """
    from tqdm import tqdm

    check_jobs(jobs)
    done = store.keys()
    pending = [r for r in runs if r.key not in done]
    if not pending:
        return 0
    import numba

    if jobs is not None:
        numba.set_num_threads(jobs)
    threads = numba.get_num_threads()
    if ray_address is not None:
        size = batch_size or BATCH_RUNS_PER_THREAD * threads
        results = _ray(_batches(pending, size, first=threads if batch_size is None else size),
                       ray_address)
    elif batch_size is not None:
        results = _local(_by_cost(pending), batch_size, batch_size)
    else:
        results = _local(_by_cost(pending), threads, MAX_RUNS_PER_THREAD * threads)
    bar = tqdm(total=len(runs), initial=len(runs) - len(pending), unit="run",
               desc="runs", disable=not progress, smoothing=0.1)
    finished = 0
    points = {}
    try:
        for batch, raw, wall in results:
            store.insert(_rows(batch, raw, wall, points))
            finished += len(batch)
            bar.update(len(batch))
    except KeyboardInterrupt:
        raise Interrupted(finished, len(pending) - finished) from None
    finally:
        results.close()
        bar.close()
    return finished


def _local(pending: list[Run], first: int, cap: int):
    """(batch, raw, wall) of each batch, simulated on the local cores: ``first`` runs, then
    twice as many each time, up to about BATCH_SECONDS of wall time or ``cap`` runs."""
    start, n = 0, first
    while start < len(pending):
        batch = pending[start:start + n]
        start += len(batch)
        raw, wall = simulate_batch([r.spec for r in batch], [r.seed for r in batch])
        yield batch, raw, wall
        by_time = int(BATCH_SECONDS * len(batch) / wall) if wall > 0 else cap
        n = max(first, min(2 * n, by_time, cap))


def _ray(batches: list[list[Run]], address: str):
    """(batch, raw, wall) of each batch as its Ray task finishes; unfinished tasks are
    cancelled when the caller stops early."""
    try:
        import ray
    except ImportError:
        raise ClusterError("ray: needs the cluster extra: pip install 'neolane[cluster]'"
                           ) from None
    if not ray.is_initialized():
        try:
            if address == "local":
                ray.init(include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise ClusterError(f"ray: cannot connect to {address!r}: {one_line(e)}") from None
    task = ray.remote(simulate_batch)
    futures = {task.remote([r.spec for r in b], [r.seed for r in b]): b for b in batches}
    try:
        while futures:
            ready, _ = ray.wait(list(futures), num_returns=1)
            batch = futures.pop(ready[0])
            raw, wall = ray.get(ready[0])
            yield batch, raw, wall
    finally:
        for f in futures:
            ray.cancel(f, force=True)
