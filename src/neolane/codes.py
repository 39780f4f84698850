"""Integer codes shared by every part of the package (no dependencies)."""

HUMAN, CAV, INCIDENT = 0, 1, 2
"""Driver classes (``class`` column of trajectories)."""
N_CLASSES = 3

MAIN, RAMP, FAILED = 0, 1, 2
"""Routes: through traffic, routed to the off-ramp, routed but failed (now through)."""

REASON_SPEED, REASON_MANDATORY, REASON_DOWNSTREAM = 0, 1, 2
"""Lane-change reasons: which weighted term of the incentive dominates."""
REASONS = ("speed", "mandatory", "downstream")
