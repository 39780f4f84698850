"""The road as data: on-ramps, off-ramps and lane closures of a straight highway, and the
lane geometry they give (docs/model.md, "Corridor roads").

A road with on-ramps has an acceleration lane 0 on the right that exists only along each
on-ramp's acceleration lane; its main lanes are then 1..n_lanes. Without on-ramps the
main lanes are 0..n_lanes - 1, as on the paper's road. Every lane index here and in the
settings (incident.lane, a closure's lane) is the simulation's lane index, the one the
outputs show. A closure removes a main lane over [start, end); one that ends at the road
end is a lane drop.

OnRamp, OffRamp and Closure are the entries of the list settings road.onramps,
road.offramps and road.closures: each field is a setting (unit, range), checked when an
entry is made.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from neolane.settings.schema import REQUIRED, Section, setting

ONRAMP_END, CLOSURE_START = 1, 2
"""Causes of a lane end ahead of a vehicle (the stretch of its lane ends there)."""
(G_LANES, G_WIDTH, G_N_OFF, G_N_ENTR, G_SEG, G_OFF, G_ENTR, G_BLK_LANE,
 G_BLK_POS) = range(9)
N_HEADER = 9
"""The header of Geometry.compiled(): its entries' indices, its length."""
S_LO, S_HI, S_DIST, S_CAUSE, S_SEEK, S_SIDE_RIGHT, S_SIDE_LEFT = range(7)
SEG_FIELDS = 7
"""The fields of a stretch in Geometry.compiled(), their number."""


@dataclass(frozen=True)
class OnRamp(Section):
    """An on-ramp: its acceleration lane (lane 0) over [pos, pos + length) [m], and its
    own demand ``inflow`` [veh/h], entering at pos."""

    LABEL = "onramp"
    pos: float = setting(REQUIRED, "m", "start of the acceleration lane, where the ramp's "
                         "vehicles enter", type=float, range="[0, 1e6]")
    length: float = setting(REQUIRED, "m", "length of the acceleration lane", type=float,
                            range="(0, 1e6]")
    inflow: float = setting(REQUIRED, "veh/h", "the ramp's demand", type=float,
                            range="(0, 10000]")


@dataclass(frozen=True)
class OffRamp(Section):
    """An off-ramp diverging at ``pos`` [m] on the right of the rightmost lane there;
    ``share``: the probability that an entering vehicle is routed to it."""

    LABEL = "offramp"
    pos: float = setting(REQUIRED, "m", "the diverge, on the right of the rightmost lane "
                         "there", type=float, range="(0, 1e6]")
    share: float = setting(REQUIRED, "", "probability that an entering vehicle is routed to "
                           "it", type=float, range="[0, 1]")


@dataclass(frozen=True)
class Closure(Section):
    """A main lane ``lane`` closed over [start, end) [m] (a work zone; end = the road
    length: a lane drop)."""

    LABEL = "closure"
    lane: int = setting(REQUIRED, "", "the closed main lane (with on-ramps 1..n_lanes, "
                        "else 0..n_lanes - 1)", type=int, range="[0, 16]")
    start: float = setting(REQUIRED, "m", "start of the closure", type=float,
                           range="[0, 1e6]")
    end: float = setting(REQUIRED, "m", "its end (the road length: a lane drop)",
                         type=float, range="(0, 1e6]")


@dataclass(frozen=True)
class Geometry:
    """The lanes of a road and where vehicles enter and leave it.

    n_lanes: lanes in the simulation (main lanes + the acceleration lane, when any);
    aux: 1 when lane 0 is the acceleration lane, else 0; stretches: (lane, start, end)
    [m], one per stretch where a lane exists, sorted by lane then start (end = length:
    to the road end); entrances: (lane, pos) [m] where arrivals enter, the main lanes
    open at x = 0 in lane order, then each on-ramp's; offramps: (pos [m], lane, share)
    sorted by pos, the lane the ramp is reached from; blockage: (lane, pos) of the first
    closure's start, or None; plain: the paper's road (no on-ramp, no closure, at most
    the one off-ramp of road.ramp_pos from lane 0), which the engine simulates without
    the geometry (geo None)."""

    length: float
    n_lanes: int
    aux: int
    stretches: tuple
    entrances: tuple
    offramps: tuple
    onramps: tuple
    closures: tuple
    plain: bool
    blockage: tuple | None = None

    @classmethod
    def build(cls, length: float, n_lanes: int, onramps=(), offramps=(), closures=(),
              plain_ramp: float | None = None, plain_share: float = 0.0) -> "Geometry":
        """The geometry of a road of ``length`` [m] and ``n_lanes`` main lanes; plain_ramp,
        plain_share: the paper's single off-ramp (road.ramp_pos, demand.routed_share)."""
        onramps = tuple(sorted(onramps, key=lambda r: r.pos))
        closures = tuple(sorted(closures, key=lambda c: (c.lane, c.start)))
        aux = 1 if onramps else 0
        nl = n_lanes + aux
        stretches = [(0, r.pos, r.pos + r.length) for r in onramps]
        for lane in range(aux, nl):
            start = 0.0
            for c in (c for c in closures if c.lane == lane):
                if c.start > start:
                    stretches.append((lane, start, c.start))
                start = max(start, c.end)
            if start < length:
                stretches.append((lane, start, length))
        stretches.sort()
        geo = cls(length, nl, aux, tuple(stretches), (), (), onramps, closures,
                  plain=not onramps and not closures and not offramps)
        entrances = tuple((lane, 0.0) for lane in range(aux, nl) if geo.exists(lane, 0.0))
        entrances += tuple((0, r.pos) for r in onramps)
        ramps = [(r.pos, r.share) for r in offramps]
        if plain_ramp is not None and plain_ramp < length:
            ramps.append((plain_ramp, plain_share))
        ramps.sort()
        out = tuple((pos, geo.rightmost(pos), share) for pos, share in ramps)
        blockage = None
        if closures:
            first = min(closures, key=lambda c: c.start)
            blockage = (first.lane, first.start)
        return dataclasses.replace(geo, entrances=entrances, offramps=out, blockage=blockage)

    @classmethod
    def of(cls, spec) -> "Geometry":
        """The geometry of a RunSpec's road."""
        r = spec.road
        return cls.build(r.length, r.n_lanes, r.onramps, r.offramps, r.closures,
                         r.ramp_pos, spec.demand.routed_share)

    def exists(self, lane: int, x: float) -> bool:
        """Whether lane ``lane`` exists at position x [m] (start <= x < end; a lane to the
        road end also at x >= length)."""
        return self.stretch(lane, x) is not None

    def stretch(self, lane: int, x: float) -> tuple | None:
        """The (lane, start, end) stretch of ``lane`` holding x [m], or None."""
        for s in self.stretches:
            if s[0] == lane and s[1] <= x and (x < s[2] or s[2] >= self.length):
                return s
        return None

    def lane_end(self, lane: int, x: float) -> float:
        """Where the stretch of ``lane`` holding x ends [m]; +inf when it runs to the road
        end (the road end is an exit, not an obstacle)."""
        s = self.stretch(lane, x)
        return math.inf if s is None or s[2] >= self.length else s[2]

    def rightmost(self, x: float) -> int:
        """The lowest lane that exists at x [m] (-1: none)."""
        return next((ln for ln in range(self.n_lanes) if self.exists(ln, x)), -1)

    def exit_distance(self, lane: int, x: float) -> int:
        """Lanes between ``lane`` and the nearest lane that exists at x [m] (0: it exists
        there; n_lanes: none does)."""
        return min((abs(ln - lane) for ln in range(self.n_lanes) if self.exists(ln, x)),
                   default=self.n_lanes)

    def lanes_json(self) -> list:
        """``road.lanes`` of ``neolane run --json``: [lane, start_m, end_m] per stretch."""
        return [[ln, a, b] for ln, a, b in self.stretches]

    def road_json(self) -> dict:
        """``road`` of ``neolane run --json``, in the units of the schema [m, veh/h]: the
        length, the lanes in the simulation, the main lanes, the stretches (lanes_json),
        the entrances [lane, pos], the on-ramps, the off-ramps (the paper's road.ramp_pos
        with demand.routed_share among them) with the lane each is reached from, and the
        closures."""
        return {"length": self.length, "n_lanes": self.n_lanes,
                "main_lanes": list(range(self.aux, self.n_lanes)), "lanes": self.lanes_json(),
                "entrances": [[ln, pos] for ln, pos in self.entrances],
                "onramps": [dataclasses.asdict(r) for r in self.onramps],
                "offramps": [{"pos": pos, "share": share, "lane": ln}
                             for pos, ln, share in self.offramps],
                "closures": [dataclasses.asdict(c) for c in self.closures]}

    def compiled(self):
        """The geometry as the compiled simulators read it (controller.lanes): one float
        array. Its header (N_HEADER entries at G_*): the lanes, the stretches' width W
        (the most stretches of a lane), the off-ramps, the entrances, where the stretch,
        off-ramp and entrance fields start, the blockage (lane, start [m]) of the first
        closure ((-1, +inf) when none); then the stretches per lane [lanes]; then per lane
        W records of SEG_FIELDS (S_*) for its stretches sorted by start (padded): start,
        end [m] (+inf to the road end), the lanes from the lane to the nearest lane that
        exists at the end (0 to the road end), the cause (ONRAMP_END, CLOSURE_START; 0 to
        the road end), the direction towards that nearest lane (-1 right, also when both
        sides are as near; +1 left; 0: none), the lanes to it from the lane on the right
        and from the lane on the left; then (pos [m], lane) per off-ramp, then (lane, pos
        [m]) per entrance. Lane indices and counts are exact in floats."""
        import numpy as np

        nl = self.n_lanes

        def towards(lane, x):  # -1 / +1 towards the nearest lane existing at x, 0: none
            d = self.exit_distance(lane, x)
            if d == 0 or d >= nl:
                return 0
            return -1 if self.exists(lane - d, x) else 1

        width = max([sum(1 for s in self.stretches if s[0] == ln) for ln in range(nl)] + [1])
        n_seg = [0] * nl
        seg = np.zeros((nl, width, SEG_FIELDS))
        seg[:, :, S_LO] = math.inf
        seg[:, :, S_HI] = math.inf
        for ln, a, b in self.stretches:
            rec = seg[ln, n_seg[ln]]
            rec[S_LO] = a
            if b < self.length:
                rec[S_HI] = b
                rec[S_DIST] = self.exit_distance(ln, b)
                rec[S_CAUSE] = ONRAMP_END if ln < self.aux else CLOSURE_START
                rec[S_SEEK] = towards(ln, b)
                rec[S_SIDE_RIGHT] = self.exit_distance(ln - 1, b)
                rec[S_SIDE_LEFT] = self.exit_distance(ln + 1, b)
            n_seg[ln] += 1
        blk = (-1.0, math.inf) if self.blockage is None else (float(self.blockage[0]),
                                                             self.blockage[1])
        off = [v for pos, ln, _ in self.offramps for v in (pos, ln)]
        entr = [v for ln, pos in self.entrances for v in (ln, pos)]
        g_seg = N_HEADER + nl
        g_off = g_seg + seg.size
        header = [0.0] * N_HEADER
        header[G_LANES], header[G_WIDTH] = nl, width
        header[G_N_OFF], header[G_N_ENTR] = len(self.offramps), len(self.entrances)
        header[G_SEG], header[G_OFF], header[G_ENTR] = g_seg, g_off, g_off + len(off)
        header[G_BLK_LANE], header[G_BLK_POS] = blk
        return np.concatenate([header, n_seg, seg.ravel(), off, entr]).astype(np.float64)
