"""Integer codes shared by every part of the package (no dependencies): the codes the
compiled simulators use, and every name tuple whose index is a compiled code (a setting
with such choices is compiled as the index of its value)."""

HUMAN, CAV, INCIDENT = 0, 1, 2
"""Driver classes (``class`` column of trajectories)."""
N_CLASSES = 3

MAIN, RAMP, FAILED = 0, 1, 2
"""Routes: through traffic, routed to the off-ramp, routed but failed (now through)."""

REASON_SPEED, REASON_MANDATORY, REASON_DOWNSTREAM = 0, 1, 2
"""Lane-change reasons: which weighted term of the incentive dominates."""
REASONS = ("speed", "mandatory", "downstream")

LANE_CHANGE_MODELS = ("mobil", "mobil-keep-right")
"""Lane-change models (``lc.lc_model``): mobil: MOBIL with NEO's downstream and mandatory
terms (the paper's generalised incentive); mobil-keep-right: the same with the asymmetric
'European' rules of Kesting, Treiber and Helbing (2007): keep-right bias and no passing on
the right. ``controller.models.local_incentive`` dispatches on the code."""
MOBIL, MOBIL_KEEP_RIGHT = range(len(LANE_CHANGE_MODELS))

INCIDENT_KINDS = ("none", "stopped", "slow")
"""Incident kinds (``incident.kind``)."""
DOWNSTREAM_SCOPES = ("all", "incident-lane", "leaving")
"""Scopes of the downstream term (``lc.downstream_scope``)."""
NOISE_SCALINGS = ("sqrt-dt", "per-step")
"""Scalings of the acceleration noise with the step (``idm.noise_scaling``)."""
V2X_PROFILES = ("ideal", "sidelink", "cellular")
"""V2X reception profiles (``detection.profile``; their numbers: settings.spec.V2X_PROFILE_VALUES,
docs/model.md): ideal: every reading vehicle holds every update at once (the paper's)."""
