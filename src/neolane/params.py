"""Frozen parameter sets of a simulation run; SI units throughout.

Every dataclass validates itself in ``__post_init__`` and raises :class:`ParamError`
naming the offending field and its allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field


class ParamError(ValueError):
    """An invalid parameter; the message names the field and what is allowed."""


def _check(name: str, value: float, lo: float = -math.inf, hi: float = math.inf,
           lo_open: bool = False, hi_open: bool = False) -> None:
    """Raise ParamError unless lo <= value <= hi (or strict where *_open)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise ParamError(f"{name}: must be a number, got {value!r}")
    bad = (value <= lo if lo_open else value < lo) or (value >= hi if hi_open else value > hi)
    if bad:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ParamError(f"{name}: must be in {left}{lo:g}, {hi:g}{right}, got {value!r}")


def _is_multiple(value: float, step: float) -> bool:
    """value is a positive whole multiple of step (to 1e-9 relative)."""
    n = round(value / step)
    return n >= 1 and abs(n * step - value) <= 1e-9 * max(1.0, value)


@dataclass(frozen=True)
class Road:
    """A straight highway; lane 0 is the rightmost.

    length: road length [m]. n_lanes: number of lanes. ramp_pos: position of the off-ramp
    diverge on the right of lane 0 [m], or None. fail_offset: a routed vehicle not in lane 0
    at ramp_pos - fail_offset has failed [m].
    """

    length: float = 2000.0
    n_lanes: int = 3
    ramp_pos: float | None = None
    fail_offset: float = 10.0

    def __post_init__(self) -> None:
        _check("road.length", self.length, 0.0, 1e6, lo_open=True)
        if isinstance(self.n_lanes, bool) or not isinstance(self.n_lanes, int):
            raise ParamError(f"road.n_lanes: must be an integer in [1, 16], got {self.n_lanes!r}")
        _check("road.n_lanes", self.n_lanes, 1, 16)
        _check("road.fail_offset", self.fail_offset, 0.0, 1e6)
        if self.ramp_pos is not None:
            _check("road.ramp_pos", self.ramp_pos, self.fail_offset, self.length, lo_open=True)


@dataclass(frozen=True)
class Demand:
    """Entering traffic.

    inflow: demand per lane [veh/h/lane]; one vehicle every 3600 / (inflow * n_lanes) s.
    penetration: probability that an entering vehicle is a CAV [-].
    routed_share: probability that an entering vehicle is routed to the off-ramp [-].
    """

    inflow: float = 1200.0
    penetration: float = 0.0
    routed_share: float = 0.0

    def __post_init__(self) -> None:
        _check("inflow", self.inflow, 0.0, 10000.0, lo_open=True)
        _check("penetration", self.penetration, 0.0, 1.0)
        _check("routed_share", self.routed_share, 0.0, 1.0)


@dataclass(frozen=True)
class IDMParams:
    """Intelligent Driver Model (Treiber et al. 2000) and acceleration noise.

    v0 [m/s], T [s], a [m/s2], b [m/s2], delta [-], s0 [m], length: vehicle length [m],
    accel_noise: sigma of the noise, added to the acceleration as sqrt(dt) * sigma * N(0, 1)
    [m/s^2.5].
    """

    v0: float = 20.0
    T: float = 1.2
    a: float = 1.5
    b: float = 2.0
    delta: float = 4.0
    s0: float = 2.0
    length: float = 5.0
    accel_noise: float = 0.2

    def __post_init__(self) -> None:
        _check("idm.v0", self.v0, 0.0, 100.0, lo_open=True)
        _check("idm.T", self.T, 0.0, 10.0, lo_open=True)
        _check("idm.a", self.a, 0.0, 10.0, lo_open=True)
        _check("idm.b", self.b, 0.0, 20.0, lo_open=True)
        _check("idm.delta", self.delta, 1.0, 10.0)
        _check("idm.s0", self.s0, 0.0, 20.0, lo_open=True)
        _check("idm.length", self.length, 0.0, 30.0, lo_open=True)
        _check("idm.accel_noise", self.accel_noise, 0.0, 5.0)


@dataclass(frozen=True)
class LaneChangeParams:
    """Shared lane-change constants (MOBIL and the NEO mandatory geometry).

    threshold: switching threshold da_th [m/s2]. b_safe: largest deceleration the new
    follower may be forced to [m/s2], positive (the changer too with ego_check). cooldown: time
    after a change before the next one [s]. anneal_distance: routed vehicles scale
    lambda_s linearly from 1 at ramp_pos - anneal_distance to 0 at ramp_pos [m].
    x_safe: safe lane-changing distance between mandatory virtual vehicles [m].
    ego_check: also require the changer's own acceleration after the change to be
    >= -b_safe (off: MOBIL's criterion, the new follower only).
    """

    threshold: float = 0.1
    b_safe: float = 4.0
    cooldown: float = 3.0
    anneal_distance: float = 1000.0
    x_safe: float = 100.0
    ego_check: bool = False

    def __post_init__(self) -> None:
        _check("lc.threshold", self.threshold, 0.0, 10.0)
        _check("lc.b_safe", self.b_safe, 0.0, 20.0, lo_open=True)
        _check("lc.cooldown", self.cooldown, 0.0, 600.0)
        _check("lc.anneal_distance", self.anneal_distance, 0.0, 1e6)
        _check("lc.x_safe", self.x_safe, 0.0, 1e4)
        if not isinstance(self.ego_check, bool):
            raise ParamError(f"lc.ego_check: must be true or false, got {self.ego_check!r}")


@dataclass(frozen=True)
class Weights:
    """Weights of the generalised incentive of one driver class.

    lambda_s * g_ego + lambda_p * g_neighbors + lambda_d * g_downstream
    + lambda_m * g_mandatory > threshold. realign: shift the mandatory virtual vehicles
    to the jam tail when overtaking before the ramp is impossible (NEO CAVs only).
    """

    lambda_s: float = 1.0
    lambda_p: float = 0.0
    lambda_d: float = 0.0
    lambda_m: float = 100.0
    realign: bool = False

    def __post_init__(self) -> None:
        for name in ("lambda_s", "lambda_p", "lambda_d", "lambda_m"):
            _check(name, getattr(self, name), 0.0, 1e6)
        if not isinstance(self.realign, bool):
            raise ParamError(f"realign: must be true or false, got {self.realign!r}")

    @property
    def uses_broadcast(self) -> bool:
        """True when the class reads the incident broadcast."""
        return self.lambda_d > 0.0 or self.realign


INCIDENT_KINDS = ("none", "stopped", "slow")


@dataclass(frozen=True)
class Incident:
    """The incident vehicle: never changes lanes, never a CAV, no acceleration noise.

    kind: 'none', 'stopped' (standing still at ``pos``) or 'slow' (starts at ``pos`` and
    drives IDM with desired speed ``speed``). lane: its lane. pos [m]. speed [m/s].
    """

    kind: str = "stopped"
    lane: int = 0
    pos: float = 1500.0
    speed: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in INCIDENT_KINDS:
            raise ParamError(f"incident: must be one of {', '.join(INCIDENT_KINDS)}, got {self.kind!r}")
        if isinstance(self.lane, bool) or not isinstance(self.lane, int) or self.lane < 0:
            raise ParamError(f"incident.lane: must be an integer >= 0, got {self.lane!r}")
        _check("incident.pos", self.pos, 0.0, 1e6)
        _check("incident.speed", self.speed, 0.0, 100.0)
        if self.kind == "slow" and self.speed <= 0.0:
            raise ParamError("incident.speed: must be in (0, 100] for a slow incident, got 0")


@dataclass(frozen=True)
class Detection:
    """The incident broadcast (x_h, x_t, v_avg) and its noise.

    sigma_x: std of the Gaussian noise on x_h and x_t [m]. sigma_v: std on each v_avg [m/s].
    period: broadcast update period; noise is redrawn at each update [s]. window: half-width
    of the speed-averaging window around x_t [m]. queue_speed: a vehicle is in the queue when
    slower than this [m/s]. queue_gap: and closer than this to the vehicle ahead of it [m].
    """

    sigma_x: float = 0.0
    sigma_v: float = 0.0
    period: float = 1.0
    window: float = 50.0
    queue_speed: float = 16.0
    queue_gap: float = 40.0

    def __post_init__(self) -> None:
        _check("sigma_x", self.sigma_x, 0.0, 1e4)
        _check("sigma_v", self.sigma_v, 0.0, 100.0)
        _check("detection.period", self.period, 0.0, 600.0, lo_open=True)
        _check("detection.window", self.window, 0.0, 1e4, lo_open=True)
        _check("detection.queue_speed", self.queue_speed, 0.0, 100.0, lo_open=True)
        _check("detection.queue_gap", self.queue_gap, 0.0, 1e4, lo_open=True)


@dataclass(frozen=True)
class SimParams:
    """Time stepping. dt: step [s]. horizon: simulated time [s]. stop_when_incident_exits:
    end the run early when a slow incident vehicle reaches the end of the road."""

    dt: float = 0.25
    horizon: float = 1200.0
    stop_when_incident_exits: bool = True

    def __post_init__(self) -> None:
        _check("dt", self.dt, 0.0, 10.0, lo_open=True)
        _check("horizon", self.horizon, 0.0, 1e6, lo_open=True)
        if self.horizon / self.dt > 5e7:
            raise ParamError(f"horizon: at most 5e7 steps of dt, got {self.horizon / self.dt:g}")
        if not _is_multiple(self.horizon, self.dt):
            raise ParamError(f"horizon: must be a whole number of steps dt = {self.dt:g} s, "
                             f"got {self.horizon:g} s")


@dataclass(frozen=True)
class RunSpec:
    """Everything that defines one simulation run except its seed."""

    road: Road = field(default_factory=Road)
    demand: Demand = field(default_factory=Demand)
    idm: IDMParams = field(default_factory=IDMParams)
    lc: LaneChangeParams = field(default_factory=LaneChangeParams)
    human: Weights = field(default_factory=Weights)
    cav: Weights = field(default_factory=Weights)
    incident: Incident = field(default_factory=Incident)
    detection: Detection = field(default_factory=Detection)
    sim: SimParams = field(default_factory=SimParams)

    def __post_init__(self) -> None:
        inc = self.incident
        if inc.kind != "none":
            if inc.lane >= self.road.n_lanes:
                raise ParamError(f"incident.lane: must be in [0, {self.road.n_lanes - 1}], got {inc.lane}")
            if inc.pos >= self.road.length:
                raise ParamError(f"incident.pos: must be in [0, {self.road.length:g}), got {inc.pos:g}")
        if not _is_multiple(self.detection.period, self.sim.dt):
            raise ParamError(f"detection.period: must be a whole number of steps dt = "
                             f"{self.sim.dt:g} s, got {self.detection.period:g} s")
        if self.demand.routed_share > 0 and self.road.ramp_pos is None:
            raise ParamError("routed_share: must be 0 on a road without an off-ramp (road.ramp_pos)")

    def replace(self, **changes) -> "RunSpec":
        """A copy with whole sub-parameter sets replaced, e.g. ``spec.replace(demand=...)``."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """A plain nested dict (for JSON/TOML output of the resolved configuration)."""
        return dataclasses.asdict(self)
