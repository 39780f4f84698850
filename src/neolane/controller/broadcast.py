"""Incident broadcast (x_h, x_t, v_avg): detection from the simulation state, and its noise.

Shared by every simulator (the engine, the SUMO backend).

The rules (documented in docs/model.md):
- x_h is the incident vehicle's position; on a corridor road without an incident vehicle
  (kind none) and with a closure, the first closure's start (the blockage,
  settings.geometry.Geometry.blockage), the queue walked from the first vehicle of the
  closed lane at or behind it, its gap to the head x_h - length - x (as to a vehicle
  at x_h).
- x_t: walking upstream from the head in the incident lane, a vehicle belongs to the queue
  while it is slower than ``queue_speed`` and its gap to the vehicle ahead is below
  ``queue_gap``; x_t is the position of the last such vehicle (x_h when there is none).
- v_avg[l]: mean speed of the vehicles of lane l with |x - x_t| <= window, the incident
  vehicle included; the free-flow speed v0 when the window of a lane is empty.
- Noise: N(0, sigma_x) on x_h and x_t, N(0, sigma_v) on each v_avg[l] (then clipped at 0),
  redrawn at every broadcast update from the counter-based stream, so a run is
  reproducible by seed.
- A run with several blockages (incident vehicles, then closures: blockage_table), or with
  a V2X reception other than ideal, has one row per blockage (broadcast_rows), which
  controller.reception delivers to each reading vehicle; one blockage with ideal
  reception keeps the single shared vector (update_broadcast).
"""

import numpy as np
from numba import njit

from neolane.controller import lanes
from neolane.rng import STREAM_DETECTION, normal

BC_VALID, BC_HEAD, BC_TAIL, BC_SPEEDS = 0, 1, 2, 3
"""Layout of a broadcast vector: [valid, x_h, x_t, v_avg[0], ..., v_avg[n_lanes - 1]]."""
BLK_KIND, BLK_ID, BLK_LANE, BLK_HEAD = range(4)
"""Columns of a blockage table (blockage_table): kind, incident vehicle id, lane, head
[m] (a closure's start)."""
BLK_VEHICLE, BLK_CLOSURE = 0.0, 1.0
"""Kinds of blockage: an incident vehicle, a closure."""
NOISE_SHIFT = 32
"""Sub-stream indices of blockage row b's noise are shifted by NOISE_SHIFT * b."""


@njit(cache=True)
def detect(order, cnt, x, v, inc_vid, inc_lane, veh_len, queue_speed, queue_gap, window, v0,
           bc):
    """Write the true broadcast of the incident ``inc_vid`` into ``bc``.

    order[l, 1:cnt[l] + 1]: vehicle ids of lane l sorted by decreasing position (the
    engine's layout, with sentinels at both ends); x [m], v [m/s] indexed by id; veh_len
    [m]; queue_speed [m/s], queue_gap [m], window [m], v0 [m/s].
    """
    k_head = -1
    for k in range(1, cnt[inc_lane] + 1):
        if order[inc_lane, k] == inc_vid:
            k_head = k
            break
    if k_head < 0:
        bc[BC_VALID] = 0.0
        return
    queue_and_speeds(order, cnt, x, v, inc_lane, k_head + 1, x[inc_vid], veh_len, queue_speed,
                     queue_gap, window, v0, bc, False)


@njit(cache=True)
def detect_blockage(order, cnt, x, v, lane, x_head, veh_len, queue_speed, queue_gap, window,
                    v0, bc):
    """Write the true broadcast of a blockage at x_head [m] in ``lane`` (a closure's start)
    into ``bc``: the queue from the first vehicle at or behind it (arguments: detect)."""
    k = lanes.first_not_ahead(order, cnt, lane, x, x_head)
    queue_and_speeds(order, cnt, x, v, lane, k, x_head, veh_len, queue_speed, queue_gap,
                     window, v0, bc, True)


@njit(cache=True)
def queue_and_speeds(order, cnt, x, v, lane, k_first, x_head, veh_len, queue_speed, queue_gap,
                     window, v0, bc, head_counts):
    """The valid broadcast of a head at x_head [m] in ``lane`` whose queue is walked from
    order[lane, k_first] on (arguments: detect); head_counts: the head is no vehicle of
    the order lists (a closure's start) and counts in its lane's average speed as a
    stopped vehicle at x_head (as an incident vehicle does as itself)."""
    n_lanes = cnt.shape[0]
    x_tail = x_head
    x_ahead = x_head
    for k in range(k_first, cnt[lane] + 1):
        j = order[lane, k]
        if v[j] < queue_speed and x_ahead - veh_len - x[j] < queue_gap:
            x_tail = x[j]
            x_ahead = x[j]
        else:
            break
    bc[BC_VALID] = 1.0
    bc[BC_HEAD] = x_head
    bc[BC_TAIL] = x_tail
    for ln in range(n_lanes):
        total = 0.0
        n = 0
        for k in range(1, cnt[ln] + 1):
            j = order[ln, k]
            if abs(x[j] - x_tail) <= window:
                total += v[j]
                n += 1
        if head_counts and ln == lane and abs(x_head - x_tail) <= window:
            n += 1
        bc[BC_SPEEDS + ln] = total / n if n > 0 else v0


@njit(cache=True)
def add_noise(bc, sigma_x, sigma_v, seed, update, shift=0):
    """Add the detection noise of broadcast update number ``update`` to ``bc`` in place;
    shift: added to the sub-stream indices (NOISE_SHIFT * b for blockage row b)."""
    if bc[BC_VALID] == 0.0:
        return
    if sigma_x > 0.0:
        bc[BC_HEAD] += sigma_x * normal(seed, STREAM_DETECTION, shift + 0, update)
        bc[BC_TAIL] += sigma_x * normal(seed, STREAM_DETECTION, shift + 1, update)
    if sigma_v > 0.0:
        for lane in range(bc.shape[0] - BC_SPEEDS):
            s = bc[BC_SPEEDS + lane] + sigma_v * normal(seed, STREAM_DETECTION,
                                                        shift + 2 + lane, update)
            bc[BC_SPEEDS + lane] = max(0.0, s)


@njit(cache=True)
def update_broadcast(p, order, cnt, x, v, step, seed, bc, geo):
    """The broadcast at step ``step`` [-]: every round(bc_period / dt) steps, detection of the
    incident vehicle (id 0) in the lanes order/cnt (the engine's layout) plus its noise;
    unchanged in between. Invalid while id 0 is not on the road. p: the run record
    (controller.record); geo: the road geometry (controller.lanes; None: plain road), whose
    blockage is detected on a road without an incident vehicle."""
    updates_every = update_interval(p)
    if step % updates_every == 0:
        if geo is not None and lanes.closure_blockage(p, geo):
            detect_blockage(order, cnt, x, v, lanes.blockage_lane(p, geo),
                            lanes.blockage_pos(geo), p.idm_length, p.detection_queue_speed,
                            p.detection_queue_gap, p.detection_window, p.idm_v0, bc)
        else:
            detect(order, cnt, x, v, 0, p.incident_lane, p.idm_length,
                   p.detection_queue_speed, p.detection_queue_gap, p.detection_window,
                   p.idm_v0, bc)
        add_noise(bc, p.detection_sigma_x, p.detection_sigma_v, seed, step // updates_every)


@njit(cache=True, inline="always")
def update_interval(p):
    """Steps between broadcast updates: round(detection.period / sim.dt), at least 1."""
    return max(1, int(round(p.detection_period / p.sim_dt)))


@njit(cache=True)
def broadcast_rows(p, order, cnt, x, v, blk, seed, update, rows):
    """Broadcast update number ``update`` of every blockage of the table ``blk``
    (blockage_table) into ``rows`` [blockages, BC_SPEEDS + lanes]: row b the true
    broadcast of blockage b (detect for an incident vehicle, invalid while it is off the
    road; detect_blockage for a closure), then its noise with the sub-streams shifted by
    NOISE_SHIFT * b (row 0: update_broadcast's). Arguments as in update_broadcast."""
    for b in range(blk.shape[0]):
        row = rows[b]
        lane = int(blk[b, BLK_LANE])
        if blk[b, BLK_KIND] == BLK_VEHICLE:
            detect(order, cnt, x, v, int(blk[b, BLK_ID]), lane, p.idm_length,
                   p.detection_queue_speed, p.detection_queue_gap, p.detection_window,
                   p.idm_v0, row)
        else:
            detect_blockage(order, cnt, x, v, lane, blk[b, BLK_HEAD], p.idm_length,
                            p.detection_queue_speed, p.detection_queue_gap,
                            p.detection_window, p.idm_v0, row)
        add_noise(row, p.detection_sigma_x, p.detection_sigma_v, seed, update, NOISE_SHIFT * b)


def blockage_table(spec, n_arrivals: int) -> np.ndarray:
    """The blockages of a run as rows (BLK_KIND, BLK_ID, BLK_LANE, BLK_HEAD): every
    incident vehicle of spec.incident.all (BLK_VEHICLE; ids: the first 0, the k-th further
    one n_arrivals + k), then every closure of spec.road.closures in its order
    (BLK_CLOSURE; head: the closure's start [m])."""
    rows = [(BLK_VEHICLE, 0 if k == 0 else n_arrivals + k, inc.lane, np.nan)
            for k, inc in enumerate(spec.incident.all)]
    rows += [(BLK_CLOSURE, -1, c.lane, c.start) for c in spec.road.closures]
    return np.array(rows, np.float64).reshape(len(rows), 4)


def empty_broadcast(n_lanes: int) -> np.ndarray:
    """An invalid broadcast vector for ``n_lanes`` lanes."""
    return np.zeros(BC_SPEEDS + n_lanes)
