"""The incident vehicles of a SUMO run (spec.incident.all; docs/model.md, "Incidents with
a lifetime"): their SUMO ids, their vTypes, routes and vehicles in the route file, and
their removal at their end.

- Incident k of spec.incident.all is the SUMO vehicle :func:`incident_id` (k) (vType and,
  where it does not start on the first main edge, route of the same id), departing at its
  start at its place (lane, pos) with speed 0 (stopped: with a stop there for the rest of
  the run) or its speed (slow: maxSpeed its speed), never changing lanes.
- It appears when its place is free: SUMO's insertion check ``insertionChecks="collision"``
  (traffic approaching brakes for it as for any stopped or slow vehicle, as in the
  engine) refuses it while a vehicle of its lane is within idm.length + idm.s0 of pos (the
  engine's rule: within idm.length), and SUMO tries again at every step
  (``--eager-insert``).
- At its end (end <= t + 1e-9, t the state's time) it is removed (``vehicle.remove``)
  before the state at t is observed, as the engine removes it before the step at t; one
  still waiting to appear then never appears, one gone by the road end is gone already.
"""

from __future__ import annotations

import math

from neolane.settings import RunSpec
from neolane.sumo_names import road_layout

INCIDENT_ID = "incident"
"""SUMO id (and vType, and route where it does not start on the first main edge) of the
first incident vehicle; the further ones are ``incident1``, ``incident2``, ..."""
TIME_EPS = 1e-9
"""[s] tolerance of the end test (engine.incidents' TIME_EPS)."""
STOP_DURATION = 1e9
"""[s] duration of a stopped incident vehicle's stop (it stands until removed)."""


def incident_id(k: int) -> str:
    """SUMO id of incident vehicle k of spec.incident.all."""
    return INCIDENT_ID if k == 0 else f"{INCIDENT_ID}{k}"


def incident_ids(spec: RunSpec) -> list[str]:
    """SUMO ids of every incident vehicle of spec.incident.all, in that order."""
    return [incident_id(k) for k in range(len(spec.incident.all))]


def route_lines(spec: RunSpec, vtype, through: str) -> tuple[list[str], list[str]]:
    """The route file's lines of the incident vehicles: (their vTypes and routes, their
    vehicles sorted by start). vtype(spec, vid, max_speed): a vType line
    (harness.vtype_xml); through: the route id along the whole main road."""
    lay = road_layout(spec)
    defs, vehicles = [], []
    for k, inc in sorted(enumerate(spec.incident.all), key=lambda ki: ki[1].start):
        vid = incident_id(k)
        e = lay.main[lay.edge_at(inc.pos)]
        route = through
        if lay.edge_at(inc.pos) != 0:
            route = vid
            defs.append(f'    <route id="{vid}" edges="{" ".join(lay.route(inc.pos))}"/>')
        stopped = inc.kind == "stopped"
        defs.append(vtype(spec, vid, spec.idm.v0 if stopped else inc.speed))
        pos = inc.pos - e.start
        index = inc.lane - e.lane0
        vehicle = (f'    <vehicle id="{vid}" type="{vid}" route="{route}" '
                   f'depart="{inc.start!r}" departLane="{index}" departPos="{pos!r}" '
                   f'departSpeed="{0.0 if stopped else inc.speed!r}" '
                   'insertionChecks="collision"')
        if stopped:
            vehicles.append(vehicle + ">")
            vehicles.append(f'        <stop lane="{e.id}_{index}" '
                            f'startPos="{max(0.0, pos - 1.0)!r}" endPos="{pos!r}" '
                            f'duration="{STOP_DURATION:g}"/>')
            vehicles.append("    </vehicle>")
        else:
            vehicles.append(vehicle + "/>")
    return defs, vehicles


def ends(spec: RunSpec) -> dict[str, float]:
    """{SUMO id: end [s]} of the incident vehicles with an end."""
    return {incident_id(k): inc.end for k, inc in enumerate(spec.incident.all)
            if inc.end is not None and inc.end < math.inf}


def remove_ended(ctl, pending: dict[str, float], t: float) -> None:
    """Remove every incident vehicle of ``pending`` ({SUMO id: end [s]}, updated) whose end
    has come by t [s] (module docstring) through the NeoController ctl."""
    for vid, end in list(pending.items()):
        if end > t + TIME_EPS:
            continue
        del pending[vid]
        i = ctl.index.get(vid)
        if i is None or not ctl.done[i]:  # on the road, or still waiting to appear
            ctl.remove(vid)
