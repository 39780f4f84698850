"""SUMO-compatible trajectories (issue 14, item 6): ``--trajectories FILE.xml`` writes SUMO
FCD XML and lane-change output that sumolib parses, with the rows of the CSV and the
lanes and coordinates of the SUMO backend's own network."""

import csv

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import small_spec
from neolane import engine
from neolane.io import write_recording

sumolib = pytest.importorskip("sumolib")

SPEC = small_spec(length=600.0, ramp_pos=500.0, routed_share=0.3, kind="none", horizon=60.0,
                  inflow=1500.0)
"""A road with an off-ramp (two main edges in SUMO) and lane changes to reach it."""


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    rec = engine.simulate_recorded(SPEC, 3, record_every=10)
    out = tmp_path_factory.mktemp("fcd")
    write_recording(out / "t.csv", rec, SPEC)
    write_recording(out / "t.xml", rec, SPEC)
    return out


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_fcd_xml_parsed_by_sumolib_equals_the_csv_rows(written):
    rows = _csv(written / "t.csv")
    parsed = list(sumolib.xml.parse_fast_nested(
        str(written / "t.xml"), "timestep", ["time"], "vehicle",
        ["id", "x", "y", "type", "speed", "pos", "lane", "acceleration"]))
    assert len(parsed) == len(rows) > 100
    edges = {"main": 0.0, "main2": 500.0}
    for (step, veh), row in zip(parsed, rows):
        assert (step.time, veh.id, veh.x, veh.speed, veh.type, veh.acceleration) == (
            row["time"], row["id"], row["pos"], row["speed"], row["class"], row["accel"])
        edge, _, index = veh.lane.rpartition("_")
        assert index == row["lane"]
        # the edge holding x: main before the diverge at 500 m, main2 after it
        assert edge == ("main" if float(row["pos"]) < 500.0 else "main2")
        assert float(veh.pos) + edges[edge] == pytest.approx(float(row["pos"]), abs=1e-3)
    assert {veh.lane for _, veh in parsed} >= {"main_0", "main_1", "main_2", "main2_0"}


def test_lane_changes_xml_parsed_by_sumolib_equals_the_csv_rows(written):
    rows = _csv(written / "t_lanechanges.csv")
    parsed = list(sumolib.xml.parse_fast(str(written / "t_lanechanges.xml"), "change",
                                         ["id", "time", "from", "to", "dir", "pos", "reason"]))
    assert len(parsed) == len(rows) > 0
    for ch, row in zip(parsed, rows):
        assert (ch.id, ch.time, ch.reason) == (row["id"], row["time"], row["reason"])
        assert ch[2].rpartition("_")[2] == row["from"] and ch.to.rpartition("_")[2] == row["to"]
        assert int(ch.dir) == int(row["to"]) - int(row["from"]) in (-1, 1)


def test_coordinates_lie_on_the_lanes_of_the_sumo_backends_network(written):
    from neolane.backends.sumo_network import build_network
    from neolane.settings import ParamError

    try:
        net = sumolib.net.readNet(str(build_network(SPEC)))
    except ParamError as e:
        pytest.skip(str(e))
    for step, veh in sumolib.xml.parse_fast_nested(
            str(written / "t.xml"), "timestep", ["time"], "vehicle", ["x", "y", "pos", "lane"]):
        lane = net.getLane(veh.lane)
        (_, y0), (_, y1) = lane.getShape()
        assert y0 == y1 == pytest.approx(float(veh.y), abs=1e-3)  # on the lane's centre line
        # on the lane's edge, between its junctions, at its lane position
        x0 = lane.getEdge().getFromNode().getCoord()[0]
        x1 = lane.getEdge().getToNode().getCoord()[0]
        assert x0 - 1e-3 <= float(veh.x) <= x1 + 1e-3
        assert float(veh.pos) == pytest.approx(float(veh.x) - x0, abs=2e-3)


def test_run_writes_fcd_xml_with_trajectories_xml(tmp_path, capsys):
    from neolane.cli import main

    out = tmp_path / "m.xml"
    assert main(["run", "mandatory", "--seeds", "1", "--horizon", "20", "--trajectories",
                 str(out)]) == 0
    steps = list(sumolib.xml.parse_fast(str(out), "timestep", ["time"]))
    assert [float(s.time) for s in steps] == [float(t) for t in range(21)]  # every 1 s
    assert (tmp_path / "m_lanechanges.xml").exists() and (tmp_path / "m.xml.config.toml").exists()


@settings(max_examples=200, deadline=None)
@given(length=st.floats(250.0, 5000.0), share=st.floats(0.05, 0.95),
       pos=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_sumo_lane_positions_add_up_to_the_road_position(length, share, pos):
    """On a road with a diverge at ramp_pos: main before it, main2 from it on, and the
    edge's start plus the position on the edge is the position on the road."""
    from neolane.io import sumo_lanes

    spec = small_spec(length=length, ramp_pos=share * length, kind="none")
    x = np.array(pos) * length
    lanes, on_edge = sumo_lanes(spec, np.zeros(len(x), np.int64), x)
    second = x >= share * length
    assert list(lanes) == ["main2_0" if s else "main_0" for s in second]
    assert np.allclose(on_edge + np.where(second, share * length, 0.0), x)
    assert np.all(on_edge >= 0.0)


def test_sumo_lanes_on_corridor_roads_by_hand():
    """The on-ramp road's edges are main [0, 800) with lanes 1-3, main2 [800, 1050) with
    the acceleration lane 0 too, main3 from 1050 m; the lane-closure road's lane 0 is
    closed over [1200, 1600) (main2 holds lanes 1-2): SUMO's index is neolane's lane
    minus the edge's lowest lane."""
    from neolane import scenarios
    from neolane.io import lane_y, sumo_lanes

    onramp = scenarios.build("onramp")
    lanes, on_edge = sumo_lanes(onramp, np.array([1, 0, 3, 3]), np.array([100.0, 900.0, 900.0,
                                                                         1500.0]))
    assert list(lanes) == ["main_0", "main2_0", "main2_3", "main3_2"]
    assert np.allclose(on_edge, [100.0, 100.0, 100.0, 450.0])
    assert np.allclose(lane_y(onramp, np.array([0, 3])), [-3.5 * 3.2, -0.5 * 3.2])
    closure = scenarios.build("lane-closure")
    lanes, on_edge = sumo_lanes(closure, np.array([0, 2, 1, 0]), np.array([1199.0, 1300.0,
                                                                          1300.0, 1700.0]))
    assert list(lanes) == ["main_0", "main2_1", "main2_0", "main3_0"]
    assert np.allclose(on_edge, [1199.0, 100.0, 100.0, 100.0])


@pytest.mark.parametrize("scenario", ["onramp", "lane-closure"])
def test_sumo_lanes_lie_on_the_networks_lanes_on_corridor_roads(scenario):
    """Every lane and position where the road's geometry has a lane maps to a lane of the
    SUMO backend's network on that road, at its y, within its edge's length."""
    from neolane import scenarios
    from neolane.backends.sumo_network import build_network
    from neolane.io import lane_y, sumo_lanes
    from neolane.settings import ParamError
    from neolane.settings.geometry import Geometry

    spec = scenarios.build(scenario)
    geo = Geometry.of(spec)
    try:
        net = sumolib.net.readNet(str(build_network(spec)))
    except ParamError as e:
        pytest.skip(str(e))
    pts = [(ln, x) for ln in range(geo.n_lanes) for x in np.arange(5.0, geo.length, 50.0)
           if geo.exists(ln, x)]
    lane, x = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    ids, on_edge = sumo_lanes(spec, lane, x)
    for sid, pos, y in zip(ids, on_edge, lane_y(spec, lane)):
        sumo_lane = net.getLane(sid)
        assert 0.0 <= pos <= sumo_lane.getLength() + 1e-6
        assert sumo_lane.getShape()[0][1] == pytest.approx(y, abs=1e-3)
