"""Resolving settings: config files, command-line options, ``--set`` and sweep points
become one flat dict ``{'section.name': value}`` (run options under 'run.'), merged in
order of precedence, lowest first: scenario and model defaults, the preset
(settings/presets/NAME.toml), config file, command-line options, ``--set``. Every key names exactly one setting, so a value given later always
wins (an alias such as ``inflow`` and the table entry ``[demand] inflow`` are the same
key). Values are type- and range-checked as they are read; checks across fields run once,
on the final settings.
"""

from __future__ import annotations

import dataclasses
import tomllib

from neolane import scenarios
from neolane.settings import SECTIONS, SPEC_SETTINGS, RunOptions, RunSpec
from neolane.settings.flat import apply, layer
from neolane.settings.run import PRESETS_DIR
from neolane.settings.schema import ParamError

SIMULATION_OPTIONS = ("scenario", "model", "preset", "seeds", "seed", "backend",
                      "sumo_insertion")
"""Run options that decide what is simulated (written to the resolved config; the
incident is written as its [incident] table, since TOML allows no key of that name
beside the table)."""
SWEEP_OPTIONS = ("scenario", "incident", "model", "preset")
"""Run options a sweep may set or vary (besides every parameter)."""


def check_toml_integers(value, where: str = "") -> None:
    """ParamError for an integer outside 64 bits anywhere in TOML data (TOML's own limit,
    which Python's reader does not enforce)."""
    if isinstance(value, dict):
        for k, v in value.items():
            check_toml_integers(v, f"{where}.{k}" if where else str(k))
    elif isinstance(value, list):
        for v in value:
            check_toml_integers(v, where)
    elif isinstance(value, int) and not isinstance(value, bool) \
            and not -2 ** 63 <= value < 2 ** 63:
        raise ParamError(f"{where}: TOML integers must fit in 64 bits, got a "
                         f"{len(str(abs(value)))}-digit number")


def load_toml(path: str, what: str = "config") -> dict:
    """The raw dict of a TOML file, its integers checked (ParamError, naming ``what``,
    when unreadable)."""
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
        check_toml_integers(raw)
        return raw
    except FileNotFoundError:
        raise ParamError(f"{what}: file not found: {path}") from None
    except IsADirectoryError:
        raise ParamError(f"{what}: {path} is a directory, not a TOML file") from None
    except OSError as e:
        raise ParamError(f"{what}: cannot read {path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ParamError(f"{what}: {path} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"{what}: {path} is not valid TOML: {e}") from None


def parse_assignment(text: str) -> dict:
    """``section.field=value`` (the value read as TOML, else as a string) -> one flat
    entry. A list setting's value is a TOML array of inline tables
    (``incident.extra=[{kind = "stopped", lane = 1, pos = 900.0}]``) or its JSON text."""
    key, sep, raw = text.partition("=")
    section, dot, field = key.strip().partition(".")
    if not sep or not dot or not field:
        raise ParamError(f"set: expected section.field=value, got {text!r}")
    if section not in SECTIONS:
        raise ParamError(f"set: SECTION must be one of {', '.join(SECTIONS)}, got {section!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    check_toml_integers(value, f"{section}.{field}")
    return layer({f"{section}.{field}": value})


def options(flat: dict) -> RunOptions:
    """The run options of flat settings (defaults where not given); ParamError without a
    scenario."""
    opts = RunOptions(**{k[4:]: v for k, v in flat.items() if k.startswith("run.")})
    if opts.scenario is None:
        raise ParamError(f"scenario: required, one of {', '.join(scenarios.SCENARIOS)}")
    return opts


def preset(name: str) -> dict:
    """The flat parameters of a preset (cached: presets are read once)."""
    if name not in _PRESETS:
        raw = load_toml(str(PRESETS_DIR / f"{name}.toml"), "preset")
        _PRESETS[name] = layer(raw, allowed_options=())
    return _PRESETS[name]


_PRESETS: dict = {}


def base_spec(opts: RunOptions) -> RunSpec:
    """The spec of the options' scenario, incident, CAV model and preset, before any
    parameter given by the user."""
    spec = scenarios.build(opts.scenario, opts.incident, model=opts.model)
    return apply(spec, preset(opts.preset))


def resolve(flat: dict) -> tuple[RunSpec, RunOptions]:
    """The RunSpec and run options of flat settings."""
    opts = options(flat)
    return apply(base_spec(opts), flat), opts


def toml_value(value) -> str:
    """A value as TOML (None as "none"; a list setting's entries as an array of inline
    tables)."""
    if isinstance(value, tuple):
        tables = (", ".join(f"{k} = {toml_value(v)}" for k, v in dataclasses.asdict(e).items())
                  for e in value)
        return "[" + ", ".join(f"{{{t}}}" for t in tables) + "]"
    if value is None:
        return '"none"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def dump_toml(spec: RunSpec, opts: RunOptions, version: str) -> str:
    """The resolved configuration, loadable with ``--config``: the simulation options,
    then every parameter, active where it differs from the defaults of the scenario and
    model (and preset), commented out where it equals them."""
    base = base_spec(dataclasses.replace(opts, incident=None))
    lines = [f"# neolane {version}: resolved configuration (parameters equal to the "
             "scenario's and model's defaults are commented out)"]
    for name in SIMULATION_OPTIONS:
        if getattr(opts, name) is not None:
            lines.append(f"{name} = {toml_value(getattr(opts, name))}")
    section = None
    for s in SPEC_SETTINGS:
        if s.section != section:
            section = s.section
            lines.append(f"\n[{section}]")
        value = getattr(getattr(spec, section), s.name)
        same = value == getattr(getattr(base, section), s.name)
        lines.append(f"{'# ' if same else ''}{s.name} = {toml_value(value)}")
    return "\n".join(lines) + "\n"
