"""Checks across settings: a follower left unset follows the setting it depends on, so
setting either one alone resolves; a pair the user sets in violation gives the one-line
error naming the field; a constraint binds only where its option is on."""

import pytest

from neolane.settings import LaneChangeParams, ParamError, resolve
from neolane.settings.spec import SimParams


def spec(**settings):
    flat = resolve.layer({"scenario": "discretionary", **settings})
    return resolve.resolve(flat)[0]


@pytest.mark.parametrize("preset", ["paper", "realistic"])
@pytest.mark.parametrize("b_safe, urgent", [(5.0, 5.0), (20.0, 20.0), (2.0, 4.0), (0.5, 4.0)])
def test_b_safe_alone_moves_b_safe_urgent_with_it_above_4(preset, b_safe, urgent):
    lc = spec(preset=preset, **{"lc.b_safe": b_safe}).lc
    assert (lc.b_safe, lc.b_safe_urgent) == (b_safe, urgent)


@pytest.mark.parametrize("preset", ["paper", "realistic"])
@pytest.mark.parametrize("urgent", [4.0, 6.0, 20.0])
def test_b_safe_urgent_alone(preset, urgent):
    assert spec(preset=preset, **{"lc.b_safe_urgent": urgent}).lc.b_safe_urgent == urgent


def test_b_safe_urgent_below_b_safe_is_refused_only_with_merging_on():
    pair = {"lc.b_safe": 5.0, "lc.b_safe_urgent": 4.5}
    assert spec(**pair).lc.b_safe_urgent == 4.5  # paper: merging off, the value is unused
    with pytest.raises(ParamError, match=r"^lc\.b_safe_urgent: must be >= lc\.b_safe = 5, "
                                         r"got 4\.5$"):
        spec(preset="realistic", **pair)
    with pytest.raises(ParamError, match=r"^lc\.b_safe_urgent: must be >= lc\.b_safe = 4"):
        spec(**{"lc.merge_distance": 100.0, "lc.b_safe_urgent": 3.0})


def test_an_unset_follower_keeps_following_through_replace():
    lc = LaneChangeParams()
    assert lc.b_safe_urgent == 4.0 and lc.is_unset("b_safe_urgent")
    assert lc.replace(b_safe=6.0).b_safe_urgent == 6.0
    given = LaneChangeParams(b_safe_urgent=4.0)
    assert given == lc and not given.is_unset("b_safe_urgent")
    with pytest.raises(ParamError, match=r"^lc\.b_safe_urgent: must be >= lc\.b_safe = 6"):
        given.replace(b_safe=6.0, merge_distance=100.0)
    assert spec(**{"lc.b_safe": 6.0, "lc.b_safe_urgent": "none"}).lc.b_safe_urgent == 6.0


@pytest.mark.parametrize("dt, horizon, period", [
    (0.25, 1200.0, 1.0), (0.1, 1200.0, 1.0), (0.3, 1200.0, 0.9), (0.7, 1199.8, 0.7),
    (2.0, 1200.0, 2.0), (7.0, 1197.0, 7.0), (0.001, 1200.0, 1.0), (10.0, 1200.0, 10.0)])
def test_dt_alone_moves_the_horizon_and_the_broadcast_period_to_whole_steps(dt, horizon,
                                                                               period):
    s = spec(dt=dt)  # NEO's CAVs read the broadcast
    assert (s.sim.dt, s.sim.horizon, s.detection.period) == (dt, horizon, period)
    assert s.sim.n_steps * dt == pytest.approx(horizon)


def test_horizon_and_period_alone():
    assert spec(horizon=600.0).sim.horizon == 600.0
    assert spec(**{"detection.period": 0.5}).detection.period == 0.5


def test_horizon_and_period_the_user_sets_must_be_whole_steps():
    with pytest.raises(ParamError, match=r"^horizon: must be a whole number of steps dt = "
                                         r"0\.25 s, got 100\.1 s$"):
        spec(horizon=100.1)
    with pytest.raises(ParamError, match=r"^detection\.period: must be a whole number of steps "
                                         r"dt = 0\.4 s, got 1 s$"):
        spec(dt=0.4, **{"detection.period": 1.0})
    with pytest.raises(ParamError, match=r"^horizon: at most 5e7 steps of dt, got 1e\+09$"):
        SimParams(dt=0.001, horizon=1e6)


def test_the_period_binds_only_where_a_class_reads_the_broadcast():
    pair = {"dt": 0.4, "detection.period": 1.0}
    assert spec(model="human", **pair).detection.period == 1.0
    assert spec(incident="none", **pair).detection.period == 1.0


def test_incident_kind_alone():
    s = spec(**{"incident.kind": "slow"})
    assert (s.incident.kind, s.incident.speed) == ("slow", 10.0)
    assert spec(**{"incident.speed": 3.0}).incident.speed == 3.0  # stopped: unused
    m = resolve.resolve(resolve.layer({"scenario": "mandatory",
                                       "incident.kind": "stopped"}))[0]
    assert m.incident.kind == "stopped"
    with pytest.raises(ParamError, match=r"^incident\.speed: must be in \(0, 100\] for a slow "
                                         r"incident, got 0$"):
        spec(**{"incident.kind": "slow", "incident.speed": 0.0})


def test_positions_on_the_road_must_lie_on_it():
    """The geometric checks bind only where their option is on (an incident, a ramp, routed
    vehicles) and name the field with the interval the road allows."""
    assert spec(**{"road.n_lanes": 1}).road.n_lanes == 1
    assert spec(**{"road.length": 1600.0}).road.length == 1600.0
    assert spec(incident="none", **{"road.length": 500.0, "incident.lane": 5}).road.length \
        == 500.0
    assert spec(**{"road.ramp_pos": 1000.0}).road.ramp_pos == 1000.0
    for settings, message in (
            ({"incident.lane": 3}, r"^incident\.lane: must be in \[0, 2\], got 3$"),
            ({"road.length": 1000.0}, r"^incident\.pos: must be in \[0, 1000\), got 1500$"),
            ({"road.ramp_pos": 2500.0}, r"^road\.ramp_pos: must be in \(10, 2000\], got 2500"),
            ({"routed_share": 0.2}, r"^routed_share: must be 0 on a road without an off-ramp")):
        with pytest.raises(ParamError, match=message):
            spec(**settings)
