"""Small specs and trajectory checks shared by the tests."""

import dataclasses
import math

import numpy as np

from neolane.layout import INCIDENT, T_END
from neolane.settings import SECTIONS, RunSpec

SMALL_SPEC_FIELDS = {
    "length": "road.length", "n_lanes": "road.n_lanes", "ramp_pos": "road.ramp_pos",
    "inflow": "demand.inflow", "penetration": "demand.penetration",
    "routed_share": "demand.routed_share",
    "kind": "incident.kind", "inc_lane": "incident.lane", "inc_pos": "incident.pos",
    "inc_speed": "incident.speed",
    "accel_noise": "idm.accel_noise", "v0_spread": "idm.v0_spread",
    "sigma_x": "detection.sigma_x", "sigma_v": "detection.sigma_v",
    "horizon": "sim.horizon", "dt": "sim.dt", "stop_on_exit": "sim.stop_when_incident_exits",
}
"""small_spec's keywords for single settings: keyword -> 'section.field'."""
SMALL = {"road.length": 600.0, "incident.pos": 450.0, "sim.horizon": 120.0}
"""Where a small spec differs from the RunSpec defaults: a 600 m road with a stopped
vehicle in lane 0 at 450 m, 120 s."""


def small_spec(**settings) -> RunSpec:
    """The one spec builder of the tests: a short road and horizon (SMALL), everything
    else the RunSpec defaults.

    Keywords: single settings by the names of SMALL_SPEC_FIELDS (``length=400.0``,
    ``inc_pos=300.0``, ``sigma_v=1.0``, ...), and whole sections by their RunSpec name
    (``cav=Weights(...)``, ``idm=IDMParams(accel_noise=0.0)``), which replace that section
    as given (SMALL included); a section and one of its single settings together are an
    error.
    """
    sections = {name: value for name, value in settings.items() if name in SECTIONS}
    fields = {key: value for key, value in SMALL.items()
              if key.partition(".")[0] not in sections}
    for name, value in settings.items():
        if name in sections:
            continue
        if name not in SMALL_SPEC_FIELDS:
            raise TypeError(f"small_spec: unknown keyword {name!r}")
        key = SMALL_SPEC_FIELDS[name]
        section = key.partition(".")[0]
        if section in sections:
            raise TypeError(f"small_spec: {name} and the whole section {section} together")
        fields[key] = value
    base = RunSpec()
    changes: dict[str, dict] = {}
    for key, value in fields.items():
        section, _, field = key.partition(".")
        changes.setdefault(section, {})[field] = value
    for section, values in changes.items():
        sections[section] = dataclasses.replace(getattr(base, section), **values)
    return RunSpec(**sections)


def frames(fcd):
    """Yield (time, lane, positions sorted descending, ids) per recorded time and lane."""
    keys = np.lexsort((-fcd["pos"], fcd["lane"], fcd["time"]))
    t, lane, pos = fcd["time"][keys], fcd["lane"][keys], fcd["pos"][keys]
    ids = fcd["id"][keys]
    bounds = np.flatnonzero(np.diff(t) != 0) + 1
    for chunk in np.split(np.arange(len(t)), bounds):
        for ln in np.unique(lane[chunk]):
            m = chunk[lane[chunk] == ln]
            yield t[m[0]], ln, pos[m], ids[m]


def min_gap(fcd, length):
    """Smallest bumper-to-bumper gap between consecutive vehicles of a lane [m]."""
    best = np.inf
    for _, _, pos, _ in frames(fcd):
        if len(pos) > 1:
            best = min(best, float(np.min(pos[:-1] - length - pos[1:])))
    return best


def on_road_at_end(rec):
    """Counted (non-incident) vehicles in the frame recorded at the run's end time."""
    fcd = rec.fcd
    last = np.isclose(fcd["time"], rec.metrics[T_END])
    return int(np.sum(last & (fcd["class"] != INCIDENT)))


def idm(gap, v, vl, v0=20.0):
    """IDM acceleration written out by hand with the paper's parameters (v0 = 20 m/s unless
    given, T = 1.2 s, a = 1.5 m/s^2, b = 2 m/s^2, delta = 4, s0 = 2 m); independent of the
    engine."""
    s = max(0.0, v * 1.2 + v * (v - vl) / (2 * math.sqrt(1.5 * 2.0))) + 2.0
    return 1.5 * (1 - (v / v0) ** 4 - (s / gap) ** 2)


def store_without(path, columns):
    """A store at path (a DuckDB file) of the mandatory task's runs at 800 and 1000
    veh/h/lane, seed 1 (metrics all 1), written and then stripped of ``columns``, as a
    store written before those settings existed; its runs (runs.grid.Run)."""
    import duckdb

    from neolane.metrics import metric_names
    from neolane.runs.grid import expand
    from neolane.runs.store import Store, row

    runs = expand({"scenario": "mandatory"}, {"inflow": [800.0, 1000.0]}, [1])
    with Store(path) as store:
        store.insert([row(r, dict.fromkeys(metric_names(), 1.0), "test", "engine", 0.0)
                      for r in runs])
    con = duckdb.connect(str(path))
    for column in columns:
        con.execute(f"ALTER TABLE runs DROP COLUMN {column}")
    con.close()
    return runs
