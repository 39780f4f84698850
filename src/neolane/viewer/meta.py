"""The road the viewer draws: its geometry, the incident and the speed scale [SI units].

Three sources, best first: a RunSpec (``RoadMeta.from_spec``: ``neolane run --view``,
``replay``, and ``neolane view`` with the resolved configuration a run writes beside its
trajectories, ``TRAJ.csv.config.toml``, or any ``--config FILE.toml``), and, for a bare
trajectory file, an estimate from the rows themselves (``infer``, documented there; the
page says that its geometry was inferred).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from neolane.codes import INCIDENT, RAMP


@dataclass(frozen=True)
class RoadMeta:
    """What the page needs to know about the road besides the trajectories.

    length [m]; n_lanes (lane 0 the rightmost); ramp_pos [m] of the off-ramp diverge on
    the right of lane 0 (None: no ramp) and fail_offset [m] (a routed vehicle not in lane
    0 at ramp_pos - fail_offset has failed); the incident vehicle's kind ('none',
    'stopped', 'slow'), lane and initial position [m]; v0 [m/s], the top of the speed
    colour scale; vehicle_length [m]; a title; source: how the geometry was learnt
    ('run', 'config FILE' or 'inferred from the trajectories')."""

    length: float
    n_lanes: int
    ramp_pos: float | None = None
    fail_offset: float = 10.0
    incident_kind: str = "none"
    incident_lane: int = 0
    incident_pos: float = 0.0
    v0: float = 20.0
    vehicle_length: float = 5.0
    title: str = ""
    source: str = "run"

    @classmethod
    def from_spec(cls, spec, title: str = "", source: str = "run") -> "RoadMeta":
        """The geometry of a ``RunSpec``."""
        return cls(length=spec.road.length, n_lanes=spec.road.n_lanes,
                   ramp_pos=spec.road.ramp_pos, fail_offset=spec.road.fail_offset,
                   incident_kind=spec.incident.kind, incident_lane=spec.incident.lane,
                   incident_pos=spec.incident.pos, v0=spec.idm.v0,
                   vehicle_length=spec.idm.length, title=title, source=source)

    @classmethod
    def infer(cls, fcd: dict, title: str = "") -> "RoadMeta":
        """An estimate from the trajectory columns alone (codes, as ``encode.codes``):
        n_lanes = highest lane + 1; length = the first multiple of 100 m above the largest
        position (a vehicle leaves when its front reaches the end); the off-ramp (only if
        some vehicle is routed to it) at the first multiple of 50 m above the largest
        position of a vehicle on route 'ramp' (it leaves by the ramp there); the
        incident vehicle from the 'incident' rows (stopped when it never moves); v0 = the
        largest speed rounded up to a whole m/s."""
        lane, pos, speed = fcd["lane"], fcd["pos"], fcd["speed"]
        ramp = fcd["route"] == RAMP
        inc = fcd["class"] == INCIDENT
        kind, inc_lane, inc_pos = "none", 0, 0.0
        if np.any(inc):
            first = np.flatnonzero(inc)[np.argmin(fcd["time"][inc])]
            kind = "stopped" if np.all(speed[inc] == 0.0) else "slow"
            inc_lane, inc_pos = int(lane[first]), float(pos[first])
        return cls(length=100.0 * (math.floor(float(pos.max()) / 100.0) + 1),
                   n_lanes=int(lane.max()) + 1,
                   ramp_pos=50.0 * (math.floor(float(pos[ramp].max()) / 50.0) + 1)
                   if np.any(ramp) else None,
                   incident_kind=kind, incident_lane=inc_lane, incident_pos=inc_pos,
                   v0=max(1.0, float(math.ceil(speed.max()))), title=title,
                   source="inferred from the trajectories")

    def to_dict(self) -> dict:
        """A JSON-ready dict of the fields."""
        return dataclasses.asdict(self)
