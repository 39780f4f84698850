"""Flat settings ``{'section.name': value}`` (run options under 'run.'): read from the
dicts of config files, command-line options and sweep points (:func:`layer`, every value
type- and range-checked as it is read) and set on a spec (:func:`apply`, the checks across
fields run once, on the final values)."""

from __future__ import annotations

import dataclasses

from neolane.settings import BY_ALIAS, BY_KEY, SECTIONS, RunSpec
from neolane.settings.schema import ParamError


def layer(updates: dict, allowed_options=None) -> dict:
    """A config-file, command-line or sweep dict as flat ``{key: checked value}``.

    Keys: option names and aliases (``inflow``), dotted keys (``lc.x_safe``) and section
    tables (``{"lc": {"x_safe": 150}}``). allowed_options: the run options accepted
    (default: all)."""
    out = {}
    for name, value in updates.items():
        if isinstance(value, dict) and name in SECTIONS:
            for field, v in value.items():
                _put(out, f"{name}.{field}", v, allowed_options)
        elif name in BY_ALIAS:
            _put(out, BY_ALIAS[name].key, value, allowed_options, label=name)
        elif "." in name:
            _put(out, name, value, allowed_options)
        else:
            options = [n for n, s in BY_ALIAS.items()
                       if s.section != "run" or allowed_options is None
                       or n in allowed_options]
            raise ParamError(f"{name}: unknown field (allowed: {', '.join(options)}, "
                             f"and the tables {', '.join(SECTIONS)})")
    return out


def _put(out: dict, key: str, value, allowed_options, label: str | None = None) -> None:
    s = BY_KEY.get(key)
    if s is not None and s.section == "run" and allowed_options is not None \
            and s.name not in allowed_options:
        raise ParamError(f"{label or key}: not an option here (allowed: "
                         f"{', '.join(allowed_options) or 'no run option'}, and the tables "
                         f"{', '.join(SECTIONS)})")
    if s is None:
        section = key.partition(".")[0]
        if section not in SECTIONS:
            raise ParamError(f"{key}: unknown field (sections: {', '.join(SECTIONS)})")
        known = [f.name for f in dataclasses.fields(SECTIONS[section])]
        raise ParamError(f"{key}: unknown field (allowed: {', '.join(known)})")
    out[key] = s.check(value, label or key)


def apply(spec: RunSpec, flat: dict) -> RunSpec:
    """A spec with the parameters of flat settings set (run options ignored); each section
    is rebuilt once and the whole spec checked once, on the final values."""
    changes = {}
    for key, value in flat.items():
        section, _, field = key.partition(".")
        if section != "run":
            changes.setdefault(section, {})[field] = value
    sections = {name: getattr(spec, name).replace(**fields)
                for name, fields in changes.items()}
    return dataclasses.replace(spec, **sections)
