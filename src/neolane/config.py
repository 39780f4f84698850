"""Run settings: the CLI options, TOML config files and ``section.field`` overrides.

Precedence, lowest first: scenario defaults, config file, command-line options, ``--set``.
A config file holds the option names as top-level keys (``inflow = 1400``) and, as tables
named after RunSpec sections, any parameter (``[idm]`` ``T = 1.5``); the file written next
to every output is of this form and can be passed back with ``--config``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass

from neolane import scenarios
from neolane.drivers import cav_weights
from neolane.params import Demand, ParamError, RunSpec


@dataclass(frozen=True)
class Option:
    """A run option: name (CLI ``--name-with-dashes``, config ``name``), type, default, help."""

    name: str
    type: type
    default: object
    help: str


OPTIONS = (
    Option("incident", str, None, "incident vehicle: stopped, slow or none "
           "(default: stopped for discretionary, slow for mandatory)"),
    Option("inflow", float, 1200.0, "demand per lane [veh/h/lane] (default: 1200)"),
    Option("penetration", float, 0.0, "probability that an entering vehicle is a CAV, "
           "in [0, 1] (default: 0)"),
    Option("routed_share", float, None, "share of entering vehicles routed to the off-ramp, "
           "in [0, 1] (default: 0.2 for mandatory, 0 otherwise)"),
    Option("model", str, "neo", "CAV lane-change model: human, altruistic-mobil, neo "
           "(default: neo)"),
    Option("lambda_s", float, None, "CAV selfishness weight [-] (default: the model's, 1)"),
    Option("lambda_p", float, None, "CAV politeness weight [-] (default: the model's: "
           "0 human/neo, 1 altruistic-mobil)"),
    Option("lambda_d", float, None, "CAV downstream weight [-] (default: the model's: "
           "100 neo, 0 otherwise)"),
    Option("lambda_m", float, None, "CAV mandatory weight [-] (default: the model's: "
           "100 human/neo, 0 altruistic-mobil)"),
    Option("sigma_x", float, 0.0, "std of the broadcast noise on x_h and x_t [m] (default: 0)"),
    Option("sigma_v", float, 0.0, "std of the broadcast noise on v_avg [m/s] (default: 0)"),
    Option("dt", float, 0.25, "time step [s] (default: 0.25)"),
    Option("horizon", float, 1200.0, "simulated time [s] (default: 1200; a slow incident "
           "leaving the road ends the run earlier)"),
    Option("seeds", int, 10, "number of runs, seeds seed..seed+N-1 (default: 10)"),
    Option("seed", int, 0, "first seed (default: 0)"),
    Option("trajectories", str, None, "write the first seed's trajectories to FILE "
           "(.csv or .parquet; FCD columns time,id,lane,pos,speed,accel,class,route) and its "
           "lane changes to FILE_lanechanges.csv"),
    Option("record_every", float, 1.0, "trajectory sampling period [s] (default: 1)"),
    Option("plot", str, None, "draw the first seed's time-space diagram to FILE "
           "(.png, .svg or .pdf)"),
    Option("json", bool, False, "print the results as JSON instead of a table"),
    Option("backend", str, "engine", "simulator: engine (the compiled engine) or sumo (Eclipse "
           "SUMO through libsumo with the same controller; pip install 'neolane[sumo]'; "
           "noise-free, one run at a time) (default: engine)"),
    Option("sumo_insertion", str, "engine", "with --backend sumo, who inserts vehicles: engine "
           "(the engine's per-lane queues and insertion speeds) or sumo (SUMO's own, "
           "departSpeed max) (default: engine)"),
)
BACKENDS = ("engine", "sumo")
OPTION_NAMES = {o.name: o for o in OPTIONS}
SECTIONS = tuple(f.name for f in dataclasses.fields(RunSpec))


def _typed(name: str, value, typ: type):
    if typ is bool:
        if not isinstance(value, bool):
            raise ParamError(f"{name}: must be true or false, got {value!r}")
        return value
    if typ is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if typ is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if typ is str and isinstance(value, str):
        return value
    raise ParamError(f"{name}: must be of type {typ.__name__}, got {value!r}")


def defaults() -> dict:
    """Every option at its default, plus ``scenario`` and the (empty) overrides."""
    d = {o.name: o.default for o in OPTIONS}
    d["scenario"] = None
    d["overrides"] = {}
    return d


def merge(settings: dict, updates: dict) -> dict:
    """Settings with ``updates`` (a config-file or CLI dict) applied and type-checked."""
    out = dict(settings)
    out["overrides"] = {k: dict(v) for k, v in settings["overrides"].items()}
    for key, value in updates.items():
        if key == "scenario":
            out["scenario"] = _typed("scenario", value, str)
        elif key == "incident" and isinstance(value, dict):
            out["overrides"].setdefault("incident", {}).update(value)
        elif key in SECTIONS and key != "incident":
            if not isinstance(value, dict):
                raise ParamError(f"{key}: must be a table of {key} parameters, got {value!r}")
            out["overrides"].setdefault(key, {}).update(value)
        elif key in OPTION_NAMES:
            opt = OPTION_NAMES[key]
            out[key] = None if value is None else _typed(key, value, opt.type)
        else:
            allowed = ", ".join(["scenario", *OPTION_NAMES, *SECTIONS])
            raise ParamError(f"{key}: unknown field (allowed: {allowed})")
    return out


def load_toml(path: str) -> dict:
    """The raw dict of a TOML config file (ParamError when unreadable)."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ParamError(f"config: file not found: {path}") from None
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"config: {path} is not valid TOML: {e}") from None


def parse_assignment(text: str) -> tuple[str, str, object]:
    """``section.field=value`` -> (section, field, value); the value is read as TOML."""
    key, sep, raw = text.partition("=")
    section, dot, fname = key.strip().partition(".")
    if not sep or not dot or not fname:
        raise ParamError(f"set: expected section.field=value, got {text!r}")
    if section not in SECTIONS:
        raise ParamError(f"set: SECTION must be one of {', '.join(SECTIONS)}, got {section!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, fname, value


def apply_overrides(spec: RunSpec, overrides: dict) -> RunSpec:
    """Replace ``{section: {field: value}}`` in a spec, checking names and types."""
    changes = {}
    for section, fields in overrides.items():
        if section not in SECTIONS:
            raise ParamError(f"{section}: unknown section (allowed: {', '.join(SECTIONS)})")
        current = getattr(spec, section)
        known = {f.name: f for f in dataclasses.fields(current)}
        typed = {}
        for fname, value in fields.items():
            if fname not in known:
                raise ParamError(f"{section}.{fname}: unknown field "
                                 f"(allowed: {', '.join(known)})")
            old = getattr(current, fname)
            if value is None or (fname == "ramp_pos" and value in ("none", "")):
                typed[fname] = None
            else:
                typ = type(old) if old is not None else float
                typed[fname] = _typed(f"{section}.{fname}", value, typ)
        changes[section] = dataclasses.replace(current, **typed)
    return dataclasses.replace(spec, **changes)


def resolve(settings: dict) -> RunSpec:
    """The RunSpec described by a settings dict."""
    name = settings["scenario"]
    if name is None:
        raise ParamError(f"scenario: required, one of {', '.join(scenarios.SCENARIOS)}")
    spec = scenarios.build(name, settings["incident"], settings["inflow"])
    share = settings["routed_share"]
    demand = Demand(inflow=settings["inflow"], penetration=settings["penetration"],
                    routed_share=spec.demand.routed_share if share is None else share)
    cav = cav_weights(settings["model"], lambda_s=settings["lambda_s"],
                      lambda_p=settings["lambda_p"], lambda_d=settings["lambda_d"],
                      lambda_m=settings["lambda_m"])
    spec = spec.replace(
        demand=demand, cav=cav,
        detection=dataclasses.replace(spec.detection, sigma_x=settings["sigma_x"],
                                      sigma_v=settings["sigma_v"]),
        sim=dataclasses.replace(spec.sim, dt=settings["dt"], horizon=settings["horizon"]))
    if settings["seeds"] < 1:
        raise ParamError(f"seeds: must be an integer >= 1, got {settings['seeds']}")
    if settings["seed"] < 0:
        raise ParamError(f"seed: must be an integer >= 0, got {settings['seed']}")
    if settings["backend"] not in BACKENDS:
        raise ParamError(f"backend: must be one of {', '.join(BACKENDS)}, "
                         f"got {settings['backend']!r}")
    if settings["sumo_insertion"] not in ("engine", "sumo"):
        raise ParamError(f"sumo_insertion: must be engine or sumo, "
                         f"got {settings['sumo_insertion']!r}")
    if not (math.isfinite(settings["record_every"]) and settings["record_every"] > 0):
        raise ParamError(f"record_every: must be a finite number > 0 [s], "
                         f"got {settings['record_every']}")
    return apply_overrides(spec, settings["overrides"])


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def dump_toml(settings: dict, spec: RunSpec) -> str:
    """The fully resolved configuration as TOML, loadable with ``--config``."""
    lines = ["# neolane resolved configuration", f'scenario = "{settings["scenario"]}"']
    for opt in OPTIONS:
        if opt.name in ("incident", "trajectories", "plot", "json", "backend",
                        "sumo_insertion"):
            continue
        value = settings[opt.name]
        if value is not None:
            lines.append(f"{opt.name} = {_toml_value(value)}")
    for section, params in spec.to_dict().items():
        lines.append(f"\n[{section}]")
        for key, value in params.items():
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
