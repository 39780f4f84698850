"""The observation of one CAV: a row of float32 features, SI units.

Own state: present (1 in a filled row, 0 in an empty one), lane (0 = rightmost; with
on-ramps lane 0 is the acceleration lane), speed [m/s], position [m], ready (1 when its
decision is taken at this step: cooldown over, and for a routed vehicle before its failure
point), routed (1 while heading for an off-ramp), ramp_distance (its off-ramp's position -
position [m] while routed, else 0). The incident broadcast as the CAV receives it
(controller.broadcast; on a corridor road without an incident vehicle, the first closure):
bc_valid, head_distance and tail_distance (x_h - position, x_t - position [m]; 0 while
invalid). Then for each of the lanes right (lane - 1), own and left (lane + 1): exists (1
when a change into the lane is possible at the CAV's position: on a corridor road the lane
exists there, controller.lanes.exists; own: 1), the bumper-to-bumper gap to the leader and
to the follower [m] (leader: the first vehicle ahead, follower: the first at or behind the
CAV's position, as the lane-change model sees them: on a corridor road within the lane's
stretch, the lane-end obstacle, stopped with its rear at the stretch's end, when there is
no leader there; clipped to ``view``; an absent one counts as at ``view``, a leader at v0
and a follower at 0 m/s), their speeds [m/s], and the broadcast's v_avg of that lane [m/s]
(0 while invalid); a missing lane's features are 0.

Then, on every road, bc_age (AGE): the age [s] of the CAV's broadcast information at the
step, (step - the step its newest usable row was computed at) * dt
(controller.reception.age), clipped to [0, sim.horizon]: no usable information (an
invalid broadcast, nothing received, or all it holds older than detection.max_age) reads
as sim.horizon. On the shared path (ideal reception, one blockage) that is the time since
the shared broadcast's last update, (step mod the update interval) * dt, while it is
valid, else sim.horizon: what the reception path gives with an ideal reception. On the
reception path (controller.reception: a reception that is not ideal, or several
blockages) bc_valid, head_distance, tail_distance and the lanes' v_avg are those of the
row the CAV itself reads (reception.chosen, as its lane-change decision reads it); a CAV
holding no usable row sees an invalid broadcast.

On a corridor road (not ``Geometry.plain``) two features follow (CORRIDOR; the paper's
road keeps FEATURES + AGE): mandatory_distance, the distance [m] from the CAV to its
nearest mandatory point as the controller's gap seeking sees it (controller.lanes.context,
SEEK_FAIL): the end of its lane's stretch (an acceleration lane's end, a closure's start;
nothing subtracted: the lane-end obstacle's rear) or, routed and outside its off-ramp's
lane, the off-ramp's failure point (ramp position - road.fail_offset), the nearer; the
road length when there is none. mandatory_direction: the change that point asks for (-1
right, +1 left, 0 none; SEEK_DIR).
Speeds are clipped to [0, 2 v0], distances to [-road length, road length], the age to
[0, sim.horizon].
"""

from __future__ import annotations

import numpy as np

from neolane.settings.geometry import Geometry

SIDES = ("right", "own", "left")
OWN = ("present", "lane", "speed", "pos", "ready", "routed", "ramp_distance", "bc_valid",
       "head_distance", "tail_distance")
PER_SIDE = ("exists", "lead_gap", "lead_speed", "follow_gap", "follow_speed", "v_avg")
FEATURES = OWN + tuple(f"{side}_{name}" for side in SIDES for name in PER_SIDE)
"""The names of the first N_FEATURES features of every row, in order (then AGE, then on
a corridor road CORRIDOR: features)."""
N_FEATURES = len(FEATURES)
(PRESENT, LANE, SPEED, POS, READY, ROUTED, RAMP_DISTANCE, BC_VALID, HEAD_DISTANCE,
 TAIL_DISTANCE) = range(len(OWN))
SIDE0 = len(OWN)
"""Features of side k (0 right, 1 own, 2 left) start at SIDE0 + k * len(PER_SIDE)."""
EXISTS, LEAD_GAP, LEAD_SPEED, FOLLOW_GAP, FOLLOW_SPEED, V_AVG = range(len(PER_SIDE))
AGE = ("bc_age",)
"""The feature every row has after FEATURES: the age [s] of the broadcast information."""
BC_AGE = N_FEATURES
CORRIDOR = ("mandatory_distance", "mandatory_direction")
"""The features a corridor road's rows have after FEATURES + AGE."""
MANDATORY_DISTANCE, MANDATORY_DIRECTION = range(BC_AGE + 1, BC_AGE + 1 + len(CORRIDOR))

ACTIONS = ("keep", "left", "right")
"""Action codes of a CAV: 0 keep its lane, 1 change left (lane + 1), 2 change right."""
DIRECTIONS = np.array([0, 1, -1], np.int64)
"""The lane change (+1 left, -1 right) of each action code."""

NONE, EXECUTED, REFUSED, IGNORED = range(4)
"""Outcome of a CAV's action at a step (info["outcome"]): no change asked; the change was
made; refused as unsafe (MOBIL's safety criterion, at the decision or at its re-check
against the changes ahead); ignored (the CAV was not ready, or there is no such lane)."""


def features(spec) -> tuple:
    """The feature names of a RunSpec's rows: FEATURES + AGE on the paper's road, FEATURES
    + AGE + CORRIDOR on a corridor road."""
    return FEATURES + AGE + (() if Geometry.of(spec).plain else CORRIDOR)


def action_mask(obs: np.ndarray) -> np.ndarray:
    """The actions the environment may execute, bool [..., len(ACTIONS)] of observation
    rows [..., n_features]: keep always, left / right when the CAV is ready and the lane
    exists at its position (a request outside the mask is IGNORED; one inside it is still
    made only when safe)."""
    ready = obs[..., READY] == 1.0
    side = lambda k: obs[..., SIDE0 + k * len(PER_SIDE) + EXISTS] == 1.0  # noqa: E731
    return np.stack([np.ones_like(ready), ready & side(2), ready & side(0)], axis=-1)


def bounds(spec, view: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of an observation row for a RunSpec, float32 [len(features(spec))]."""
    d = spec.road.length
    vmax = 2.0 * spec.idm.v0
    names = features(spec)
    low = np.zeros(len(names), np.float32)
    high = np.zeros(len(names), np.float32)
    own = {"present": (0, 1), "lane": (0, Geometry.of(spec).n_lanes - 1), "speed": (0, vmax),
           "pos": (0, d), "ready": (0, 1), "routed": (0, 1), "ramp_distance": (-d, d),
           "bc_valid": (0, 1), "head_distance": (-d, d), "tail_distance": (-d, d),
           "bc_age": (0, spec.sim.n_steps * spec.sim.dt),
           "mandatory_distance": (0, d), "mandatory_direction": (-1, 1)}
    side = {"exists": (0, 1), "lead_gap": (-spec.idm.length, view), "lead_speed": (0, vmax),
            "follow_gap": (-spec.idm.length, view), "follow_speed": (0, vmax),
            "v_avg": (0, vmax)}
    for j, name in enumerate(names):
        lo, hi = own[name] if name in own else side[name.split("_", 1)[1]]
        low[j], high[j] = lo, hi
    return low, high
