"""``decide_lane_changes``: one step's lane-change decisions of neolane's controller on a
state you give it (no SUMO needed)."""

from __future__ import annotations

import numpy as np

from neolane.backends.sumo.adapter import WISH_WIDTH, decide_step, phase_path
from neolane.backends.sumo.v2x import NO_RECEPTION
from neolane.controller import reception as rx
from neolane.controller.broadcast import empty_broadcast
from neolane.controller.record import pack_weights, run_record
from neolane.settings import ParamError, RunSpec
from neolane.settings.geometry import Geometry


def decide_lane_changes(spec: RunSpec, ids, lanes, xs, vs, classes, routes, next_change,
                        t: float, step: int = 0, seed: int = 0, broadcast=None,
                        controlled=None, ramps=None, reception=None):
    """One step's lane-change requests of neolane's controller on a state you give it
    (no SUMO needed): ids (int, 0 = the incident vehicle), lanes (the simulation's:
    settings.geometry), xs [m], vs [m/s] of the vehicles on the road;
    classes/routes/next_change [s] and ramps (a routed vehicle's off-ramp, an index of
    Geometry.offramps; None: all 0): arrays indexed by id (codes HUMAN / CAV / INCIDENT,
    MAIN / RAMP / FAILED). broadcast: a vector from
    ``neolane.controller.broadcast.empty_broadcast`` (one entry per lane of the
    geometry) updated in place (None: no broadcast). reception: on the reception path
    (controller.reception.needed: several blockages or a V2X reception other than ideal)
    a ``backends.sumo.v2x.Reception`` (``Reception.of(spec, run_record(spec), n_ids)``:
    the blockage table's incident vehicles are ids 0, 1, ...) whose held rows are
    updated in place and read by each vehicle (broadcast is then scratch).
    The wish memory (``controller.phase.wish_hold``) starts empty at each call: a change
    that must first be wanted for a while or accumulate a gain (the realistic preset's
    keep-right and speed-gain rules) is decided as at the first step of that wish
    (:class:`NeoController` keeps the memory between steps).
    Returns a list of (id, target lane), already re-checked front to back."""
    if broadcast is not None and reception is None and rx.needed(spec):
        raise ParamError("reception: the spec takes the per-vehicle reception path (several "
                         "blockages or a V2X reception other than ideal); pass "
                         "reception=Reception.of(spec, run_record(spec), n_ids)")
    ids = np.asarray(ids, np.int64)
    classes = np.asarray(classes, np.int64)
    n_ids = classes.shape[0]
    ctrl = (np.ones(n_ids, np.int64) if controlled is None
            else np.asarray(controlled, np.int64))
    geometry = Geometry.of(spec)
    geo = None if geometry.plain else geometry.compiled()
    use_bc = (broadcast is not None or reception is not None) and (
        bool(spec.incident.all) or geometry.blockage is not None)
    bc = broadcast if broadcast is not None else empty_broadcast(geometry.n_lanes)
    ramp = (np.zeros(n_ids, np.int64) if ramps is None else np.asarray(ramps, np.int64))
    weights = pack_weights(spec)
    p = run_record(spec)
    if reception is not None:
        reception.grow(n_ids)
    out_id = np.zeros(ids.shape[0] + 1, np.int64)
    out_t = np.zeros(ids.shape[0] + 1, np.int64)
    n = decide_step(p, weights, use_bc, ids, np.asarray(lanes, np.int64),
                    np.asarray(xs, np.float64), np.asarray(vs, np.float64), classes,
                    np.asarray(routes, np.int64), np.asarray(next_change, np.float64),
                    float(t), int(step), int(seed), bc, ctrl, out_id, out_t,
                    np.zeros((n_ids, WISH_WIDTH)), ramp, geo,
                    phase_path(p, weights), None if reception is None else reception.v2x,
                    NO_RECEPTION if reception is None else reception.arrays)
    return [(int(out_id[k]), int(out_t[k])) for k in range(n)]
