"""Flat layouts shared by the compiled engine and its Python callers.

RUN_DTYPE: one record of scalar parameters per run. WEIGHT_COLUMNS: the per-class weight
matrix of a run. Metric columns: per-class accumulators written by the kernel.
"""

import numpy as np

from neolane.codes import (  # noqa: F401  (re-exported for the engine's callers)
    CAV, FAILED, HUMAN, INCIDENT, MAIN, N_CLASSES, RAMP, REASON_DOWNSTREAM, REASON_MANDATORY,
    REASON_SPEED, REASONS,
)

INCIDENT_NONE, INCIDENT_STOPPED, INCIDENT_SLOW = 0, 1, 2


RUN_DTYPE = np.dtype([
    ("length", "f8"), ("n_lanes", "i8"), ("ramp_pos", "f8"),
    ("fail_offset", "f8"), ("veh_len", "f8"),
    ("v0", "f8"), ("T", "f8"), ("a", "f8"), ("b", "f8"), ("delta", "f8"), ("s0", "f8"),
    ("noise", "f8"),
    ("threshold", "f8"), ("b_safe", "f8"), ("b_safe_ego", "f8"), ("cooldown", "f8"),
    ("anneal", "f8"),
    ("x_safe", "f8"),
    ("inc_kind", "i8"), ("inc_lane", "i8"), ("inc_pos", "f8"), ("inc_speed", "f8"),
    ("sigma_x", "f8"), ("sigma_v", "f8"), ("bc_period", "f8"), ("bc_window", "f8"),
    ("queue_speed", "f8"), ("queue_gap", "f8"),
    ("use_bc", "i8"), ("dt", "f8"), ("n_steps", "i8"), ("stop_on_exit", "i8"),
])

WEIGHT_COLUMNS = ("lambda_s", "lambda_p", "lambda_d", "lambda_m", "realign")
"""Columns of the per-class weight matrix [N_CLASSES, 5] (realign as 0.0 / 1.0)."""

# per-class accumulator columns (class c occupies [c * N_PER_CLASS, (c + 1) * N_PER_CLASS))
SPEED_SUM, VEH_STEPS, ENTERED, EXITED_END, EXITED_RAMP, LANE_CHANGES, ROUTED, FAILURES = range(8)
N_PER_CLASS = 8
# run-level columns after the two counted classes (humans, CAVs)
_BASE = 2 * N_PER_CLASS
T_END, RELEASED, WAITING, GUARD, REDUCED_INSERT, INCIDENT_EXIT = range(_BASE, _BASE + 6)
N_METRICS = _BASE + 6

FCD_COLUMNS = ("time", "id", "lane", "pos", "speed", "accel", "class", "route")
LC_COLUMNS = ("time", "id", "from", "to", "pos", "reason")
