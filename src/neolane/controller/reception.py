"""V2X reception of the broadcast: each reading vehicle holds its own rows (docs/model.md,
"V2X reception"). Shared by the compiled simulators.

A run takes this path (the engine's ``v2x``: a tuple (blockage table, readers by class),
see pack) when its reception is not ideal or it has more than one
blockage; otherwise the single shared vector of controller.broadcast. The rules:

- Readers: vehicles of a class that reads the broadcast (Weights.uses_broadcast). Others
  never receive and read an invalid broadcast.
- Every update_interval steps the rows of every blockage are computed
  (broadcast.broadcast_rows) into a ring of ring_size updates; the update computed at
  step k_u is delivered at step k_u + D, D = delay_steps (after that step's own update,
  before its decisions).
- At a delivery each reader i on the road receives each row b unless: its loss outcome
  for the update (one per vehicle and update, every row alike: U1 < loss, or
  Gilbert-Elliott with a mean burst of detection.burst updates, the state advanced at
  every delivery, good at insertion) says lost; or the row is valid and out of range
  (x_t(b) - x_i > detection.range); or, with the sidelink profile, a valid row fails
  U2(b) < sidelink_prr(max(0, x_t(b) - x_i)). Invalid rows take no range or PRR test.
  U1 = uniform(seed, STREAM_V2X, i, 64 u), U2(b) = uniform(seed, STREAM_V2X, i, 64 u + 1 +
  b), u the update number: the draws depend on (seed, i, u, b) only.
- Reading at step k: row b is usable when held (held_at >= 0), valid and (k - held_at) *
  dt <= max_age + 1e-9; the vehicle reads the usable row with the smallest head x_h > x_i,
  else the usable row with the largest x_h (ties: the lower row), else an invalid one,
  with that blockage's lane as the incident lane.
"""

import math

import numpy as np
from numba import njit

from neolane.codes import CAV, HUMAN, N_CLASSES, V2X_PROFILES
from neolane.controller.broadcast import (
    BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID, BLK_LANE, blockage_table, broadcast_rows,
    update_interval,
)
from neolane.controller.lanes import by_road
from neolane.rng import STREAM_V2X, uniform

SIDELINK_PRR = ((0.0, 1.0), (100.0, 0.96), (300.0, 0.69), (500.0, 0.53))
"""Packet reception ratio of the sidelink profile against the distance (d [m], PRR [-]):
piecewise linear, held at the last value beyond 500 m (WiLabV2Xsim's 5G-V2X highway
example; docs/model.md, "V2X reception")."""
_PRR_D = tuple(d for d, _ in SIDELINK_PRR)
_PRR_P = tuple(q for _, q in SIDELINK_PRR)
SIDELINK = V2X_PROFILES.index("sidelink")
DRAWS_PER_UPDATE = 64
"""Draw indices per vehicle and update: U1, then U2(b) of blockages b < 63."""
V2X_BLK, V2X_READS = range(2)
"""Entries of the compiled ``v2x`` tuple: the blockage table (broadcast.blockage_table),
readers by class code (1: the class reads)."""
AGE_EPS = 1e-9
"""[s] tolerance of the max_age test (k steps of dt are rounded)."""


def n_blockages(spec) -> int:
    """Blockages of a run: incident vehicles, then closures (broadcast.blockage_table)."""
    return len(spec.incident.all) + len(spec.road.closures)


def needed(spec) -> bool:
    """Whether a run takes the reception path: some class reads the broadcast and the
    reception is not ideal or there are several blockages."""
    return spec.reads_broadcast and (not spec.detection.ideal or n_blockages(spec) > 1)


def pack(spec, n_arrivals: int, force: bool = False) -> tuple | None:
    """The compiled ``v2x`` of a run with n_arrivals arrivals (V2X_BLK, V2X_READS), None
    where not needed (``force``: whenever there is a blockage, e.g. to
    compare an ideal reception with the shared path)."""
    if not (needed(spec) or (force and n_blockages(spec) > 0)):
        return None
    reads = np.zeros(N_CLASSES, np.int64)
    reads[HUMAN] = int(spec.human.uses_broadcast)
    reads[CAV] = int(spec.cav.uses_broadcast)
    return blockage_table(spec, n_arrivals), reads


@njit(cache=True)
def sidelink_prr(d):
    """Packet reception ratio [-] at distance d >= 0 [m] (SIDELINK_PRR, linear between its
    points, its last value beyond)."""
    for k in range(len(_PRR_D) - 1):
        if d < _PRR_D[k + 1]:
            return _PRR_P[k] + (_PRR_P[k + 1] - _PRR_P[k]) * (d - _PRR_D[k]) / (
                _PRR_D[k + 1] - _PRR_D[k])
    return _PRR_P[len(_PRR_P) - 1]


@njit(cache=True, inline="always")
def delay_steps(p):
    """D: detection.latency in whole steps, rounded up (to 1e-9; latency 0: 0)."""
    return max(0, int(math.ceil(p.detection_latency / p.sim_dt - 1e-9)))


@njit(cache=True)
def ring_size(p):
    """Updates the ring holds: floor(D / update interval) + 2."""
    return delay_steps(p) // update_interval(p) + 2


@njit(cache=True)
def reception_step(p, v2x, ring, ring_k, held, held_at, ge_bad, order, cnt, x, v, cls, step,
                   seed):
    """The broadcast and its delivery at step ``step``: on an update step the rows of
    every blockage into the ring (ring [slots, blockages, width], ring_k the step each slot
    was computed at), then the delivery of the update computed D steps ago, if any, into
    held [ids, blockages, width] and held_at [ids, blockages] (ge_bad [ids]: the
    Gilbert-Elliott states). order, cnt, x [m], v [m/s], cls: the engine's layout."""
    every = update_interval(p)
    n_ring = ring.shape[0]
    if step % every == 0:
        u = step // every
        broadcast_rows(p, order, cnt, x, v, v2x[V2X_BLK], seed, u, ring[u % n_ring])
        ring_k[u % n_ring] = step
    k_u = step - delay_steps(p)
    if k_u >= 0 and k_u % every == 0:
        u = k_u // every
        deliver(p, v2x[V2X_READS], ring[u % n_ring], k_u, u, held, held_at, ge_bad, order,
                cnt, x, cls, seed)


@njit(cache=True)
def deliver(p, reads, rows, k_u, u, held, held_at, ge_bad, order, cnt, x, cls, seed):
    """Deliver update number u (rows [blockages, width], computed at step k_u) to every
    reader on the road (module docstring; arguments: reception_step)."""
    loss, burst, reach = p.detection_loss, p.detection_burst, p.detection_range
    sidelink = p.detection_profile == SIDELINK
    n_blk, width = rows.shape
    for ln in range(cnt.shape[0]):
        for k in range(1, cnt[ln] + 1):
            i = order[ln, k]
            if reads[cls[i]] == 0 or lost(seed, i, u, loss, burst, ge_bad):
                continue
            for b in range(n_blk):
                if rows[b, BC_VALID] != 0.0:
                    d = rows[b, BC_TAIL] - x[i]
                    if reach < math.inf and d > reach:
                        continue
                    if sidelink and uniform(seed, STREAM_V2X, i, DRAWS_PER_UPDATE * u + 1 + b
                                            ) >= sidelink_prr(max(0.0, d)):
                        continue
                for c in range(width):
                    held[i, b, c] = rows[b, c]
                held_at[i, b] = k_u


@njit(cache=True, inline="always")
def lost(seed, i, u, loss, burst, ge_bad):
    """Whether vehicle i misses update u: U1 < loss (burst +inf), else its Gilbert-Elliott
    state after this delivery's transition (good -> bad when U1 < loss / (burst (1 -
    loss)); bad stays bad when U1 < 1 - 1 / burst), updated in ge_bad[i] (1: bad)."""
    if burst == math.inf:
        return loss > 0.0 and uniform(seed, STREAM_V2X, i, DRAWS_PER_UPDATE * u) < loss
    u1 = uniform(seed, STREAM_V2X, i, DRAWS_PER_UPDATE * u)
    if ge_bad[i] == 0:
        if u1 < loss / (burst * (1.0 - loss)):
            ge_bad[i] = 1
    elif not u1 < 1.0 - 1.0 / burst:
        ge_bad[i] = 0
    return ge_bad[i] != 0


def _no_reading(p, v2x, held, held_at):
    return None


@by_road(_no_reading, on="v2x")
def reading(p, v2x, held, held_at):
    """What the lane-change phase reads (controller.phase, ``rx``): (held, held_at, the
    blockage table, dt [s], max_age [s]); None on the shared path (v2x None), which then
    passes no array per step (each such argument's reference counting costs the step loop
    4-6%: docs/performance.md)."""
    return (held, held_at, v2x[V2X_BLK], p.sim_dt, p.detection_max_age)


@njit(cache=True, inline="always")
def usable(held, held_at, i, b, step, dt, max_age):
    """Whether vehicle i's row b is usable at step: held, valid, and not older than
    max_age [s] (dt [s])."""
    return (held_at[i, b] >= 0 and held[i, b, BC_VALID] != 0.0
            and (step - held_at[i, b]) * dt <= max_age + AGE_EPS)


@njit(cache=True, inline="always")
def chosen(held, held_at, i, xi, step, dt, max_age):
    """The row vehicle i at xi [m] reads at step: the usable row with the smallest head
    x_h > xi, else the usable row with the largest x_h (ties: the lower row), else -1."""
    near = -1
    near_x = math.inf
    far = -1
    far_x = -math.inf
    for b in range(held_at.shape[1]):
        if not usable(held, held_at, i, b, step, dt, max_age):
            continue
        xh = held[i, b, BC_HEAD]
        if xi < xh < near_x:
            near = b
            near_x = xh
        if xh > far_x:
            far = b
            far_x = xh
    return near if near >= 0 else far


def _shared_read(rx, i, xi, t, road, bc):
    return None


@by_road(_shared_read, on="rx")
def read(rx, i, xi, t, road, bc):
    """Vehicle i's (at xi [m]) broadcast in the lane-change phase at t = step * dt [s] (rx:
    reading; compiled code only, never called with rx None): its row copied into ``bc``
    (an invalid one: valid = 0), and (the head tuple (valid, x_h, x_t, v_avg of the
    blockage's lane, v_avg of the lane next to it), ``road`` with that blockage's lane as
    the incident lane), as phase._context gives them on the shared path. An overload,
    typed only where called: the paper's lane-change phase, whose call is pruned, compiles
    none of it."""
    held, held_at, blk, dt, max_age = rx
    step = int(round(t / dt))
    b = chosen(held, held_at, i, xi, step, dt, max_age)
    lane = int(blk[max(b, 0), BLK_LANE])
    for c in range(bc.shape[0]):
        bc[c] = held[i, b, c] if b >= 0 else 0.0
    nl = bc.shape[0] - BC_SPEEDS
    adj = lane + 1 if lane + 1 < nl else max(lane - 1, 0)
    head = (bc[BC_VALID], bc[BC_HEAD], bc[BC_TAIL], bc[BC_SPEEDS + lane], bc[BC_SPEEDS + adj])
    return head, (road[0], road[1], road[2], road[3], road[4], road[5], road[6], float(lane))


@njit(cache=True)
def clear(ring_k, held_at, ge_bad):
    """No update computed (ring_k -1), no row held (held_at -1), every Gilbert-Elliott
    state good: a run's reception at t = 0."""
    for k in range(ring_k.shape[0]):
        ring_k[k] = -1
    for i in range(held_at.shape[0]):
        ge_bad[i] = 0
        for b in range(held_at.shape[1]):
            held_at[i, b] = -1


@njit(cache=True)
def age(held, held_at, i, step, dt, max_age):
    """Age [s] of vehicle i's information at step: (step - the latest step a usable row
    was computed at) * dt, +inf when it holds none usable."""
    latest = -1
    for b in range(held_at.shape[1]):
        if usable(held, held_at, i, b, step, dt, max_age):
            latest = max(latest, held_at[i, b])
    return math.inf if latest < 0 else (step - latest) * dt
