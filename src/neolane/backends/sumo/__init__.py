"""SUMO backend: neolane's lane-change controllers inside Eclipse SUMO.

- :func:`run_sumo` (``run_sumo(spec, seeds) -> ndarray [len(seeds), layout.N_METRICS]``):
  the engine's runs in SUMO with the same arrivals (``arrivals.schedule``), the same
  controller and the same metric columns (neolane.accounting's rules), so
  ``metrics.run_metrics`` works on each row.
- :class:`NeoController`: the controller in your own libsumo / TraCI loop.
- :func:`decide_lane_changes`: one step's decisions on a state you give it.

SUMO settings: SUMO's IDM (``carFollowModel="IDM"``, the spec's a, b, T, s0 as minGap, v0 as
maxSpeed and desiredMaxSpeed, delta, length, speedFactor 1, no speed deviation; IDM
``stepping`` = dt, i.e. one integration step per simulation step), ``--step-length dt``,
``--step-method.ballistic``, ``--time-to-teleport -1``, ``--eager-insert`` (a blocked
lane does not block the other lanes' insertions: per-lane queues, like the engine).
Every lane change of a counted vehicle is decided by our controller (the engine's own
compiled lane-change phase, ``controller.phase.lane_change_phase``, called from
:func:`decide_step`) on the state read from variable subscriptions, and
requested with ``changeLane``; SUMO's own lane changing is off
(:data:`LANE_CHANGE_MODE_NEO`). The broadcast is the engine's
(``controller.broadcast.update_broadcast``) on the engine's lane layout; with several
blockages or a V2X reception other than ideal, the engine's reception
(``controller.reception``: latency, loss, bursts, range, max age, the sidelink PRR), each
CAV deciding with its own held rows (:class:`Reception`). Incidents (every vehicle of
``incident.all``) appear at their start where their place is free and are removed at
their end (``incidents``). Acceleration noise is *not* reproduced (runs are noise-free; a
warning is issued when ``idm.accel_noise > 0``).
On a corridor road (settings.geometry: on-ramps, off-ramps, closures; the network of
``backends.sumo_network``) SUMO's lanes and positions are mapped to the simulation's
(lane 0 the acceleration lane where there are on-ramps), the decisions and the broadcast
get the engine's compiled geometry, arrivals enter at their entrance, each routed
vehicle leaves at its own off-ramp, and the lane-end waits are counted by the engine's
rule (``adapter.end_waits``).
See docs/validation.md for the measured differences with the engine.

One module per job: ``adapter`` (decide_step, the compiled adapter), ``controller``
(NeoController), ``decisions`` (decide_lane_changes), ``harness`` (run_sumo, run_one, the
insertion, the vehicle types), ``incidents`` (the incident vehicles: ids, route-file
entries, removal at their end), ``v2x`` (Reception: the per-vehicle reception state),
``access`` (libsumo, imported lazily inside the functions,
so importing this package needs only numpy and numba; the ``sumo`` binary).
"""

from neolane.backends.sumo.access import import_sumo, sumo_binary
from neolane.backends.sumo.adapter import decide_step
from neolane.backends.sumo.controller import LANE_CHANGE_MODE_NEO, NeoController
from neolane.backends.sumo.decisions import decide_lane_changes
from neolane.backends.sumo.harness import (
    LC_ASSERTIVE, run_one, run_sumo, types_file, vehicle_id, vtype_xml,
)
from neolane.backends.sumo.incidents import INCIDENT_ID, incident_id
from neolane.backends.sumo.v2x import Reception

__all__ = ["run_sumo", "run_one", "NeoController", "decide_lane_changes", "decide_step",
           "LANE_CHANGE_MODE_NEO", "LC_ASSERTIVE", "INCIDENT_ID", "incident_id", "Reception",
           "import_sumo", "sumo_binary", "vtype_xml", "types_file", "vehicle_id"]
