"""The settings schema: every declared setting reaches every place derived from it (CLI,
TOML, --set, sweeps, the store, the resolved config, the compiled record, the docs), with
a value different from its default, so a setting missing anywhere fails here."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from neolane.cli import build_parser
from neolane.controller.record import (
    DERIVED, RECORD_SETTINGS, RUN_DTYPE, WEIGHT_COLUMNS, pack_run, pack_weights,
)
from neolane.runs.grid import make_run
from neolane.runs.store import COLUMN_NAMES, setting_values
from neolane.settings import (
    BY_ALIAS, PER_CLASS, RUN_SETTINGS, SPEC_SETTINGS, ParamError, RunSpec, Setting, resolve,
)
from neolane.settings.geometry import Closure, OffRamp, OnRamp
from neolane.settings.spec import ExtraIncident
from neolane.settings.table import markdown

BASE = {"scenario": "mandatory", "model": "neo"}  # its default incident: slow


def other_value(s: Setting, spec: RunSpec):
    """A legal value of ``s`` different from its value in ``spec``."""
    current = getattr(getattr(spec, s.section), s.name)
    if s.type is bool:
        return not current
    if s.choices:
        return next(c for c in s.choices if c != current)
    if s.entry is not None:  # a list setting: one entry that fits the mandatory road
        return {"road.onramps": (OnRamp(1000.0, 200.0, 400.0),),
                "road.offramps": (OffRamp(1000.0, 0.1),),
                "road.closures": (Closure(2, 500.0, 800.0),),
                "incident.extra": (ExtraIncident("stopped", 2, 900.0, 0.0, 60.0, 300.0),)}[s.key]
    if s.key == "road.ramp_pos":
        return 1800.0
    if s.key == "road.n_lanes":
        return 4
    if s.key == "incident.lane":
        return 1
    if s.key == "sim.horizon":
        return 600.0
    if s.key == "lc.b_safe":
        return 3.0  # b_safe_urgent must stay >= b_safe
    if s.key == "idm.insert_decel":
        return 3.0  # a deceleration in (0, 20] m/s2
    if current is None:
        return 50.0
    if s.key in ("sim.dt", "detection.period"):
        return 0.5
    lo = s.lo if s.lo > -np.inf else 0.0
    hi = min(s.hi, current * 4 + 1.0)
    value = (lo + hi) / 2 if not s.type is int else int(lo + 1)
    return value if value != current else value / 2


def _point(s: Setting, value) -> dict:
    point = dict(BASE)
    if s.key == "incident.speed" or (s.key == "incident.kind" and value == "slow"):
        point["incident.speed"] = 3.0
    if s.key == "road.onramps":  # lane 0 is then the acceleration lane
        point["incident.lane"] = 1
    point[s.key] = value
    return point


@pytest.mark.parametrize("s", SPEC_SETTINGS, ids=lambda s: s.key)
def test_every_parameter_reaches_every_derived_place(s):
    base_spec, _ = resolve.resolve(resolve.layer(BASE))
    value = other_value(s, base_spec)
    if s.key == "incident.kind" and value == "stopped":
        value = "none"
    # a sweep point (dotted key), a config-file table and --set give the same spec
    spec = make_run(_point(s, value), 0).spec
    assert getattr(getattr(spec, s.section), s.name) == value
    table = {k: v for k, v in _point(s, value).items() if "." not in k}
    table.setdefault(s.section, {})[s.name] = value
    for k, v in _point(s, value).items():
        if "." in k and k != s.key:
            sec, _, name = k.partition(".")
            table.setdefault(sec, {})[name] = v
    assert resolve.resolve(resolve.layer(table))[0] == spec
    flat = resolve.layer({k: v for k, v in _point(s, value).items() if k != s.key})
    flat.update(resolve.parse_assignment(f"{s.key}={resolve.toml_value(value)}"))
    assert resolve.resolve(flat)[0] == spec
    # the alias is a top-level key and a CLI flag
    if s.alias:
        assert resolve.layer({s.alias: value}) == {s.key: value}
        assert f"--{s.alias.replace('_', '-')}" in build_parser()._subparsers._group_actions[0] \
            .choices["run"].format_help()
    # the store has its column and stores the simulated value
    assert s.column in COLUMN_NAMES
    assert setting_values(spec)[s.column] == s.stored(value)
    assert s.check(setting_values(spec)[s.column]) == value  # as a replay reads it back
    # the resolved config round-trips exactly, with the value written in its table
    opts = resolve.options(resolve.layer(BASE))
    text = resolve.dump_toml(spec, opts, "test")
    assert resolve.resolve(resolve.layer(tomllib.loads(text)))[0] == spec
    # the compiled record or the per-class matrix carries it
    if s.compiled and s.section in PER_CLASS:
        row = pack_weights(spec)[1 if s.section == "cav" else 0]
        ref = pack_weights(base_spec)[1 if s.section == "cav" else 0]
        assert row[WEIGHT_COLUMNS.index(s.name)] != ref[WEIGHT_COLUMNS.index(s.name)]
    elif s.compiled:
        field = f"{s.section}_{s.name}"
        assert pack_run(spec)[field] != pack_run(base_spec)[field]
    # and the settings page documents it
    assert f"| `{s.key}` |" in Path("docs/settings.md").read_text()


def test_record_has_exactly_the_compiled_settings_and_the_derived_fields():
    names = [f"{s.section}_{s.name}" for s in RECORD_SETTINGS] + [d[0] for d in DERIVED]
    assert list(RUN_DTYPE.names) == names
    per_class = [s.name for s in SPEC_SETTINGS if s.compiled and s.section == PER_CLASS[0]]
    assert list(WEIGHT_COLUMNS) == per_class


def test_run_options_are_cli_flags_with_help():
    text = build_parser()._subparsers._group_actions[0].choices["run"].format_help()
    for s in RUN_SETTINGS:
        if s.name != "scenario":
            assert f"--{s.name.replace('_', '-')}" in text


def test_settings_page_is_up_to_date():
    assert Path("docs/settings.md").read_text() == markdown(), \
        "run: python -m neolane.settings.table > docs/settings.md"


def test_aliases_are_unique_and_store_columns_distinct():
    assert len(BY_ALIAS) == len([s for s in SPEC_SETTINGS + RUN_SETTINGS if s.alias])
    assert len(COLUMN_NAMES) == len({c.lower() for c in COLUMN_NAMES})


def test_out_of_range_value_names_the_setting_and_the_range():
    with pytest.raises(ParamError, match=r"^lc\.x_safe: must be a number in \[0, 10000\], got -1"):
        resolve.layer({"lc": {"x_safe": -1}})
    with pytest.raises(ParamError, match=r"^inflow: must be a number in \(0, 10000\], got 0"):
        resolve.layer({"inflow": 0})
    with pytest.raises(ParamError, match=r"^cav\.lc_model: must be one of mobil, "):
        resolve.layer({"cav.lc_model": "gipps"})


def test_incident_none_is_the_kind_none_not_the_default():
    spec, _ = resolve.resolve(resolve.layer({"scenario": "discretionary", "incident": "none"}))
    assert spec.incident.kind == "none"


# -- the settings of issue 25: several incidents, the V2X reception ---------------------------

EXTRA_TOML = """scenario = "discretionary"
[[incident.extra]]
kind = "stopped"
lane = 2
pos = 900.0
start = 60.0
end = 300.0
"""


def test_extra_incidents_from_toml_tables_and_from_set_are_the_same():
    import json

    spec = resolve.resolve(resolve.layer(tomllib.loads(EXTRA_TOML)))[0]
    assert spec.incident.extra == (ExtraIncident("stopped", 2, 900.0, 0.0, 60.0, 300.0),)
    assert [e.pos for e in spec.incident.all] == [1500.0, 900.0]  # the section's own first
    inline = '[{kind = "stopped", lane = 2, pos = 900.0, start = 60.0, end = 300.0}]'
    as_json = json.dumps([{"kind": "stopped", "lane": 2, "pos": 900, "start": 60, "end": 300}])
    for text in (inline, as_json):
        flat = resolve.layer({"scenario": "discretionary"})
        flat.update(resolve.parse_assignment(f"incident.extra={text}"))
        assert resolve.resolve(flat)[0] == spec
    assert make_run({"scenario": "discretionary", "incident.extra": json.loads(as_json)},
                    0).spec == spec  # a sweep point


@pytest.mark.parametrize("toml, message", [
    ('[[incident.extra]]\nkind = "stopped"\nlane = 1\npos = 900.0\nstart = 300.0\nend = 100.0\n',
     "incident.extra[0].end: must be above its start 300 s, got 100"),
    ('[[incident.extra]]\nkind = "slow"\nlane = 1\npos = 900.0\nspeed = 0.0\n',
     "incident.extra[0].speed: must be in (0, 100] for a slow incident, got 0"),
    ('[[incident.extra]]\nkind = "stopped"\nlane = 0\npos = 1497.0\n',
     "incident.extra[0].pos: overlaps incident in lane 0 (1500 m and 1497 m are closer than "
     "idm.length = 5 m while both exist)"),
    ('[incident]\nstart = 100.0\nend = 50.0\n',
     "incident.end: must be above incident.start = 100 s, got 50"),
])
def test_bad_incidents_name_the_entry(toml, message):
    with pytest.raises(ParamError) as e:
        resolve.resolve(resolve.layer(tomllib.loads('scenario = "discretionary"\n' + toml)))
    assert str(e.value) == message


def test_incidents_in_one_lane_may_overlap_in_place_when_not_in_time():
    toml = ('scenario = "discretionary"\n[incident]\nend = 300.0\n[[incident.extra]]\n'
            'kind = "stopped"\nlane = 0\npos = 1500.0\nstart = 300.0\n')
    spec = resolve.resolve(resolve.layer(tomllib.loads(toml)))[0]
    assert [(e.start, e.end) for e in spec.incident.all] == [(0.0, 300.0), (300.0, None)]


@pytest.mark.parametrize("key, value", [
    ("detection.latency", -1.0), ("detection.latency", float("inf")),
    ("detection.latency", float("nan")), ("detection.loss", 1.5), ("detection.loss", -0.1),
    ("detection.loss", float("nan")), ("detection.range", float("inf")),
    ("detection.max_age", float("inf")), ("detection.burst", float("nan")),
    ("incident.start", float("inf")), ("incident.end", float("nan")),
])
def test_reception_and_lifetime_settings_refuse_non_finite_and_out_of_range(key, value):
    with pytest.raises(ParamError, match=rf"^{key}: must be a number in "):
        resolve.layer({key: value})


def test_a_run_holds_at_most_63_blockages():
    def spec(n_extra, n_closures=0):
        extra = [{"kind": "stopped", "lane": i % 3, "pos": 10.0 * (i // 3)}
                 for i in range(n_extra)]
        closures = [{"lane": 2, "start": 1600.0 + 5 * i, "end": 1604.0 + 5 * i}
                    for i in range(n_closures)]
        return resolve.resolve(resolve.layer({"scenario": "discretionary", "incident.extra": extra,
                                              "road.closures": closures}))[0]

    assert len(spec(62).incident.all) == 63
    assert len(spec(60, 2).road.closures) == 2
    with pytest.raises(ParamError, match=r"^incident\.extra: a run holds at most 63 blockages "
                                         r"\(incident vehicles and road\.closures together\), "
                                         r"got 64$"):
        spec(63)
    with pytest.raises(ParamError, match=r"^incident\.extra: .* got 64$"):
        spec(61, 2)


def test_the_profile_sets_the_reception_fields_it_leaves_unset():
    from neolane.settings.spec import V2X_PROFILE_VALUES

    for profile, values in V2X_PROFILE_VALUES.items():
        spec = resolve.resolve(resolve.layer({"scenario": "discretionary",
                                              "detection.profile": profile}))[0]
        assert {k: getattr(spec.detection, k) for k in values} == values
        assert spec.detection.ideal == (profile == "ideal")
    spec = resolve.resolve(resolve.layer({"scenario": "discretionary",
                                          "detection.profile": "sidelink",
                                          "detection.latency": 2.0}))[0]
    assert (spec.detection.latency, spec.detection.range) == (2.0, 500.0)


def test_a_store_older_than_the_issue_25_settings_gets_their_columns(tmp_path):
    """A store written before the incidents' lifetimes and the reception existed opens with
    their columns filled with the values its runs had (a permanent incident, ideal
    reception), and its runs are found by their keys."""
    import duckdb

    from helpers import store_without
    from neolane.runs.replay import find
    from neolane.runs.store import ADDED_SETTINGS, Store

    new = {"incident_start": 0.0, "incident_end": None, "incident_extra": "[]",
           "detection_profile": "ideal", "detection_latency": 0.0, "detection_loss": 0.0,
           "detection_burst": None, "detection_range": None, "detection_max_age": None}
    assert {k: ADDED_SETTINGS[k] for k in new} == new
    path = tmp_path / "old.duckdb"
    runs = store_without(path, new)
    with Store(path, create=False) as store:  # a reader: a view, the file unchanged
        _, rows = store.select("SELECT incident_end, detection_latency, incident_extra FROM runs")
    assert rows == [(None, 0.0, "[]")] * 2
    with Store(path) as store:
        assert find(store, runs[0].key).spec == runs[0].spec
        _, rows = store.select("SELECT detection_profile, detection_range FROM runs")
    assert rows == [("ideal", None)] * 2
    con = duckdb.connect(str(path), read_only=True)
    assert [d[0] for d in con.execute("SELECT * FROM runs LIMIT 0").description] == COLUMN_NAMES
    con.close()


def test_run_json_carries_every_incident_and_the_reception(capsys):
    import json

    from neolane.cli import main

    assert main(["run", "discretionary", "--json", "--horizon", "5", "--seeds", "1",
                 "--set", "detection.profile=sidelink", "--set", "incident.end=600",
                 "--set", 'incident.extra=[{kind = "slow", lane = 1, pos = 200.0}]']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["incidents"] == [
        {"kind": "stopped", "lane": 0, "pos": 1500.0, "speed": 0.0, "start": 0.0, "end": 600.0},
        {"kind": "slow", "lane": 1, "pos": 200.0, "speed": 10.0, "start": 0.0, "end": None}]
    assert out["reception"] == {"profile": "sidelink", "latency": 0.1, "loss": 0.0,
                                "burst": None, "range": 500.0, "max_age": 20.0,
                                "ideal": False}
