"""backends.sumo.decide_lane_changes under the realistic preset (whose lane-change rules keep
a per-vehicle wish memory, controller.phase.wish_hold): one step's decisions on a state
given by hand, no SUMO needed, also compiled with bounds checks."""

import os
import subprocess
import sys

import pytest

from neolane.backends.sumo import decide_lane_changes
from neolane.codes import CAV, HUMAN, INCIDENT, MAIN
from neolane.controller.broadcast import empty_broadcast
from neolane.settings.resolve import resolve

INCIDENT_X = 1500.0


def _spec():
    """Discretionary scenario, a stopped vehicle in lane 0 at 1500 m, realistic preset."""
    spec, _ = resolve({"run.scenario": "discretionary", "run.incident": "stopped",
                       "run.preset": "realistic"})
    assert spec.incident.lane == 0 and spec.incident.pos == INCIDENT_X
    return spec


def _decide(vehicles, t=10.0):
    """Decisions on the vehicles (lane, x [m], v [m/s], class) as ids 1..n, the stopped
    incident vehicle as id 0, with the broadcast detected."""
    spec = _spec()
    rows = [(0, INCIDENT_X, 0.0, INCIDENT)] + vehicles
    n = len(rows)
    return decide_lane_changes(spec, list(range(n)), [r[0] for r in rows], [r[1] for r in rows],
                               [r[2] for r in rows], [r[3] for r in rows], [MAIN] * n,
                               [0.0] * n, t=t, step=int(round(t / spec.sim.dt)),
                               broadcast=empty_broadcast(spec.road.n_lanes))


def test_blocked_vehicle_changes_away_from_a_stopped_incident():
    """30 m behind the stopped vehicle in its lane, lane 1 empty: it asks for lane 1 (a
    change away from a stopped leader is strategic: no accumulated gain needed). A CAV far
    upstream in the middle lane with free road asks for nothing."""
    out = _decide([(0, INCIDENT_X - 30.0, 15.0, HUMAN), (1, 300.0, 20.0, CAV)])
    assert out == [(1, 1)]


def test_no_change_into_an_occupied_gap():
    """The same blocked vehicle with another one beside it in lane 1 (the gap unsafe) and
    no other lane to go to: nobody asks for a change."""
    out = _decide([(0, INCIDENT_X - 30.0, 15.0, HUMAN), (1, INCIDENT_X - 33.0, 15.0, HUMAN)])
    assert out == []


@pytest.mark.slow
def test_decisions_bounds_checked(tmp_path):
    """The tests above with NUMBA_BOUNDSCHECK=1, compiled into a fresh cache (numba's cache
    key ignores bounds checking): no index out of bounds."""
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        __file__, "-k", "not bounds_checked"],
                       env=env, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "2 passed" in r.stdout
