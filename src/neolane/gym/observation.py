"""The observation of one CAV: a row of float32 features, SI units.

Own state: present (1 in a filled row, 0 in an empty one), lane (0 = rightmost), speed
[m/s], position [m], ready (1 when its decision is taken at this step: cooldown over, and
for a routed vehicle before its failure point), routed (1 while heading for the off-ramp),
ramp_distance (ramp position - position [m] while routed, else 0). The incident broadcast
as the CAV receives it (controller.broadcast): bc_valid, head_distance and tail_distance
(x_h - position, x_t - position [m]; 0 while invalid). Then for each of the lanes right
(lane - 1), own and left (lane + 1): exists, the bumper-to-bumper gap to the leader and to
the follower [m] (leader: the first vehicle ahead, follower: the first at or behind the
CAV's position, as the lane-change model sees them; clipped to ``view``; an absent one
counts as at ``view``, a leader at v0 and a follower at 0 m/s), their speeds [m/s], and the
broadcast's v_avg of that lane [m/s] (0 while invalid); a missing lane's features are 0.
Speeds are clipped to [0, 2 v0], distances to [-road length, road length].
"""

from __future__ import annotations

import numpy as np

SIDES = ("right", "own", "left")
OWN = ("present", "lane", "speed", "pos", "ready", "routed", "ramp_distance", "bc_valid",
       "head_distance", "tail_distance")
PER_SIDE = ("exists", "lead_gap", "lead_speed", "follow_gap", "follow_speed", "v_avg")
FEATURES = OWN + tuple(f"{side}_{name}" for side in SIDES for name in PER_SIDE)
"""Feature names of an observation row, in order."""
N_FEATURES = len(FEATURES)
(PRESENT, LANE, SPEED, POS, READY, ROUTED, RAMP_DISTANCE, BC_VALID, HEAD_DISTANCE,
 TAIL_DISTANCE) = range(len(OWN))
SIDE0 = len(OWN)
"""Features of side k (0 right, 1 own, 2 left) start at SIDE0 + k * len(PER_SIDE)."""
EXISTS, LEAD_GAP, LEAD_SPEED, FOLLOW_GAP, FOLLOW_SPEED, V_AVG = range(len(PER_SIDE))

ACTIONS = ("keep", "left", "right")
"""Action codes of a CAV: 0 keep its lane, 1 change left (lane + 1), 2 change right."""
DIRECTIONS = np.array([0, 1, -1], np.int64)
"""The lane change (+1 left, -1 right) of each action code."""

NONE, EXECUTED, REFUSED, IGNORED = range(4)
"""Outcome of a CAV's action at a step (info["outcome"]): no change asked; the change was
made; refused as unsafe (MOBIL's safety criterion, at the decision or at its re-check
against the changes ahead); ignored (the CAV was not ready, or there is no such lane)."""


def bounds(spec, view: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of an observation row for a RunSpec, float32 [N_FEATURES]."""
    d = spec.road.length
    vmax = 2.0 * spec.idm.v0
    low = np.zeros(N_FEATURES, np.float32)
    high = np.zeros(N_FEATURES, np.float32)
    own = {"present": (0, 1), "lane": (0, spec.road.n_lanes - 1), "speed": (0, vmax),
           "pos": (0, d), "ready": (0, 1), "routed": (0, 1), "ramp_distance": (-d, d),
           "bc_valid": (0, 1), "head_distance": (-d, d), "tail_distance": (-d, d)}
    side = {"exists": (0, 1), "lead_gap": (-spec.idm.length, view), "lead_speed": (0, vmax),
            "follow_gap": (-spec.idm.length, view), "follow_speed": (0, vmax),
            "v_avg": (0, vmax)}
    for j, name in enumerate(FEATURES):
        lo, hi = own[name] if name in own else side[name.split("_", 1)[1]]
        low[j], high[j] = lo, hi
    return low, high
