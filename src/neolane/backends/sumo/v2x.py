"""``Reception``: the per-vehicle V2X reception of a SUMO run (controller.reception, the
engine's rules and compiled helpers): the compiled ``v2x`` tuple, the ring of broadcast
updates and each vehicle's held rows, indexed by the controller's ids."""

from __future__ import annotations

import numpy as np

from neolane.controller import reception
from neolane.controller.broadcast import (
    BC_HEAD, BC_SPEEDS, BC_TAIL, BC_VALID, BLK_ID, BLK_KIND, BLK_VEHICLE,
)
from neolane.settings.geometry import Geometry

NO_RECEPTION = (np.zeros((1, 1, 1)), np.zeros(1, np.int64), np.zeros((1, 1, 1)),
                np.zeros((1, 1), np.int64), np.zeros(1, np.int64))
"""The reception arrays of :func:`adapter.decide_step` on the shared path (unused there;
the same types as :attr:`Reception.arrays`, so both paths share one signature)."""


class Reception:
    """The reception state of a run on the reception path (controller.reception.needed).

    :meth:`of` builds it (None on the shared path). spec: the RunSpec; p: its run
    record (controller.record.run_record, the engine's); v2x: reception.pack's; n_ids: the
    ids to hold rows for (grown with :meth:`grow`); incident_ids: the controller's id of
    each incident vehicle of spec.incident.all, in that order (the blockage table's
    vehicle ids; default: 0, 1, ...); force (of): take the path whenever there is a
    blockage (reception.pack), e.g. to compare an ideal reception with the shared
    broadcast.
    ``arrays`` = (ring, ring_k, held, held_at, ge_bad), as reception.reception_step takes
    them: no update computed, no row held, every Gilbert-Elliott state good at the start.
    """

    def __init__(self, spec, p, v2x: tuple, n_ids: int, incident_ids=None):
        self.v2x = v2x
        blk = v2x[reception.V2X_BLK]
        if incident_ids is not None:
            vehicles = np.nonzero(blk[:, BLK_KIND] == BLK_VEHICLE)[0]
            blk[vehicles, BLK_ID] = np.asarray(incident_ids, np.float64)
        n_blk = blk.shape[0]
        width = BC_SPEEDS + Geometry.of(spec).n_lanes
        n_ring = reception.ring_size(p)
        self.dt = float(spec.sim.dt)
        self.max_age = float(p["detection_max_age"])
        self.arrays = (np.zeros((n_ring, n_blk, width)), np.full(n_ring, -1, np.int64),
                       np.zeros((n_ids, n_blk, width)), np.full((n_ids, n_blk), -1, np.int64),
                       np.zeros(n_ids, np.int64))

    @classmethod
    def of(cls, spec, p, n_ids: int, incident_ids=None, force: bool = False):
        """A Reception where the run takes the reception path, else None."""
        v2x = reception.pack(spec, 0, force)
        return None if v2x is None else cls(spec, p, v2x, n_ids, incident_ids)

    def grow(self, cap: int) -> None:
        """Hold rows for ids < cap (new ids hold nothing)."""
        ring, ring_k, held, held_at, ge_bad = self.arrays
        n = held_at.shape[0]
        if cap <= n:
            return
        h = np.zeros((cap,) + held.shape[1:])
        h[:n] = held
        h_at = np.full((cap, held_at.shape[1]), -1, np.int64)
        h_at[:n] = held_at
        ge = np.zeros(cap, np.int64)
        ge[:n] = ge_bad
        self.arrays = (ring, ring_k, h, h_at, ge)

    def rows(self) -> list[dict]:
        """The latest update computed (one entry per blockage: valid, x_head, x_tail [m],
        v_avg per lane [m/s]); empty before the first."""
        ring, ring_k = self.arrays[0], self.arrays[1]
        if ring_k.max() < 0:
            return []
        return [row_dict(r) for r in ring[int(np.argmax(ring_k))]]

    def held_rows(self, i: int, step: int) -> list[dict | None]:
        """Vehicle i's held rows at step (per blockage: the row with ``computed_at``, the
        step it was computed at, and ``usable``: held, valid and not older than
        detection.max_age; None where it holds none)."""
        _, _, held, held_at, _ = self.arrays
        out = []
        for b in range(held_at.shape[1]):
            k = int(held_at[i, b])
            if k < 0:
                out.append(None)
                continue
            usable = reception.usable(held, held_at, i, b, step, self.dt, self.max_age)
            out.append({**row_dict(held[i, b]), "computed_at": k, "usable": bool(usable)})
        return out


def row_dict(r) -> dict:
    """A broadcast row (controller.broadcast's layout) as a dict: valid, x_head, x_tail
    [m], v_avg per lane [m/s]."""
    return {"valid": bool(r[BC_VALID]), "x_head": float(r[BC_HEAD]),
            "x_tail": float(r[BC_TAIL]), "v_avg": r[BC_SPEEDS:].tolist()}
