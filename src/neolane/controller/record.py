"""The compiled record of a run, derived from the settings schema.

RUN_DTYPE has one field ``section_name`` per compiled setting of the run's sections
(``idm_v0``, ``lc_x_safe``, ...) plus DERIVED fields; WEIGHT_COLUMNS are the compiled
fields of a driver-class section, one row per class in the matrix of
:func:`pack_weights`. Encodings: numbers as themselves (None as +inf), bools as 0 / 1,
choices as their index in the setting's choices.
"""

from __future__ import annotations

import math

import numpy as np

from neolane.codes import CAV, HUMAN, INCIDENT_KINDS, N_CLASSES
from neolane.settings import PER_CLASS, SPEC_SETTINGS, RunSpec, Setting, Weights


def _dtype(s: Setting) -> str:
    return "f8" if s.type is float else "i8"


def encode(s: Setting, value) -> float | int:
    """A setting's value as the compiled simulators read it."""
    if value is None:
        return math.inf
    if s.choices:
        return s.choices.index(value)
    if s.type is bool:
        return int(value)
    return value


RECORD_SETTINGS = [s for s in SPEC_SETTINGS if s.compiled and s.section not in PER_CLASS]
"""Compiled settings of the run record, in declaration order."""

DERIVED = (
    ("use_bc", "i8", lambda spec: spec.reads_broadcast),
    ("n_steps", "i8", lambda spec: spec.sim.n_steps),
    ("drain_steps", "i8", lambda spec: spec.sim.drain_steps),
)
"""Record fields computed from several settings: (name, dtype, function of the spec).
use_bc: RunSpec.reads_broadcast; n_steps: steps of the
horizon; drain_steps: SimParams.drain_steps."""

RUN_DTYPE = np.dtype([(f"{s.section}_{s.name}", _dtype(s)) for s in RECORD_SETTINGS]
                     + [(name, dt) for name, dt, _ in DERIVED])

WEIGHT_SETTINGS = [s for s in SPEC_SETTINGS if s.compiled and s.section == PER_CLASS[0]]
WEIGHT_COLUMNS = tuple(s.name for s in WEIGHT_SETTINGS)
"""Columns of the per-class matrix [N_CLASSES, N_WEIGHTS] (all as floats)."""
N_WEIGHTS = len(WEIGHT_COLUMNS)


def pack_run(spec: RunSpec) -> np.ndarray:
    """The RUN_DTYPE record of a spec (a 0-d structured array)."""
    r = np.zeros((), RUN_DTYPE)
    for s in RECORD_SETTINGS:
        r[f"{s.section}_{s.name}"] = encode(s, getattr(getattr(spec, s.section), s.name))
    for name, _, value in DERIVED:
        r[name] = value(spec)
    return r


def run_record(spec: RunSpec):
    """The run record the kernel reads (pack_run), its incident fields
    those of the first incident vehicle (spec.incident.all; kind none: a run with none)."""
    p = pack_run(spec)[()]
    incs = spec.incident.all
    if spec.incident.kind == "none" and incs:
        first = incs[0]
        p["incident_kind"] = INCIDENT_KINDS.index(first.kind)
        p["incident_lane"] = first.lane
        p["incident_pos"] = first.pos
        p["incident_speed"] = first.speed
    return p


def class_row(weights: Weights) -> list[float]:
    """A driver-class section as a row of the per-class matrix (WEIGHT_COLUMNS)."""
    return [encode(s, getattr(weights, s.name)) for s in WEIGHT_SETTINGS]


def pack_weights(spec: RunSpec) -> np.ndarray:
    """The per-class matrix [N_CLASSES, len(WEIGHT_COLUMNS)]: rows human, CAV, incident
    (the incident vehicle never changes lanes: its row is zero)."""
    w = np.zeros((N_CLASSES, len(WEIGHT_COLUMNS)))
    for c, section in ((HUMAN, spec.human), (CAV, spec.cav)):
        w[c] = class_row(section)
    return w


def column(name: str) -> int:
    """Index of a WEIGHT_COLUMNS entry (for the compiled code's constants)."""
    return WEIGHT_COLUMNS.index(name)
