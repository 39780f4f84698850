"""The road as data (issue 24): on-ramps, off-ramps and closures as list settings (TOML
arrays of tables), their checks (one line naming the field, exit code 2), the store's JSON
text columns and unchanged run keys, the corridor scenarios and the road in
``neolane run --json``. Nothing here simulates a corridor road."""

import hashlib
import json
import tomllib

import pytest

from neolane import scenarios
from neolane.cli import main
from neolane.runs.grid import expand, make_run, run_key
from neolane.runs.replay import spec_of_row
from neolane.runs.store import ADDED_SETTINGS, COLUMN_NAMES, Store, setting_values
from neolane.settings import BY_KEY, ParamError, resolve
from neolane.settings.geometry import Closure, Geometry, OffRamp, OnRamp
from neolane.summary import json_head

ONRAMP_TOML = """scenario = "discretionary"
incident = "none"
[[road.onramps]]
pos = 800.0
length = 250.0
inflow = 600.0
"""


def _spec(toml: str):
    return resolve.resolve(resolve.layer(tomllib.loads(toml)))[0]


def _error(toml: str) -> str:
    with pytest.raises(ParamError) as e:
        _spec(toml)
    return str(e.value)


def _road(**road) -> str:
    """A config of the discretionary road (no incident) with road tables added."""
    lines = ['scenario = "discretionary"', 'incident = "none"']
    for key, entries in road.items():
        for entry in entries:
            lines.append(f"[[road.{key}]]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


# -- list settings: TOML arrays of tables ---------------------------------------------------

def test_arrays_of_tables_are_the_road_lists():
    spec = _spec(ONRAMP_TOML)
    assert spec.road.onramps == (OnRamp(800.0, 250.0, 600.0),)
    assert isinstance(spec.road.onramps[0].pos, float)
    spec = _spec(_road(offramps=[{"pos": 1500, "share": 0.1}],
                       closures=[{"lane": 2, "start": 1000, "end": 1200}]))
    assert spec.road.offramps == (OffRamp(1500.0, 0.1),)
    assert spec.road.closures == (Closure(2, 1000.0, 1200.0),)
    inline = 'scenario = "discretionary"\n[road]\nclosures = [{lane = 2, start = 10, end = 20}]\n'
    assert _spec(inline).road.closures == (Closure(2, 10.0, 20.0),)


def test_entries_are_kept_sorted_so_one_road_has_one_key():
    a = _road(onramps=[{"pos": 1200, "length": 100, "inflow": 300},
                       {"pos": 400, "length": 100, "inflow": 500}])
    b = _road(onramps=[{"pos": 400, "length": 100, "inflow": 500},
                       {"pos": 1200, "length": 100, "inflow": 300}])
    assert _spec(a) == _spec(b)
    assert [r.pos for r in _spec(a).road.onramps] == [400.0, 1200.0]
    assert run_key(_spec(a), 0) == run_key(_spec(b), 0)


@pytest.mark.parametrize("toml, message", [
    (_road(onramps=[{"pos": 100, "length": 50, "inflow": 60},
                    {"pos": 800, "length": 0, "inflow": 600}]),
     "road.onramps[1].length: must be a number in (0, 1e+06], got 0"),
    (_road(onramps=[{"pos": 800, "length": 250, "inflow": 0}]),
     "road.onramps[0].inflow: must be a number in (0, 10000], got 0"),
    (_road(onramps=[{"pos": -1, "length": 250, "inflow": 600}]),
     "road.onramps[0].pos: must be a number in [0, 1e+06], got -1"),
    (_road(onramps=[{"pos": 800, "length": 250}]),
     "road.onramps[0].inflow: required (a number in (0, 10000])"),
    (_road(onramps=[{"pos": 800, "length": 250, "inflow": 600, "lanes": 2}]),
     "road.onramps[0].lanes: unknown field (allowed: pos, length, inflow)"),
    (_road(offramps=[{"pos": 1500, "share": 1.5}]),
     "road.offramps[0].share: must be a number in [0, 1], got 1.5"),
    (_road(closures=[{"lane": 1.5, "start": 0, "end": 10}]),
     "road.closures[0].lane: must be an integer in [0, 16], got 1.5"),
    ('scenario = "discretionary"\n[road]\nonramps = 800\n',
     "road.onramps: must be a list of tables of pos, length, inflow, got 800"),
    ('scenario = "discretionary"\n[road]\nonramps = [800]\n',
     "road.onramps[0]: must be a table of pos, length, inflow, got 800"),
])
def test_a_bad_entry_is_one_line_naming_its_field(toml, message):
    assert _error(toml) == message


def test_entries_made_in_python_are_checked_too():
    with pytest.raises(ParamError, match=r"^onramp\.length: must be a number in \(0, "):
        OnRamp(800.0, 0.0, 600.0)
    with pytest.raises(ParamError, match=r"^closure\.lane: must be an integer"):
        Closure(-1, 0.0, 10.0)


def test_cli_exits_2_with_one_line(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(_road(onramps=[{"pos": 800, "length": 0, "inflow": 600}]))
    assert main(["run", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert err == ("neolane: error: road.onramps[0].length: must be a number in (0, 1e+06], "
                   "got 0\n")
    assert main(["run", "onramp", "--set", "road.onramps=[{pos=1, length=0, inflow=3}]"]) == 2
    assert capsys.readouterr().err == ("neolane: error: road.onramps[0].length: must be a "
                                       "number in (0, 1e+06], got 0\n")


# -- checks across entries and sections -----------------------------------------------------

CROSS = [
    (_road(onramps=[{"pos": 800, "length": 250, "inflow": 600},
                    {"pos": 1000, "length": 250, "inflow": 600}]),
     "road.onramps[1].pos: its acceleration lane [1000, 1250) m overlaps or touches that of "
     "road.onramps[0], [800, 1050) m"),
    (_road(onramps=[{"pos": 1050, "length": 100, "inflow": 600},
                    {"pos": 800, "length": 250, "inflow": 600}]),
     "road.onramps[0].pos: its acceleration lane [1050, 1150) m overlaps or touches that of "
     "road.onramps[1], [800, 1050) m"),
    (_road(onramps=[{"pos": 1900, "length": 250, "inflow": 600}]),
     "road.onramps[0].length: its acceleration lane [1900, 2150) m ends beyond road.length "
     "= 2000 m"),
    (_road(onramps=[{"pos": 800, "length": 250, "inflow": 600}],
           offramps=[{"pos": 900, "share": 0.1}]),
     "road.offramps[0].pos: 900 m lies in the acceleration lane of road.onramps[0], "
     "[800, 1050) m"),
    (_road(offramps=[{"pos": 2000, "share": 0.1}]),
     "road.offramps[0].pos: must be in (10, 2000) (after road.fail_offset, before the road's "
     "end), got 2000"),
    (_road(offramps=[{"pos": 5, "share": 0.1}]),
     "road.offramps[0].pos: must be in (10, 2000) (after road.fail_offset, before the road's "
     "end), got 5"),
    (_road(offramps=[{"pos": 900, "share": 0.1}, {"pos": 900, "share": 0.2}]),
     "road.offramps[1].pos: road.offramps[0].pos diverges at 900 m already"),
    (_road(closures=[{"lane": 0, "start": 100, "end": 300}, {"lane": 1, "start": 200,
                     "end": 400}, {"lane": 2, "start": 250, "end": 260}]),
     "road.closures[2]: closes the last open lane at 250 m (some lane must exist at every "
     "position)"),
    (_road(closures=[{"lane": 0, "start": 0, "end": 300}, {"lane": 1, "start": 0, "end": 10},
                     {"lane": 2, "start": 0, "end": 2000}]),
     "road.closures[2]: closes the last open lane at 0 m (some lane must exist at every "
     "position)"),
    (_road(onramps=[{"pos": 0, "length": 250, "inflow": 600}],
           closures=[{"lane": k, "start": 0, "end": 100} for k in (1, 2, 3)]),
     "road.closures[2]: closes the last main lane at 0 m, where the main road's traffic "
     "enters"),
    (_road(onramps=[{"pos": 800, "length": 250, "inflow": 600}],
           closures=[{"lane": 0, "start": 1200, "end": 1600}]),
     "road.closures[0].lane: must be a main lane, in [1, 3] (lane 0 is the acceleration "
     "lane), got 0"),
    (_road(closures=[{"lane": 3, "start": 1200, "end": 1600}]),
     "road.closures[0].lane: must be a main lane, in [0, 2], got 3"),
    (_road(closures=[{"lane": 1, "start": 1600, "end": 1600}]),
     "road.closures[0].end: must be above its start 1600 m, got 1600"),
    (_road(closures=[{"lane": 1, "start": 1600, "end": 2500}]),
     "road.closures[0].end: must be at most road.length = 2000 m (a closure to the end is a "
     "lane drop), got 2500"),
    ('scenario = "mandatory"\nincident = "none"\n[[road.offramps]]\npos = 1000\nshare = 0.9\n',
     "road.offramps: the shares routed to the off-ramps sum to 1.1 with "
     "demand.routed_share = 0.2, more than 1"),
    (_road(offramps=[{"pos": 1000, "share": 0.6}, {"pos": 1500, "share": 0.6}]),
     "road.offramps: the shares routed to the off-ramps sum to 1.2 with "
     "demand.routed_share = 0, more than 1"),
    ('scenario = "mandatory"\nincident = "none"\n[road]\nramp_pos = 900\n'
     '[[road.onramps]]\npos = 800\nlength = 250\ninflow = 600\n',
     "road.ramp_pos: 900 m lies in the acceleration lane of road.onramps[0], [800, 1050) m"),
    ('scenario = "mandatory"\nincident = "none"\n[road]\nramp_pos = 1500\n'
     '[[road.offramps]]\npos = 1500\nshare = 0.1\n',
     "road.offramps[0].pos: road.ramp_pos diverges at 1500 m already"),
    ('scenario = "mandatory"\nincident = "none"\n[road]\nramp_pos = 2000\n'
     '[[road.offramps]]\npos = 1500\nshare = 0.1\n',
     "road.ramp_pos: must be below road.length = 2000 m on a road with on-ramps, off-ramps "
     "or closures, got 2000"),
    ('scenario = "onramp"\n[incident]\nkind = "stopped"\nlane = 0\npos = 1500\n',
     "incident.lane: lane 0 does not exist at incident.pos = 1500 m (lanes there: 1, 2, 3)"),
    ('scenario = "lane-closure"\n[incident]\nkind = "stopped"\nlane = 0\npos = 1300\n',
     "incident.lane: lane 0 does not exist at incident.pos = 1300 m (lanes there: 1, 2)"),
    ('scenario = "onramp"\n[incident]\nkind = "stopped"\nlane = 4\npos = 1500\n',
     "incident.lane: must be in [0, 3], got 4"),
]


@pytest.mark.parametrize("toml, message", CROSS, ids=[m.split(":")[0] for _, m in CROSS])
def test_checks_across_entries_name_the_field(toml, message):
    assert _error(toml) == message


def test_what_the_checks_allow():
    # a closure ending where an acceleration lane starts; a lane drop to the road end;
    # the incident in an acceleration lane where it exists; the shares summing to 1
    spec = _spec('scenario = "onramp"\n[incident]\nkind = "stopped"\nlane = 0\n'
                 'pos = 900\n[[road.closures]]\nlane = 3\nstart = 1500\nend = 2000\n'
                 '[[road.offramps]]\npos = 1900\nshare = 1.0\n')
    geo = Geometry.of(spec)
    assert geo.lanes_json() == [[0, 800.0, 1050.0], [1, 0.0, 2000.0], [2, 0.0, 2000.0],
                                [3, 0.0, 1500.0]]
    assert geo.offramps == ((1900.0, 1, 1.0),)
    # the paper's ramp and the off-ramp list together: the shares add up, both are ramps
    spec = _spec('scenario = "mandatory"\nincident = "none"\n[[road.offramps]]\npos = 1000\n'
                 'share = 0.8\n')
    assert Geometry.of(spec).offramps == ((1000.0, 0, 0.8), (1900.0, 0, 0.2))


def test_demand_above_capacity_is_accepted_and_every_arrival_scheduled():
    """Demand no road carries is valid input: the arrivals wait (the run's ``waiting``),
    they are not refused."""
    from neolane.arrivals import schedule

    spec = scenarios.build("onramp", inflow=10000, horizon=60.0,
                           **{"road.onramps": [{"pos": 800, "length": 250, "inflow": 10000}]})
    arrivals = schedule(spec, 0)
    assert len(arrivals) == 60 * 10000 * 3 // 3600 + 60 * 10000 // 3600 + 1


# -- the store, the run key, the resolved config --------------------------------------------

PAPER_KEYS = (5216, "e4b745668f25a585f1033b49ad503011532e04bb")
"""Count and SHA-1 of the run keys of the paper's reproduction, ablations and sensitivity
under both presets, one seed each, as before the road lists existed."""


def test_the_papers_run_keys_are_unchanged():
    from neolane.paper import experiments as paper
    from neolane.paper import studies

    keys = []
    for preset in ("paper", "realistic"):
        keys += [r.key for r in paper.runs(n_runs=1, preset=preset)]
        for study in ("ablations", "sensitivity"):  # the studies older than the lists
            rows, _ = studies.runs(study, preset, 1)
            keys += [r.key for rs in rows for r in rs]
    assert (len(keys), hashlib.sha1("\n".join(keys).encode()).hexdigest()) == PAPER_KEYS


def test_the_run_key_leaves_out_empty_lists_only():
    plain = make_run({"scenario": "discretionary"}, 0)
    assert plain.key == "7f8ec39d2f93265a20689c8a90542d7f3dda1cb3"  # as before the lists
    closed = make_run({"scenario": "discretionary", "incident": "none",
                       "road": {"closures": [{"lane": 2, "start": 100, "end": 200}]}}, 0)
    assert closed.key != make_run({"scenario": "discretionary", "incident": "none"}, 0).key


def test_store_columns_are_compact_json_text_read_back_exactly():
    spec = scenarios.build("corridor")
    values = setting_values(spec)
    assert values["road_onramps"] == ('[{"inflow":500.0,"length":250.0,"pos":1000.0},'
                                      '{"inflow":500.0,"length":250.0,"pos":5000.0}]')
    assert values["road_offramps"] == '[{"pos":3000.0,"share":0.1},{"pos":7500.0,"share":0.1}]'
    assert values["road_closures"] == '[{"end":6500.0,"lane":3,"start":6000.0}]'
    assert setting_values(scenarios.build("mandatory"))["road_closures"] == "[]"
    assert spec_of_row({**values}) == spec
    assert BY_KEY["road.closures"].check("") == ()
    with pytest.raises(ParamError, match=r"^road_closures: must be a list of tables"):
        BY_KEY["road.closures"].check("{not json", "road_closures")


def test_a_store_older_than_the_road_lists_gets_their_columns(tmp_path):
    """A store written before the lists existed opens with them filled as "[]" (the road its
    runs had), and its runs are found by their keys."""
    import duckdb

    from helpers import store_without
    from neolane.runs.replay import find

    lists = ("road_onramps", "road_offramps", "road_closures")
    assert {k: ADDED_SETTINGS[k] for k in lists} == dict.fromkeys(lists, "[]")
    path = tmp_path / "old.duckdb"
    runs = store_without(path, lists)
    with Store(path) as store:
        assert find(store, runs[0].key).spec == runs[0].spec
        names, rows = store.select("SELECT road_onramps, road_closures FROM runs")
    assert rows == [("[]", "[]")] * 2
    con = duckdb.connect(str(path), read_only=True)
    assert [d[0] for d in con.execute("SELECT * FROM runs LIMIT 0").description] == COLUMN_NAMES
    con.close()


@pytest.mark.parametrize("name", ["onramp", "lane-closure", "corridor"])
def test_resolved_config_round_trips_the_road(name):
    flat = resolve.layer({"scenario": name, "inflow": 900})
    spec, opts = resolve.resolve(flat)
    text = resolve.dump_toml(spec, opts, "test")
    assert "# onramps = [" in text or name == "lane-closure"
    assert resolve.resolve(resolve.layer(tomllib.loads(text)))[0] == spec
    changed = spec.replace(road=spec.road.replace(closures=(Closure(1, 10.0, 20.0),)))
    text = resolve.dump_toml(changed, opts, "test")
    assert "\nclosures = [{lane = 1, start = 10.0, end = 20.0}]\n" in text
    assert resolve.resolve(resolve.layer(tomllib.loads(text)))[0] == changed


def test_sweeps_over_scalar_settings_of_a_corridor_scenario():
    runs = expand({"scenario": "corridor", "preset": "realistic"},
                  {"inflow": [800, 1000], "lc": {"x_safe": [50.0, 100.0]},
                   "incident": ["none", "stopped"]}, [0, 1])
    assert len(runs) == len({r.key for r in runs}) == 16
    assert {r.spec.road for r in runs} == {scenarios.build("corridor").road}
    assert {(r.spec.incident.kind, r.spec.incident.lane) for r in runs} == {("none", 0),
                                                                           ("stopped", 1)}
    # a grid over a list setting: one point per road
    roads = expand({"scenario": "onramp"}, {"road": {"onramps": [
        [{"pos": 800, "length": 250, "inflow": 600}],
        [{"pos": 800, "length": 150, "inflow": 600}]]}}, [0])
    assert [r.spec.road.onramps[0].length for r in roads] == [250.0, 150.0]


# -- scenarios ------------------------------------------------------------------------------

def test_corridor_scenarios_are_the_contracts_roads():
    onramp = scenarios.build("onramp")
    assert Geometry.of(onramp).lanes_json() == [[0, 800.0, 1050.0], [1, 0.0, 2000.0],
                                                [2, 0.0, 2000.0], [3, 0.0, 2000.0]]
    assert onramp.demand.inflow == 1200.0 and onramp.incident.kind == "none"
    closure = scenarios.build("lane-closure")
    assert closure.road.closures == (Closure(0, 1200.0, 1600.0),)
    assert closure.demand.inflow == 1000.0 and closure.incident.kind == "none"
    corridor = scenarios.build("corridor")
    geo = Geometry.of(corridor)
    assert corridor.road.length == 9000.0 and geo.n_lanes == 4 and geo.aux == 1
    assert corridor.road.onramps == (OnRamp(1000.0, 250.0, 500.0), OnRamp(5000.0, 250.0, 500.0))
    assert geo.offramps == ((3000.0, 1, 0.1), (7500.0, 1, 0.1))
    assert corridor.road.closures == (Closure(3, 6000.0, 6500.0),)
    assert corridor.demand.inflow == 1000.0 and corridor.incident.kind == "none"
    assert not geo.plain


@pytest.mark.parametrize("name", ["onramp", "lane-closure", "corridor"])
@pytest.mark.parametrize("kind", ["stopped", "slow"])
def test_incidents_stand_on_a_main_lane_of_the_road(name, kind):
    spec = scenarios.build(name, kind)
    geo = Geometry.of(spec)
    inc = spec.incident
    assert inc.kind == kind and inc.lane == 1 and geo.exists(inc.lane, inc.pos)
    assert inc.lane >= geo.aux
    # the slow vehicle never changes lanes: its lane runs to the road end
    assert geo.lane_end(inc.lane, inc.pos) == float("inf")
    assert inc.pos == {"stopped": 2500.0 if name == "corridor" else 1500.0,
                       "slow": 100.0}[kind]


def test_scenarios_command_lists_every_scenario(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in scenarios.SCENARIOS:
        assert f"\n{name}: " in f"\n{out}"
    assert "lanes 0 [800, 1050), 1 [0, 2000), 2 [0, 2000), 3 [0, 2000) m; on-ramp at 800 m " \
        "(250 m, 600 veh/h)" in out
    assert "stopped in lane 1 at 2500 m" in out


# -- the road in neolane run --json ---------------------------------------------------------

def test_json_head_carries_the_corridor_geometry():
    spec, opts = resolve.resolve(resolve.layer({"scenario": "corridor"}))
    road = json.loads(json.dumps(json_head(spec, opts, {})))["road"]
    assert road["lanes"] == [[0, 1000.0, 1250.0], [0, 5000.0, 5250.0], [1, 0.0, 9000.0],
                             [2, 0.0, 9000.0], [3, 0.0, 6000.0], [3, 6500.0, 9000.0]]
    assert road["main_lanes"] == [1, 2, 3] and road["n_lanes"] == 4
    assert road["entrances"] == [[1, 0.0], [2, 0.0], [3, 0.0], [0, 1000.0], [0, 5000.0]]
    assert road["onramps"] == [{"pos": 1000.0, "length": 250.0, "inflow": 500.0},
                               {"pos": 5000.0, "length": 250.0, "inflow": 500.0}]
    assert road["offramps"] == [{"pos": 3000.0, "share": 0.1, "lane": 1},
                                {"pos": 7500.0, "share": 0.1, "lane": 1}]
    assert road["closures"] == [{"lane": 3, "start": 6000.0, "end": 6500.0}]


def test_run_json_has_the_road_of_a_plain_run(capsys):
    assert main(["run", "mandatory", "--json", "--horizon", "20", "--seeds", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["road"]["lanes"] == [[0, 0.0, 2000.0], [1, 0.0, 2000.0], [2, 0.0, 2000.0]]
    assert out["road"]["offramps"] == [{"pos": 1900.0, "share": 0.2, "lane": 0}]
    assert out["road"]["onramps"] == out["road"]["closures"] == []
    assert out["spec"]["road"]["onramps"] == []
