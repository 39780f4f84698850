"""The fast engine: packs run specs into flat records and calls the compiled kernel (with
the incident table and the V2X reception path where a run needs them:
incidents_and_reception).

``simulate(specs, seeds)`` runs a batch on numba.get_num_threads() threads, one compiled
call per run, and returns the raw metric matrix; ``simulate_recorded(spec, seed)`` runs
one run and also returns its trajectories (FCD rows), lane-change log and, when asked,
its virtual loop detectors' accumulators (neolane.detectors).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from neolane.arrivals import Arrivals, schedule
from neolane.controller.record import pack_weights, run_record
from neolane.engine.notice import ENGINE_SECONDS, before_call
from neolane.layout import FCD_COLUMNS, LC_COLUMNS, N_METRICS
from neolane.recording import Recording
from neolane.settings import RunSpec
from neolane.settings.geometry import Geometry

if TYPE_CHECKING:
    from neolane.detectors import Detectors


def simulate(specs: list[RunSpec], seeds: list[int], progress: bool = False) -> np.ndarray:
    """Simulate len(specs) independent runs on numba.get_num_threads() threads.

    Returns the raw accumulator matrix [R, N_METRICS] (columns in neolane.layout); use
    :func:`neolane.metrics.run_metrics` for the derived metrics. With ``progress`` the
    batch goes in chunks of a few runs per thread behind a progress bar (on stderr).
    """
    if not progress or len(specs) <= 1:
        return _simulate_batch(specs, seeds)
    import numba
    from tqdm import tqdm

    chunk = 2 * numba.get_num_threads()
    parts = []
    with tqdm(total=len(specs), unit="run", desc="simulating", delay=2.0) as bar:
        for start in range(0, len(specs), chunk):
            parts.append(_simulate_batch(specs[start:start + chunk], seeds[start:start + chunk]))
            bar.update(len(parts[-1]))
    return np.concatenate(parts)


def _simulate_batch(specs: list[RunSpec], seeds: list[int]) -> np.ndarray:
    if len(specs) != len(seeds):
        raise ValueError("simulate: specs and seeds must have the same length")
    out = np.zeros((len(specs), N_METRICS))
    _run_all([kernel_args(spec, seed, out[r]) for r, (spec, seed) in enumerate(zip(specs, seeds))])
    return out


def kernel_args(spec: RunSpec, seed: int, out: np.ndarray, force: bool = False) -> tuple:
    """The arguments of the compiled simulate_run for one run of ``spec`` with ``seed``
    accumulating into ``out`` (N_METRICS), unrecorded (``force``:
    incidents_and_reception's)."""
    from neolane.controller.phase import Path, run_path

    p, w, a = run_record(spec), pack_weights(spec), schedule(spec, seed)
    road = road_key(spec)
    n = np.zeros(1, np.int64)  # no recording (rec_every 0), in the signature of a
    # recorded run without detectors: one compilation for both
    return ((p, w, a.times, a.lanes, a.classes, a.routes, a.desired_speeds, a.ramps,
             np.int64(seed), out, 0, np.zeros((0, len(FCD_COLUMNS))), n,
             np.zeros((0, len(LC_COLUMNS))), n, None, 1.0, None,
             None if road is None else road.compiled(), Path(run_path(p, w, False)))
            + incidents_and_reception(spec, len(a), force))


def _run_all(runs: list[tuple]) -> None:
    """Call the compiled simulate_run with each argument tuple of ``runs`` on
    numba.get_num_threads() threads (it releases the GIL); a path (and road: plain or
    not) compiles on its first call, the first announced (engine.notice)."""
    import numba

    from neolane.engine.kernel import simulate_run

    if runs:
        before_call(simulate_run, runs[0], "the engine", ENGINE_SECONDS)
    threads = min(numba.get_num_threads(), len(runs))
    if threads <= 1:
        for args in runs:
            simulate_run(*args)
        return
    pool = ThreadPoolExecutor(threads, thread_name_prefix="neolane-run")
    try:
        for done in [pool.submit(simulate_run, *args) for args in runs]:
            done.result()
    finally:
        pool.shutdown(cancel_futures=True)


def incidents_and_reception(spec: RunSpec, n_arrivals: int, force: bool = False) -> tuple:
    """The kernel's last two arguments for a run with n_arrivals arrivals: the incident
    table (engine.incidents) and the reception path (controller.reception), each None
    where not needed (``force``: both whenever there is an incident, resp. a blockage)."""
    from neolane.controller import reception
    from neolane.engine.incidents import incident_table

    return incident_table(spec, force), reception.pack(spec, n_arrivals, force)


def road_key(spec: RunSpec) -> Geometry | None:
    """The road geometry the kernel compiles a spec's run with: None for a plain road
    (the paper's), else its Geometry (settings.geometry; Geometry.compiled() is ``geo``)."""
    geo = Geometry.of(spec)
    return None if geo.plain else geo


ARRIVAL_PADDING = (np.inf, 0, 0, 0, 1.0, 0)
"""The values of the arrival arrays beyond a run's schedule (time +inf: never due; desired
speed 1 m/s)."""


def arrival_arrays(n: int, width: int) -> tuple:
    """Room for n runs' arrival schedules as the kernel takes them (times [s], entrances,
    classes, routes, desired speeds [m/s], off-ramps; arrays [n, width]), every row empty
    (ARRIVAL_PADDING) until put_arrivals fills it."""
    return tuple(np.full((n, width), pad, np.float64 if isinstance(pad, float) else np.int64)
                 for pad in ARRIVAL_PADDING)


def put_arrivals(arrays: tuple, r: int, a: Arrivals) -> int:
    """Row r of ``arrays`` (arrival_arrays) = the schedule a, padded after its len(a)
    arrivals (ARRIVAL_PADDING); returns len(a)."""
    k = len(a)
    for arr, values, pad in zip(arrays, (a.times, a.lanes, a.classes, a.routes,
                                         a.desired_speeds, a.ramps), ARRIVAL_PADDING):
        arr[r, :k] = values
        arr[r, k:] = pad
    return k


def max_on_road(spec: RunSpec) -> int:
    """Upper bound of vehicles on the road at once: no overlap within a lane."""
    return Geometry.of(spec).n_lanes * (int(spec.road.length / spec.idm.length) + 2) + 1


def recording_rows(spec: RunSpec, record_every: int, n_arrivals: int) -> tuple[int, int]:
    """Rows the recording of a run pre-allocates: (FCD rows: every vehicle that fits on
    the road at each record; lane-change rows: a vehicle-step starts at most one change,
    a vehicle at most one per cooldown)."""
    steps = spec.sim.n_steps + spec.sim.drain_steps
    on_road = max_on_road(spec)
    cooldown_steps = max(1, int(spec.lc.cooldown / spec.sim.dt))
    return (on_road * (steps // record_every + 2),
            on_road * (steps // cooldown_steps + 1) + n_arrivals + 1)


def recording_bytes(spec: RunSpec, record_every: int) -> int:
    """Bytes the recording of a run pre-allocates (float64 rows of FCD_COLUMNS and
    LC_COLUMNS)."""
    from neolane.arrivals import headway

    n_arrivals = int(np.ceil(spec.sim.horizon / headway(spec))) + 1
    n_arrivals += sum(int(np.ceil(spec.sim.horizon * r.inflow / 3600.0)) for r in spec.road.onramps)
    fcd_rows, lc_rows = recording_rows(spec, record_every, n_arrivals)
    return 8 * (fcd_rows * len(FCD_COLUMNS) + lc_rows * len(LC_COLUMNS))


def simulate_recorded(spec: RunSpec, seed: int, record_every: int = 4,
                      detectors: "Detectors | None" = None) -> Recording:
    """Simulate one run and record every ``record_every`` steps (and at t = 0); with
    ``detectors`` (neolane.detectors.Detectors) also their accumulators."""
    from neolane.controller.phase import Path, run_path

    if record_every < 1:
        raise ValueError("record_every: must be an integer >= 1")
    arr = schedule(spec, seed)
    fcd_rows, lc_rows = recording_rows(spec, record_every, len(arr))
    rec = np.zeros((fcd_rows, len(FCD_COLUMNS)))
    lcl = np.zeros((lc_rows, len(LC_COLUMNS)))
    rec_n = np.zeros(1, np.int64)
    lcl_n = np.zeros(1, np.int64)
    out = np.zeros(N_METRICS)
    det_x, det = detector_arrays(spec, detectors)
    p, w = run_record(spec), pack_weights(spec)
    road = road_key(spec)
    args = (p, w, arr.times, arr.lanes, arr.classes, arr.routes, arr.desired_speeds, arr.ramps,
            np.int64(seed), out, record_every, rec, rec_n, lcl, lcl_n, det_x,
            detectors.interval if detectors else 1.0, det,
            None if road is None else road.compiled(), Path(run_path(p, w, False))
            ) + incidents_and_reception(spec, len(arr))
    _run_all([args])
    fcd = _columns(rec[: rec_n[0]], FCD_COLUMNS, float_cols=("time", "pos", "speed", "accel"))
    lc = _columns(lcl[: lcl_n[0]], LC_COLUMNS, float_cols=("time", "pos"))
    return Recording(fcd, lc, out, arr, detectors, det)


def detector_arrays(spec: RunSpec, detectors: "Detectors | None") -> tuple:
    """The kernel's detector arguments: positions [m] followed by +inf, and the zeroed
    accumulators [intervals of the horizon, detectors, lanes, 4] (no detectors: None)."""
    if detectors is None:
        return None, None
    n_int = max(1, int(np.ceil(spec.sim.horizon / detectors.interval - 1e-9)))
    det_x = np.append(np.asarray(detectors.positions, np.float64), np.inf)
    return det_x, np.zeros((n_int, len(detectors.positions), Geometry.of(spec).n_lanes, 4))


def _columns(table: np.ndarray, names: tuple, float_cols: tuple) -> dict:
    return {name: (table[:, j] if name in float_cols else table[:, j].astype(np.int64))
            for j, name in enumerate(names)}


__all__ = ["simulate", "simulate_recorded", "Recording", "arrival_arrays", "put_arrivals"]
