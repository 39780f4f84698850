"""The sections of a run and the RunSpec that holds them; SI units throughout.

Each field is one setting, declared once with :func:`~neolane.settings.schema.setting`
(default, unit, range, help, whether the compiled simulators read it). Lane 0 is the
rightmost lane.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from neolane.codes import (
    DOWNSTREAM_SCOPES, INCIDENT_KINDS, LANE_CHANGE_MODELS, NOISE_SCALINGS, V2X_PROFILES,
)
from neolane.settings.geometry import Closure, Geometry, OffRamp, OnRamp
from neolane.settings.schema import (
    REQUIRED, ParamError, Section, is_multiple, section, setting,
)
V0_TRUNCATION = 2.0
"""Desired-speed factors are redrawn beyond this many standard deviations (idm.v0_spread)."""
B_SAFE_URGENT = 4.0
"""lc.b_safe_urgent when unset and lc.b_safe is not larger [m/s2]."""
SLOW_SPEED = 10.0
"""incident.speed of a slow incident when unset [m/s] (the discretionary task's)."""
HORIZON = 1200.0
"""sim.horizon when unset [s] (rounded to whole steps of sim.dt)."""
PERIOD = 1.0
"""detection.period when unset [s] (rounded to whole steps of sim.dt)."""
MAX_BLOCKAGES = 63
"""Most blockages (incident vehicles and closures) a run may hold: the reception draws of
an update take 64 sub-stream indices per vehicle, one for the loss and one per blockage
(docs/model.md, "V2X reception")."""
V2X_PROFILE_VALUES = {
    "ideal": dict(latency=0.0, loss=0.0, range=None, max_age=None),
    "sidelink": dict(latency=0.1, loss=0.0, range=500.0, max_age=20.0),
    "cellular": dict(latency=1.0, loss=0.02, range=None, max_age=20.0),
}
"""detection.latency [s], loss [-], range [m] (None: the whole road) and max_age [s]
(None: never discarded) of each V2X profile when unset (docs/model.md, "V2X reception":
the sources of each number); sidelink's reception also falls with the distance
(controller.reception.SIDELINK_PRR)."""


def whole_steps(value: float, dt: float) -> float:
    """value [s] itself when it is a whole number of steps dt [s], else the nearest whole
    number of steps (at least one; to 1e-9 s)."""
    return value if is_multiple(value, dt) else round(max(1, round(value / dt)) * dt, 9)


@dataclass(frozen=True)
class Road(Section):
    """A straight highway; lane 0 is the rightmost. On-ramps, off-ramps and closures are
    lists of tables (``[[road.onramps]]``; docs/model.md, "Corridor roads"), kept sorted
    (by position; closures by lane, then start) so that one road has one spec; the checks
    across their entries name them by their index as given."""

    LABEL = "road"
    length: float = setting(2000.0, "m", "road length", range="(0, 1e6]", compiled=True)
    n_lanes: int = setting(3, "", "number of main lanes", range="[1, 16]", compiled=True)
    ramp_pos: float | None = setting(
        None, "m", "position of the paper's off-ramp diverge on the right of lane 0, its "
        "share demand.routed_share (none: no ramp)", type=float, range="(0, 1e6]",
        compiled=True)
    fail_offset: float = setting(
        10.0, "m", "a routed vehicle not in its off-ramp's lane at the ramp's position - "
        "fail_offset has failed", range="[0, 1e6]", compiled=True)
    onramps: tuple = setting(
        (), "", "on-ramps: each one's acceleration lane is lane 0 over [pos, pos + length) "
        "(the main lanes are then 1..n_lanes), its vehicles enter at pos", entry=OnRamp)
    offramps: tuple = setting(
        (), "", "off-ramps besides road.ramp_pos: each diverges at pos from the rightmost "
        "lane there, share: the probability that an entering vehicle is routed to it",
        entry=OffRamp)
    closures: tuple = setting(
        (), "", "lane closures: main lane closed over [start, end) (end = length: a lane "
        "drop)", entry=Closure)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "onramps", tuple(sorted(self.onramps, key=_at)))
        object.__setattr__(self, "offramps", tuple(sorted(self.offramps, key=_at)))
        object.__setattr__(self, "closures", tuple(sorted(
            self.closures, key=lambda c: (c.lane, c.start, c.end))))

    @property
    def plain(self) -> bool:
        """The paper's road: no on-ramp, off-ramp list or closure (Geometry.plain)."""
        return not (self.onramps or self.offramps or self.closures)

    def constraints(self) -> None:
        if self.ramp_pos is not None and not self.fail_offset < self.ramp_pos <= self.length:
            raise ParamError(f"road.ramp_pos: must be in ({self.fail_offset:g}, "
                             f"{self.length:g}], got {self.ramp_pos!r}")
        if not self.plain:
            self._check_corridor()

    def _check_corridor(self) -> None:
        """The checks across the entries of a road with on-ramps, off-ramps or closures."""
        if self.ramp_pos is not None and self.ramp_pos >= self.length:
            raise ParamError(f"road.ramp_pos: must be below road.length = {self.length:g} m "
                             "on a road with on-ramps, off-ramps or closures, got "
                             f"{self.ramp_pos:g}")
        lanes = [(i, r.pos, r.pos + r.length) for i, r in enumerate(self.onramps)]
        for i, a, b in lanes:
            if b > self.length:
                raise ParamError(f"road.onramps[{i}].length: its acceleration lane [{a:g}, "
                                 f"{b:g}) m ends beyond road.length = {self.length:g} m")
        ordered = sorted(lanes, key=lambda r: r[1])
        for (i, a, b), (j, c, d) in zip(ordered, ordered[1:]):
            if c <= b:
                raise ParamError(f"road.onramps[{j}].pos: its acceleration lane [{c:g}, "
                                 f"{d:g}) m overlaps or touches that of road.onramps[{i}], "
                                 f"[{a:g}, {b:g}) m")
        diverges = [("road.ramp_pos", self.ramp_pos)] if self.ramp_pos is not None else []
        diverges += [(f"road.offramps[{i}].pos", r.pos) for i, r in enumerate(self.offramps)]
        seen = {}
        for name, pos in diverges:
            if name != "road.ramp_pos" and not self.fail_offset < pos < self.length:
                raise ParamError(f"{name}: must be in ({self.fail_offset:g}, "
                                 f"{self.length:g}) (after road.fail_offset, before the "
                                 f"road's end), got {pos:g}")
            if pos in seen:
                raise ParamError(f"{name}: {seen[pos]} diverges at {pos:g} m already")
            seen[pos] = name
            for i, a, b in lanes:
                if a <= pos < b:
                    raise ParamError(f"{name}: {pos:g} m lies in the acceleration lane of "
                                     f"road.onramps[{i}], [{a:g}, {b:g}) m")
        aux = 1 if self.onramps else 0
        for i, c in enumerate(self.closures):
            if not aux <= c.lane <= self.n_lanes - 1 + aux:
                why = " (lane 0 is the acceleration lane)" if aux else ""
                raise ParamError(f"road.closures[{i}].lane: must be a main lane, in [{aux}, "
                                 f"{self.n_lanes - 1 + aux}]{why}, got {c.lane}")
            if c.end <= c.start:
                raise ParamError(f"road.closures[{i}].end: must be above its start "
                                 f"{c.start:g} m, got {c.end:g}")
            if c.end > self.length:
                raise ParamError(f"road.closures[{i}].end: must be at most road.length = "
                                 f"{self.length:g} m (a closure to the end is a lane drop), "
                                 f"got {c.end:g}")
        if self.closures:
            self._check_open_lanes(aux)

    def _check_open_lanes(self, aux: int) -> None:
        """Some lane exists at every position, and a main lane at x = 0 (where the main
        road's traffic enters): checked where a stretch starts or ends, since lanes appear
        and vanish only there."""
        geo = Geometry.build(self.length, self.n_lanes, self.onramps, (), self.closures)
        points = sorted({0.0, *(x for s in geo.stretches for x in s[1:] if x < self.length)})
        for x in points:
            if geo.rightmost(x) < 0:
                i = self._closing(x)
                raise ParamError(f"road.closures[{i}]: closes the last open lane at {x:g} m "
                                 "(some lane must exist at every position)")
        if not any(geo.exists(lane, 0.0) for lane in range(aux, geo.n_lanes)):
            raise ParamError(f"road.closures[{self._closing(0.0)}]: closes the last main lane "
                             "at 0 m, where the main road's traffic enters")

    def _closing(self, x: float) -> int:
        """The index of the closure that closes the last lane open at x [m]: of those
        holding x, the one that starts last."""
        holding = [(c.start, i) for i, c in enumerate(self.closures) if c.start <= x < c.end]
        return max(holding)[1]


def _at(entry) -> float:
    return entry.pos


@dataclass(frozen=True)
class Demand(Section):
    """Entering traffic: one vehicle every 3600 / (inflow * n_lanes) s."""

    LABEL = "demand"
    inflow: float = setting(1200.0, "veh/h/lane", "demand per lane", range="(0, 10000]")
    penetration: float = setting(0.0, "", "probability that an entering vehicle is a CAV",
                                 range="[0, 1]")
    routed_share: float = setting(
        0.0, "", "probability that an entering vehicle is routed to the off-ramp at "
        "road.ramp_pos", range="[0, 1]")


@dataclass(frozen=True)
class IDMParams(Section):
    """Intelligent Driver Model (Treiber, Hennecke, Helbing 2000) and acceleration noise."""

    LABEL = "idm"
    v0: float = setting(20.0, "m/s", "desired speed", range="(0, 100]", compiled=True)
    v0_spread: float = setting(
        0.0, "", "relative spread of the drivers' desired speeds: each entering vehicle "
        "drives with v0 * f, f ~ N(1, v0_spread) redrawn outside [1 - 2 v0_spread, "
        "1 + 2 v0_spread] (SUMO's speedFactor; 0: every vehicle v0)", range="[0, 0.3]")
    T: float = setting(1.2, "s", "desired time headway", range="(0, 10]", compiled=True)
    a: float = setting(1.5, "m/s2", "maximum acceleration", range="(0, 10]", compiled=True)
    b: float = setting(2.0, "m/s2", "comfortable deceleration", range="(0, 20]",
                       compiled=True)
    delta: float = setting(4.0, "", "acceleration exponent", range="[1, 10]", compiled=True)
    s0: float = setting(2.0, "m", "minimum gap", range="(0, 20]", compiled=True)
    length: float = setting(5.0, "m", "vehicle length", range="(0, 30]", compiled=True)
    accel_noise: float = setting(
        0.2, "m/s^2.5", "sigma of the acceleration noise, added as sqrt(dt) * sigma * N(0, 1) "
        "(idm.noise_scaling = per-step: sigma * N(0, 1), sigma in m/s2)",
        range="[0, 5]", compiled=True)
    noise_scaling: str = setting(
        "sqrt-dt", "", "how the noise scales with the step: sqrt-dt (sqrt(dt) * sigma * N, "
        "Kreidieh's code) or per-step (sigma * N every step, the paper's table read "
        "literally)", choices=NOISE_SCALINGS, compiled=True)
    insert_decel: float | None = setting(
        None, "m/s2", "largest deceleration IDM may ask of a vehicle at its insertion speed "
        "(none: b)", type=float, range="(0, 20]", compiled=True)

    @property
    def v0_max(self) -> float:
        """The largest desired speed a driver may have, v0 (1 + 2 v0_spread) [m/s]
        (arrivals.speed_factors)."""
        return self.v0 * (1.0 + V0_TRUNCATION * self.v0_spread)


@dataclass(frozen=True)
class LaneChangeParams(Section):
    """Lane-change constants shared by every class (MOBIL, the NEO mandatory geometry)."""

    LABEL = "lc"
    threshold: float = setting(0.1, "m/s2", "switching threshold da_th", range="[0, 10]",
                               compiled=True)
    b_safe: float = setting(
        4.0, "m/s2", "largest deceleration the new follower may be forced to (a magnitude)",
        range="(0, 20]", compiled=True)
    cooldown: float = setting(3.0, "s", "time after a change before the next one",
                              range="[0, 600]", compiled=True)
    anneal_distance: float = setting(
        1000.0, "m", "routed vehicles scale lambda_s from 1 at ramp_pos - anneal_distance "
        "linearly to 0 at ramp_pos", range="[0, 1e6]", compiled=True)
    x_safe: float = setting(100.0, "m", "spacing of the mandatory virtual vehicles per lane",
                            range="[0, 1e4]", compiled=True)
    ego_check: bool = setting(
        False, "", "also require the changer's own acceleration after the change to be "
        ">= -b_safe (off: MOBIL's criterion, the new follower only)", compiled=True)
    persistence: float = setting(
        0.0, "s", "a change is made once its direction has qualified (safe, incentive above "
        "the threshold) at every decision for this long", range="[0, 60]", compiled=True)
    speed_gain_threshold: float = setting(
        0.0, "s", "a change that is neither a keep-right nor a strategic one is made once "
        "its relative gain, accumulated over the decisions it has qualified at (the sum of "
        "dt * g * 1 s / max(v, 10 m/s), g the incentive), reaches this (LC2013's speed-gain "
        "threshold, 0.2 s; 0: at once)", range="[0, 60]", compiled=True)
    insert_hold: float = setting(
        0.0, "s", "no lane change in this time after insertion", range="[0, 600]",
        compiled=True)
    merge_distance: float = setting(
        0.0, "m", "a routed vehicle this close to its failure point (ramp_pos - fail_offset) "
        "whose change towards the ramp is unsafe adapts its speed to find a gap (0: off)",
        range="[0, 1e4]", compiled=True)
    merge_decel: float = setting(
        2.0, "m/s2", "largest deceleration of that speed adaptation", range="(0, 10]",
        compiled=True)
    b_safe_urgent: float | None = setting(
        None, "m/s2", "b_safe a routed vehicle accepts at its failure point, rising linearly "
        "from b_safe at merge_distance before it (none: the larger of b_safe and 4 m/s2; "
        "at least b_safe when merging is on)", type=float, range="(0, 20]", compiled=True)
    yield_decel: float = setting(
        0.0, "m/s2", "the target-lane follower of a blocked routed vehicle slows at most this "
        "much to let it in (0: no cooperation)", range="[0, 10]", compiled=True)

    FOLLOWERS = ("b_safe_urgent",)

    def follow(self) -> dict:
        return {"b_safe_urgent": max(self.b_safe, B_SAFE_URGENT)}

    def constraints(self) -> None:
        if self.merge_distance > 0.0 and self.b_safe_urgent < self.b_safe:
            raise ParamError(f"lc.b_safe_urgent: must be >= lc.b_safe = {self.b_safe:g}, "
                             f"got {self.b_safe_urgent:g}")


@dataclass(frozen=True)
class Weights(Section):
    """A driver class's lane-change model and the weights of the generalised incentive
    lambda_s * g_ego + lambda_p * g_neighbors + lambda_d * g_downstream
    + lambda_m * g_mandatory > threshold."""

    LABEL = "class"
    lc_model: str = setting("mobil", "", "lane-change model (codes.LANE_CHANGE_MODELS)",
                         choices=LANE_CHANGE_MODELS, compiled=True)
    lambda_s: float = setting(1.0, "", "selfishness weight", range="[0, 1e6]", compiled=True)
    lambda_p: float = setting(0.0, "", "politeness weight", range="[0, 1e6]", compiled=True)
    lambda_d: float = setting(0.0, "", "downstream weight", range="[0, 1e6]", compiled=True)
    lambda_d_routed: float | None = setting(
        None, "", "downstream weight of the class's routed vehicles (none: lambda_d)",
        type=float, range="[0, 1e6]", compiled=True)
    downstream_scope: str = setting(
        "all", "", "lane pairs the downstream term acts on: all, incident-lane (pairs with "
        "the incident lane), leaving (only changes out of the incident lane)",
        choices=DOWNSTREAM_SCOPES, compiled=True)
    lambda_m: float = setting(100.0, "", "mandatory weight", range="[0, 1e6]", compiled=True)
    realign: bool = setting(
        False, "", "shift the mandatory virtual vehicles to the jam tail when overtaking "
        "the jam before the ramp is impossible", compiled=True)
    bias_right: float = setting(
        0.2, "m/s2", "keep-right bias da_bias (model mobil-keep-right only)",
        range="[0, 10]", compiled=True)
    keep_right_time: float = setting(
        0.0, "s", "a change to the right that only the keep-right bias makes worthwhile is "
        "made once it has qualified at every decision for this long (LC2013's "
        "KEEP_RIGHT_TIME; model mobil-keep-right only)", range="[0, 60]", compiled=True)
    v_crit: float = setting(
        16.7, "m/s", "no passing on the right above this speed of the left lane's leader "
        "(model mobil-keep-right only)", range="[0, 100]", compiled=True)

    @property
    def uses_broadcast(self) -> bool:
        """True when the class reads the incident broadcast."""
        return self.lambda_d > 0.0 or self.realign


@dataclass(frozen=True)
class ExtraIncident(Section):
    """A further incident vehicle (an entry of incident.extra): as the incident section's,
    'stopped' stands at ``pos``, 'slow' starts there and drives IDM at ``speed``, from
    ``start`` to ``end``."""

    LABEL = "incident.extra"
    kind: str = setting(REQUIRED, "", "stopped or slow", type=str,
                        choices=INCIDENT_KINDS[1:])
    lane: int = setting(REQUIRED, "", "its lane (the simulation's)", type=int, range="[0, 16]")
    pos: float = setting(REQUIRED, "m", "its (initial) position", type=float,
                         range="[0, 1e6]")
    speed: float | None = setting(None, "m/s", "desired speed of a slow one (none: 10 m/s "
                                  "when slow, else 0)", type=float, range="[0, 100]")
    start: float = setting(0.0, "s", "time it appears", range="[0, 1e6]")
    end: float | None = setting(None, "s", "time it is removed (none: never)", type=float,
                                range="(0, 1e6]")

    FOLLOWERS = ("speed",)

    def follow(self) -> dict:
        return {"speed": SLOW_SPEED if self.kind == "slow" else 0.0}

    def constraints(self) -> None:
        if self.kind == "slow" and self.speed <= 0.0:
            raise ParamError(f"{self.LABEL}.speed: must be in (0, 100] for a slow incident, "
                             "got 0")
        if self.end is not None and self.end <= self.start:
            raise ParamError(f"{self.LABEL}.end: must be above its start {self.start:g} s, "
                             f"got {self.end:g}")


@dataclass(frozen=True)
class Incident(Section):
    """The incident vehicle: never changes lanes, never a CAV, no acceleration noise;
    'stopped' stands at ``pos``, 'slow' starts at ``pos`` and drives IDM at ``speed``."""

    LABEL = "incident"
    kind: str = setting("stopped", "", "incident vehicle", choices=INCIDENT_KINDS,
                        compiled=True)
    lane: int = setting(0, "", "its lane (the simulation's: with on-ramps, lane 0 is the "
                        "acceleration lane)", range="[0, 16]", compiled=True)
    pos: float = setting(1500.0, "m", "its (initial) position", range="[0, 1e6]",
                         compiled=True)
    speed: float | None = setting(
        None, "m/s", "desired speed of a slow incident (none: 10 m/s for a slow incident, "
        "else 0)", type=float, range="[0, 100]", compiled=True)

    start: float = setting(0.0, "s", "time it appears at pos (0: there from the start)",
                           range="[0, 1e6]", compiled=True)
    end: float | None = setting(None, "s", "time it is removed (none: never)", type=float,
                                range="(0, 1e6]", compiled=True)
    extra: tuple = setting(
        (), "", "further incidents (``[[incident.extra]]``), each with its own kind, lane, "
        "pos, speed, start and end", entry=ExtraIncident)

    FOLLOWERS = ("speed",)

    def follow(self) -> dict:
        return {"speed": SLOW_SPEED if self.kind == "slow" else 0.0}

    def constraints(self) -> None:
        if self.kind == "slow" and self.speed <= 0.0:
            raise ParamError("incident.speed: must be in (0, 100] for a slow incident, got 0")
        if self.end is not None and self.end <= self.start:
            raise ParamError(f"incident.end: must be above incident.start = {self.start:g} s, "
                             f"got {self.end:g}")

    @property
    def all(self) -> tuple:
        """Every incident vehicle of the run as an ExtraIncident, this section's first
        (when its kind is not none), then the extra ones as given."""
        first = () if self.kind == "none" else (ExtraIncident(
            self.kind, self.lane, self.pos, self.speed, self.start, self.end),)
        return first + self.extra


@dataclass(frozen=True)
class Detection(Section):
    """The incident broadcast (x_h, x_t, v_avg) and its noise (incidents: docs/model.md)."""

    LABEL = "detection"
    sigma_x: float = setting(0.0, "m", "std of the broadcast noise on x_h and x_t",
                             range="[0, 1e4]", compiled=True)
    sigma_v: float = setting(0.0, "m/s", "std of the broadcast noise on each v_avg",
                             range="[0, 100]", compiled=True)
    period: float | None = setting(
        None, "s", "broadcast update period (noise redrawn each update), a whole number of "
        "steps sim.dt where a class reads the broadcast (none: 1 s, or the nearest whole "
        "number of steps)", type=float, range="(0, 600]", compiled=True)
    window: float = setting(50.0, "m", "half-width of the speed-averaging window around x_t",
                            range="(0, 1e4]", compiled=True)
    queue_speed: float = setting(16.0, "m/s", "a vehicle is in the queue when slower than "
                                 "this", range="(0, 100]", compiled=True)
    queue_gap: float = setting(40.0, "m", "... and closer than this to the vehicle ahead",
                               range="(0, 1e4]", compiled=True)

    profile: str = setting(
        "ideal", "", "V2X reception of the broadcast (ideal: every reading vehicle holds "
        "each update at once; docs/model.md, \"V2X reception\")", choices=V2X_PROFILES,
        compiled=True)
    latency: float | None = setting(
        None, "s", "an update computed at t is received at t + latency (rounded up to whole "
        "steps sim.dt; none: the profile's)", type=float, range="[0, 600]", compiled=True)
    loss: float | None = setting(
        None, "", "probability that a vehicle misses an update (none: the profile's)",
        type=float, range="[0, 1]", compiled=True)
    burst: float | None = setting(
        None, "", "mean length of a loss burst in updates (Gilbert-Elliott; none: "
        "independent losses)", type=float, range="[1, 1e6]", compiled=True)
    range: float | None = setting(
        None, "m", "only vehicles at most this far upstream of a blockage's queue tail "
        "receive it (none: the profile's; ideal, cellular: the whole road)", type=float,
        range="(0, 1e6]", compiled=True)
    max_age: float | None = setting(
        None, "s", "a vehicle discards a broadcast computed longer ago than this (none: the "
        "profile's; ideal: never)", type=float, range="(0, 1e6]", compiled=True)

    FOLLOWERS = ("period", "latency", "loss", "range", "max_age")
    """period follows sim.dt (resolved by the RunSpec), the reception fields the profile."""

    def follow(self) -> dict:
        return dict(V2X_PROFILE_VALUES[self.profile])

    def constraints(self) -> None:
        if self.burst is not None and self.loss > self.burst / (1.0 + self.burst):
            raise ParamError(f"detection.burst: a mean burst of {self.burst:g} updates allows "
                             f"detection.loss up to {self.burst / (1.0 + self.burst):g}, got "
                             f"{self.loss:g}")

    @property
    def ideal(self) -> bool:
        """Every reading vehicle holds every update at once (no latency, loss, range or
        age limit): the shared broadcast of the paper's runs."""
        return (self.latency == 0.0 and self.loss == 0.0 and self.range is None
                and self.max_age is None and self.profile == "ideal")


@dataclass(frozen=True)
class SimParams(Section):
    """Time stepping."""

    LABEL = "sim"
    dt: float = setting(0.25, "s", "time step", range="[0.001, 10]", compiled=True)
    horizon: float | None = setting(
        None, "s", "simulated time, a whole number of steps dt (a slow incident leaving the "
        "road ends the run earlier; none: 1200 s, or the nearest whole number of steps)",
        type=float, range="(0, 1e6]")
    stop_when_incident_exits: bool = setting(
        True, "", "end the run when a slow incident vehicle reaches the end of the road",
        compiled=True)
    drain: bool = setting(
        False, "", "after the end, simulate on without new arrivals until every routed "
        "vehicle has left by the ramp or failed (uncensored failure counts; other metrics "
        "stay those of the run)")
    drain_cap: float = setting(1800.0, "s", "longest drain", range="(0, 1e5]")

    FOLLOWERS = ("horizon",)

    def follow(self) -> dict:
        return {"horizon": whole_steps(HORIZON, self.dt)}

    def constraints(self) -> None:
        if self.horizon / self.dt > 5e7:
            raise ParamError(f"horizon: at most 5e7 steps of dt, got {self.horizon / self.dt:g}")
        if not is_multiple(self.horizon, self.dt):
            raise ParamError(f"horizon: must be a whole number of steps dt = {self.dt:g} s, "
                             f"got {self.horizon:g} s")

    @property
    def n_steps(self) -> int:
        """Number of steps of the horizon."""
        return int(round(self.horizon / self.dt))

    @property
    def drain_steps(self) -> int:
        """Largest number of steps of the drain (0 without drain)."""
        return int(round(self.drain_cap / self.dt)) if self.drain else 0


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines one simulation run except its seed."""

    road: Road = section(Road)
    demand: Demand = section(Demand, aliases=("inflow", "penetration", "routed_share"))
    idm: IDMParams = section(IDMParams)
    lc: LaneChangeParams = section(LaneChangeParams)
    human: Weights = section(Weights, per_class=True)
    cav: Weights = section(Weights, per_class=True,
                           aliases=("lambda_s", "lambda_p", "lambda_d", "lambda_m"))
    incident: Incident = section(Incident)
    detection: Detection = section(Detection, aliases=("sigma_x", "sigma_v"))
    sim: SimParams = section(SimParams, aliases=("dt", "horizon"))

    def __post_init__(self) -> None:
        if self.detection.is_unset("period"):
            object.__setattr__(self, "detection", self.detection.resolved(
                period=whole_steps(PERIOD, self.sim.dt)))
        self._check_incidents()
        blockages = len(self.incident.all) + len(self.road.closures)
        if blockages > MAX_BLOCKAGES:
            name = "incident.extra" if self.incident.extra else "road.closures"
            raise ParamError(f"{name}: a run holds at most {MAX_BLOCKAGES} blockages (incident "
                             f"vehicles and road.closures together), got {blockages}")
        if self.reads_broadcast and not is_multiple(self.detection.period, self.sim.dt):
            raise ParamError(f"detection.period: must be a whole number of steps dt = "
                             f"{self.sim.dt:g} s, got {self.detection.period:g} s")
        if self.demand.routed_share > 0 and self.road.ramp_pos is None:
            raise ParamError("routed_share: must be 0 on a road without an off-ramp "
                             "(road.ramp_pos)")
        total = self.demand.routed_share + sum(r.share for r in self.road.offramps)
        if total > 1.0 + 1e-12:
            raise ParamError(f"road.offramps: the shares routed to the off-ramps sum to "
                             f"{total:g} with demand.routed_share = "
                             f"{self.demand.routed_share:g}, more than 1")

    def _check_incidents(self) -> None:
        """Each incident vehicle on a lane that exists at its position, on the road, and
        no two in one lane overlapping (their bodies, veh_len apart) while both exist."""
        geo = None if self.road.plain else Geometry.of(self)
        lanes = self.road.n_lanes if geo is None else geo.n_lanes
        first = self.incident.kind != "none"
        names = (["incident"] if first else []) + [
            f"incident.extra[{i}]" for i in range(len(self.incident.extra))]
        incs = self.incident.all
        for name, inc in zip(names, incs):
            if inc.lane >= lanes:
                raise ParamError(f"{name}.lane: must be in [0, {lanes - 1}], got {inc.lane}"
                                 )
            if inc.pos >= self.road.length:
                raise ParamError(f"{name}.pos: must be in [0, {self.road.length:g}), "
                                 f"got {inc.pos:g}")
            if geo is not None and not geo.exists(inc.lane, inc.pos):
                there = [ln for ln in range(geo.n_lanes) if geo.exists(ln, inc.pos)]
                raise ParamError(f"{name}.lane: lane {inc.lane} does not exist at "
                                 f"{name}.pos = {inc.pos:g} m (lanes there: "
                                 f"{', '.join(map(str, there))})")
        length = self.idm.length
        for j, b in enumerate(incs):
            for i, a in enumerate(incs[:j]):
                apart = abs(a.pos - b.pos) < length
                together = (a.start < (math.inf if b.end is None else b.end)
                            and b.start < (math.inf if a.end is None else a.end))
                if a.lane == b.lane and apart and together:
                    raise ParamError(f"{names[j]}.pos: overlaps {names[i]} in lane {b.lane} "
                                     f"({a.pos:g} m and {b.pos:g} m are closer than "
                                     f"idm.length = {length:g} m while both exist)")

    @property
    def reads_broadcast(self) -> bool:
        """There is a blockage (an incident vehicle, or a closure: docs/model.md, "Corridor
        roads") and some class reads its broadcast (the one place this is decided: the
        engine, the SUMO backend and the reference all ask here)."""
        blocked = bool(self.incident.all) or bool(self.road.closures)
        return blocked and (self.human.uses_broadcast or self.cav.uses_broadcast)

    def replace(self, **changes) -> "RunSpec":
        """A copy with whole sections replaced, e.g. ``spec.replace(demand=...)``."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """A plain nested dict {section: {field: value}} (JSON/TOML output)."""
        return dataclasses.asdict(self)
