"""The compiled engine with incidents that appear and clear, several incidents, and the V2X
reception of the broadcast (docs/model.md, "Incidents with a lifetime", "V2X reception").

Facts from the trajectories and the kernel's State on the paper's discretionary and
mandatory roads (short horizons): a cleared incident's place is free and its lane's speed
recovers; a late incident is absent before its start and appears without overlap; a held
row is never fresher than the latency; ideal reception forced onto the reception path is
the shared path bit for bit; with every update lost NEO is NEO without its broadcast terms;
the loss changes nothing but the receptions; runs reproduce by seed; the reading picks the
nearest blockage downstream (hand-made rows); the draws and the sidelink PRR.
"""

import dataclasses
import math

import numpy as np
import pytest
from numba import njit

from neolane import engine
from neolane import layout as L
from neolane.arrivals import schedule
from neolane.codes import INCIDENT
from neolane.controller import reception
from neolane.controller.broadcast import BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID
from neolane.engine import kernel
from neolane.rng import STREAM_V2X, uniform, uniform_py
from neolane.settings.drivers import MODELS
from neolane.settings.spec import ExtraIncident
from neolane.scenarios import build

POS = 1500.0
"""The discretionary task's stopped incident [m] (lane 0)."""


def spec_of(name="discretionary", horizon=600.0, penetration=0.0, cav=None, **sections):
    """A scenario with the horizon, CAV share and CAV model given; sections: {section:
    {field: value}} replaced (followers left unset keep following)."""
    spec = build(name)
    spec = spec.replace(sim=dataclasses.replace(spec.sim, horizon=horizon),
                        demand=dataclasses.replace(spec.demand, penetration=penetration))
    if cav is not None:
        spec = spec.replace(cav=cav)
    for section, fields in sections.items():
        spec = spec.replace(**{section: getattr(spec, section).replace(**fields)})
    return spec


def neo(name="discretionary", horizon=300.0, **sections):
    """Half the vehicles NEO CAVs (they read the broadcast)."""
    return spec_of(name, horizon, 0.5, MODELS["neo"], **sections)


def run_state(spec, seed, chunk=None, check=None):
    """(metrics, State) of one run through new_state / init_state / run_steps with
    engine.kernel_args' arguments, ``chunk`` steps at a time (None: all), check(p, s)
    called after each."""
    out = np.zeros(L.N_METRICS)
    (p, w, arr_t, arr_lane, arr_cls, arr_route, arr_v0, arr_ramp, seed, out, _, rec, rec_n, lcl,
     lcl_n, det_x, det_interval, det, geo, path, incs, v2x) = engine.kernel_args(spec, seed, out)
    n_inc = 1 if incs is None else incs.shape[0]
    s = kernel.new_state(p, arr_t.shape[0] + n_inc, L.N_METRICS, geo, incs, v2x)
    kernel.init_state(p, arr_cls, arr_route, arr_v0, arr_ramp, seed, det_x, s, incs)
    while not kernel.run_steps(p, w, arr_t, arr_lane, seed, out, 0, rec, rec_n, lcl, lcl_n,
                               det_x, det_interval, det, s, chunk or int(p["n_steps"]) + 1,
                               np.zeros(0, np.int64), geo, path, incs, v2x):
        if check is not None:
            check(p, s)
    kernel.finish_run(p, s, out)
    return out, s


def simulate_forced(spec, seed):
    """The metrics of one run on the incident-table and reception path (force)."""
    out = np.zeros(L.N_METRICS)
    kernel.simulate_run(*engine.kernel_args(spec, seed, out, force=True))
    return out


def no_overlap(fcd, length):
    """Consecutive vehicles of a lane at least a vehicle length apart (front to front) in
    every recorded frame."""
    order = np.lexsort((-fcd["pos"], fcd["lane"], fcd["time"]))
    t, ln, x = fcd["time"][order], fcd["lane"][order], fcd["pos"][order]
    same = (t[1:] == t[:-1]) & (ln[1:] == ln[:-1])
    gaps = x[:-1][same] - length - x[1:][same]
    return gaps.size == 0 or gaps.min() >= -1e-9


# incidents with a lifetime --------------------------------------------------------------

def test_cleared_incident_frees_its_place_and_its_lane_recovers():
    spec = spec_of(horizon=900.0, incident={"end": 300.0}, demand={"inflow": 1500.0})
    assert engine.incidents_and_reception(spec, 10)[0] is not None  # the table's path
    fcd = engine.simulate_recorded(spec, 3).fcd
    t, x, v, ln = fcd["time"], fcd["pos"], fcd["speed"], fcd["lane"]
    inc = fcd["class"] == INCIDENT
    assert inc.any() and t[inc].max() <= 300.0 + 1e-9
    # a queue stood behind it before its end
    before = (t > 200.0) & (t <= 300.0) & (ln == 0) & (x < POS) & (x > POS - 200.0) & ~inc
    assert before.any() and v[before].mean() < 2.0
    # after: nobody stands at its place, and lane 0's speed there is back to free flow
    after = (t > 420.0) & (ln == 0) & (np.abs(x - POS) < 20.0)
    assert after.any() and v[after].min() > 5.0
    late = (t > 700.0) & (ln == 0) & (np.abs(x - POS) < 200.0)
    free = (t > 700.0) & (ln == 2) & (np.abs(x - POS) < 200.0)
    assert v[late].mean() > 0.9 * v[free].mean()


def test_late_incident_appears_at_its_start_without_overlap():
    spec = spec_of(horizon=400.0, incident={"start": 200.0}, demand={"inflow": 1500.0})
    rec = engine.simulate_recorded(spec, 4, record_every=1)
    fcd = rec.fcd
    inc = fcd["class"] == INCIDENT
    assert inc.any() and fcd["time"][inc].min() >= 200.0 - 1e-9
    assert np.all(fcd["id"][inc] == 0) and np.all(fcd["pos"][inc] == POS)
    assert no_overlap(fcd, spec.idm.length)
    # it stands from its appearance to the end, and a queue forms behind it
    t_app = fcd["time"][inc].min()
    assert np.sum(inc) == np.sum(np.unique(fcd["time"]) >= t_app)
    behind = (fcd["time"] > t_app + 60.0) & (fcd["lane"] == 0) & (fcd["pos"] < POS) & (
        fcd["pos"] > POS - 100.0) & ~inc
    assert behind.any() and fcd["speed"][behind].min() < 1.0


def test_several_incidents_ids_after_the_arrivals():
    extra = ExtraIncident("stopped", 2, 800.0, start=60.0, end=240.0)
    spec = neo(horizon=300.0, incident={"extra": (extra,)})
    incs, v2x = engine.incidents_and_reception(spec, 100)
    assert incs.shape == (2, 6) and v2x is not None
    assert v2x[reception.V2X_BLK][:, 1].tolist() == [0.0, 101.0]
    rec = engine.simulate_recorded(spec, 2, record_every=1)
    fcd = rec.fcd
    n_arr = len(schedule(spec, 2))
    second = fcd["id"] == n_arr + 1
    assert np.all(fcd["class"][second] == INCIDENT) and np.all(fcd["lane"][second] == 2)
    assert fcd["time"][second].min() >= 60.0 and fcd["time"][second].max() <= 240.0 + 1e-9
    assert np.sum((fcd["id"] == 0) & (fcd["class"] == INCIDENT)) == len(np.unique(fcd["time"]))
    assert no_overlap(fcd, spec.idm.length)
    assert not np.isnan(rec.metrics).any()


# reception --------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["discretionary", "mandatory"])
def test_ideal_reception_forced_is_the_shared_path(name):
    # a broadcast every step: a vehicle inserted between two updates would otherwise hold
    # nothing until the next one, where the shared vector is read at once
    spec = neo(name, detection={"period": 0.25})
    assert engine.incidents_and_reception(spec, 10) == (None, None)
    shared = engine.simulate([spec], [5])[0]
    assert np.array_equal(simulate_forced(spec, 5), shared)


def test_latency_a_held_row_is_never_fresher():
    spec = neo(detection={"latency": 2.0})
    d = 8  # 2 s of 0.25 s steps
    assert engine.incidents_and_reception(spec, 10)[0] is None
    held_any = []

    def check(p, s):
        assert reception.delay_steps(p) == d
        step = kernel.step_index(s) - 1  # the step whose decisions were the last
        held = s.held_at[s.held_at >= 0]
        assert held.size == 0 or held.max() <= step - d
        held_any.append(held.size > 0)
        for ln in range(3):
            for i in s.order[ln, 1:s.cnt[ln] + 1]:
                assert reception.age(s.held, s.held_at, i, step, 0.25, math.inf) >= d * 0.25

    run_state(spec, 1, chunk=7, check=check)
    assert any(held_any)


def test_everything_lost_is_neo_without_its_broadcast():
    lost = neo(detection={"loss": 1.0})
    out, s = run_state(lost, 6)
    assert np.all(s.held_at == -1)
    blind = spec_of(horizon=300.0, penetration=0.5,
                    cav=MODELS["neo"].replace(lambda_d=0.0, realign=False))
    assert not blind.reads_broadcast
    assert np.array_equal(out, engine.simulate([blind], [6])[0])


def test_the_loss_changes_only_the_receptions():
    # CAVs that read the broadcast for a realignment only: no routed vehicle, so no
    # reception changes what anyone does
    reader = MODELS["human"].replace(realign=True)
    runs = [run_state(spec_of(horizon=300.0, penetration=0.5, cav=reader,
                              detection={"loss": loss}), 7) for loss in (0.2, 0.7)]
    (out_a, s_a), (out_b, s_b) = runs
    assert np.array_equal(out_a, out_b)
    assert np.array_equal(s_a.x, s_b.x) and np.array_equal(s_a.noise_key, s_b.noise_key)
    assert not np.array_equal(s_a.held_at, s_b.held_at)
    a, b = (schedule(spec_of(detection={"loss": loss}), 7) for loss in (0.2, 0.7))
    assert np.array_equal(a.times, b.times) and np.array_equal(a.classes, b.classes)


def test_same_seed_same_run():
    spec = neo(detection={"profile": "sidelink", "loss": 0.3, "burst": 4.0},
               incident={"end": 200.0})
    (a, sa), (b, sb), (c, _) = (run_state(spec, seed) for seed in (8, 8, 9))
    held = sa.held_at >= 0
    assert np.array_equal(a, b) and np.array_equal(sa.held[held], sb.held[held])
    assert np.array_equal(sa.held_at, sb.held_at) and np.array_equal(sa.ge_bad, sb.ge_bad)
    assert not np.array_equal(a, c)
    assert (sa.held_at >= 0).any()


@njit
def read(rx, i, xi, t, road, bc):
    """reception.read, from Python."""
    return reception.read(rx, i, xi, t, road, bc)


def test_reading_picks_the_nearest_blockage_downstream():
    """Two blockages (heads at 1000 m in lane 0 and 3000 m in lane 2), one vehicle."""
    width = BC_SPEEDS + 3
    held = np.zeros((1, 2, width))
    held[0, 0, [BC_VALID, BC_HEAD, BC_TAIL]] = 1.0, 1000.0, 900.0
    held[0, 1, [BC_VALID, BC_HEAD, BC_TAIL]] = 1.0, 3000.0, 2800.0
    held[0, 0, BC_SPEEDS:] = 1.0, 2.0, 3.0
    held[0, 1, BC_SPEEDS:] = 4.0, 5.0, 6.0
    held_at = np.array([[20, 40]])  # at step 48: 7 s and 2 s old
    blk = np.array([[0.0, 0.0, 0.0, np.nan], [0.0, 99.0, 2.0, np.nan]])
    args = (held, held_at, 0, 0.0, 48, 0.25)
    assert reception.chosen(*args[:3], 500.0, *args[4:], math.inf) == 0
    assert reception.chosen(*args[:3], 2000.0, *args[4:], math.inf) == 1
    assert reception.chosen(*args[:3], 3500.0, *args[4:], math.inf) == 1  # past both
    assert reception.chosen(*args[:3], 500.0, *args[4:], 5.0) == 1  # row 0 too old
    assert reception.chosen(*args[:3], 500.0, *args[4:], 1.0) == -1
    assert reception.age(held, held_at, 0, 48, 0.25, math.inf) == 2.0
    road = (7.5, 4.0, 4.0, np.inf, 0.0, 100.0, 0.0, 0.0)
    rx = (held, held_at, blk, 0.25, math.inf)  # at step 48: t = 12 s
    bc = np.full(width, np.nan)
    head, road_v = read(rx, 0, 2000.0, 12.0, road, bc)
    assert head == (1.0, 3000.0, 2800.0, 6.0, 5.0) and road_v[7] == 2.0  # lane 2, adjacent 1
    assert np.array_equal(bc, held[0, 1])
    head, road_v = read(rx, 0, 500.0, 12.0, road, bc)
    assert head == (1.0, 1000.0, 900.0, 1.0, 2.0) and road_v[:7] == road[:7]
    held[0, 1, BC_VALID] = 0.0  # an invalid row is never read
    assert reception.chosen(*args[:3], 2000.0, *args[4:], math.inf) == 0
    held_at[0, 0] = -1
    assert read(rx, 0, 2000.0, 12.0, road, bc)[0][0] == 0.0 and not bc.any()
    assert reception.age(held, held_at, 0, 48, 0.25, math.inf) == math.inf


def test_draws_and_sidelink_prr():
    for seed, i, k in ((0, 0, 0), (3, 17, 64 * 9 + 2), (2 ** 40, 5, 10 ** 6)):
        u = uniform(seed, STREAM_V2X, i, k)
        assert u == uniform_py(seed, STREAM_V2X, i, k) and 0.0 <= u < 1.0
    for d, prr in ((0.0, 1.0), (100.0, 0.96), (200.0, 0.825), (300.0, 0.69), (500.0, 0.53),
                   (2000.0, 0.53)):
        assert reception.sidelink_prr(d) == pytest.approx(prr, abs=1e-12)


def test_gilbert_elliott_loss_and_burst():
    """The chain's stationary loss is detection.loss, its mean burst detection.burst."""
    loss, burst, n = 0.3, 5.0, 200_000
    bad = np.zeros(1, np.int64)
    out = np.array([reception.lost(11, 0, u, loss, burst, bad) for u in range(n)])
    assert out.mean() == pytest.approx(loss, abs=0.02)
    starts = np.sum(out[1:] & ~out[:-1])
    assert out.sum() / starts == pytest.approx(burst, rel=0.05)
