"""The settings schema: every declared setting reaches every place derived from it (CLI,
TOML, --set, sweeps, the store, the resolved config, the compiled record, the docs), with
a value different from its default, so a setting missing anywhere fails here."""

import dataclasses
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
    if s.entry is not None:  # lists of tables come from config files and sweeps only
        with pytest.raises(ParamError, match=rf"^{s.key}: a list of tables is not set with"):
            resolve.parse_assignment(f"{s.key}={resolve.toml_value(value)}")
    else:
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
