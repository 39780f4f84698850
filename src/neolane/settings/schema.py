"""The settings schema: every setting is declared once, as a field of a frozen section
dataclass with :func:`setting`, and everything else is derived from that declaration.

A declaration holds the default, the unit, the allowed range (or choices), the help text,
whether the compiled simulators read it (``compiled``), and whether ``None`` is allowed.
From it come the validation of the dataclasses, the CLI options and their help, the TOML
keys and ``--set`` targets, the sweep settings, the store's columns, the resolved config
written next to outputs and the compiled record (``controller.record``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass

from neolane.errors import NeolaneError

INF = math.inf
REQUIRED = dataclasses.MISSING
"""The default of a field every entry of a list setting must give (no default)."""


class ParamError(NeolaneError, ValueError):
    """An invalid setting; the message names the field and what is allowed."""


@dataclass(frozen=True)
class Setting:
    """One setting. section: the RunSpec section ('run' for run options); name: the field;
    type: float, int, bool or str; unit: SI unit ('' when dimensionless); lo/hi and
    lo_open/hi_open: the allowed interval of a number; choices: the allowed strings;
    optional: None allowed (written ``"none"``); compiled: read by the compiled simulators;
    alias: also a top-level option (``--inflow``, ``inflow = ...``) under this name;
    entry: for a list setting (type tuple; a TOML array of tables), the Section class of
    its entries, whose fields are settings themselves."""

    section: str
    name: str
    type: type
    default: object
    unit: str
    help: str
    lo: float = -INF
    hi: float = INF
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    optional: bool = False
    compiled: bool = False
    alias: str | None = None
    entry: type | None = None

    @property
    def key(self) -> str:
        """``section.name``: the ``--set`` target and TOML table entry."""
        return f"{self.section}.{self.name}"

    @property
    def label(self) -> str:
        """The name users see: the alias, or ``section.name``."""
        return self.alias or self.key

    @property
    def column(self) -> str:
        """The store column: the alias, or ``section_name``."""
        return self.alias or f"{self.section}_{self.name}"

    def allowed(self) -> str:
        """What is allowed, in words (for messages and help)."""
        if self.entry is not None:
            text = f"a list of tables of {', '.join(entry_fields(self.entry))}"
        elif self.type is bool:
            text = "true or false"
        elif self.choices:
            text = "one of " + ", ".join(self.choices)
        elif self.type is str:
            text = "a text"
        else:
            what = "an integer" if self.type is int else "a number"
            if self.lo == -INF and self.hi == INF:
                text = what
            else:
                left = "(" if self.lo_open else "["
                right = ")" if self.hi_open else "]"
                text = f"{what} in {left}{_bound(self.lo)}, {_bound(self.hi)}{right}"
        return text + (", or none" if self.optional and "none" not in self.choices else "")

    def check(self, value, label: str | None = None):
        """The value converted to the setting's type; ParamError when not allowed."""
        name = label or self.label
        if self.entry is not None:
            return self._entries(value, name)
        if value is None or (self.optional and value == "none" and "none" not in self.choices):
            if self.optional:
                return None
            raise ParamError(f"{name}: must be {self.allowed()}, got none")
        if self.type is bool:
            if isinstance(value, bool):
                return value
        elif self.type is str:
            if isinstance(value, str) and (not self.choices or value in self.choices):
                return value
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            v = _number(value, self.type)
            if v is not None:
                low = v <= self.lo if self.lo_open else v < self.lo
                high = v >= self.hi if self.hi_open else v > self.hi
                if not (low or high):
                    return v
        raise ParamError(f"{name}: must be {self.allowed()}, got {_shown(value)}")

    def _entries(self, value, name: str) -> tuple:
        """A list setting's value: a tuple of entries, from entries, tables (dicts) or the
        JSON text of :meth:`stored` ('' is no entry)."""
        given = value
        if isinstance(value, str):
            try:
                value = json.loads(value) if value.strip() else []
            except ValueError:
                value = given
        if not isinstance(value, (list, tuple)):
            raise ParamError(f"{name}: must be {self.allowed()}, got {_shown(given)}")
        return tuple(entry_of(self.entry, v, f"{name}[{i}]") for i, v in enumerate(value))

    def stored(self, value):
        """The value as the store holds it: a list setting as compact JSON text (sorted
        keys; "[]" when empty), any other as it is."""
        if self.entry is None:
            return value
        return json.dumps([dataclasses.asdict(e) for e in value], sort_keys=True,
                          separators=(",", ":"))


def _shown(value) -> str:
    """A rejected value as messages show it (long ones shortened)."""
    text = repr(value)
    return f"{text[:12]}...({len(text)} characters)" if len(text) > 40 else text


def entry_fields(cls: type) -> list[str]:
    """The field names of a list setting's entry class."""
    return [f.name for f in dataclasses.fields(cls)]


def entry_of(cls: type, value, label: str):
    """One entry of a list setting (``label``: its name in messages, e.g.
    'road.onramps[1]'): an instance of ``cls`` as it is, or a table (dict) of exactly its
    fields, each checked by its declaration."""
    if isinstance(value, cls):
        return value
    names = entry_fields(cls)
    if not isinstance(value, dict):
        raise ParamError(f"{label}: must be a table of {', '.join(names)}, got {_shown(value)}")
    for key in value:
        if key not in names:
            raise ParamError(f"{label}.{key}: unknown field (allowed: {', '.join(names)})")
    fields = {}
    for s in section_settings(cls, label):
        if s.name not in value:
            if s.default is REQUIRED:
                raise ParamError(f"{label}.{s.name}: required ({s.allowed()})")
            continue
        fields[s.name] = s.check(value[s.name], s.key)
    try:
        return cls(**fields)
    except ParamError as e:  # a check across its fields: named by the entry's index
        text, prefix = str(e), f"{cls.LABEL}."
        raise ParamError(label + text[len(prefix) - 1:] if text.startswith(prefix) else text
                         ) from None


def _number(value, typ: type):
    """value as an int (exactly, when it is a whole number) or a float; None when it
    cannot be one (NaN, a fraction for an int, an int too large for a float)."""
    if typ is int:
        if isinstance(value, int):
            return value
        return int(value) if math.isfinite(value) and value.is_integer() else None
    try:
        v = float(value)
    except OverflowError:
        return None
    return None if math.isnan(v) else v


def _bound(x) -> str:
    """A range bound as text: integers exactly, floats compactly."""
    return str(x) if isinstance(x, int) else f"{x:g}"


def _token(text: str):
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        return float(text)


def _parse_range(text: str) -> tuple:
    """'(0, 100]' -> (0, 100, lo_open=True, hi_open=False); integers stay integers (exact
    bounds), 'inf' allowed."""
    text = text.strip()
    lo, hi = text[1:-1].split(",")
    return _token(lo), _token(hi), text[0] == "(", text[-1] == ")"


def setting(default, unit: str, help: str, *, range: str | None = None,  # noqa: A002
            choices: tuple = (), type: type | None = None,  # noqa: A002
            compiled: bool = False, entry: type | None = None) -> dataclasses.Field:
    """A section field declared with its schema entry.

    range: the allowed interval as text, e.g. '(0, 100]'; choices: allowed strings;
    type: needed only when the default is None (the setting is then optional) or
    REQUIRED (a field of a list setting's entries without a default);
    compiled: the compiled simulators read it (it gets a field in the run record);
    entry: a list setting (default ``()``) of entries of this Section class.
    """
    lo, hi, lo_open, hi_open = _parse_range(range) if range else (-INF, INF, False, False)
    typ = tuple if entry is not None else type or builtin_type(default)
    meta = dict(type=typ, default=default, unit=unit, help=help, lo=lo, hi=hi,
                lo_open=lo_open, hi_open=hi_open, choices=tuple(choices),
                optional=default is None, compiled=compiled, entry=entry)
    return dataclasses.field(default=default, metadata={"setting": meta})


def builtin_type(value) -> type:
    """bool, int, float or str of a default value."""
    for t in (bool, int, float, str):
        if isinstance(value, t):
            return t
    raise TypeError(f"a setting's default must be bool, int, float or str, got {value!r}")


class Section:
    """Base of the frozen section dataclasses: validates every field against its
    declaration at construction; ``constraints`` adds the checks across fields.

    A follower (a field of FOLLOWERS) left at None takes a value computed from the field
    it follows (``follow``; by the RunSpec when that field is in another section), so
    setting the other field alone never breaks a check between the two. The resolved
    value is the field's value (run keys, the store, the compiled record see it); the
    section remembers the field as unset, and :meth:`replace` keeps it following."""

    LABEL = ""
    """Prefix of the field names in messages (e.g. 'idm')."""
    FOLLOWERS: tuple = ()
    """Fields whose None means "follow another field" (resolved at construction)."""

    def __post_init__(self) -> None:
        for s in section_settings(type(self), self.LABEL):
            object.__setattr__(self, s.name, s.check(getattr(self, s.name), s.key))
        unset = frozenset(n for n in self.FOLLOWERS if getattr(self, n) is None)
        object.__setattr__(self, "_unset", unset)
        for name, value in self.follow().items():
            if name in unset:
                object.__setattr__(self, name, value)
        self.constraints()

    def follow(self) -> dict:
        """The values of the followers that follow fields of this section (name -> value)."""
        return {}

    def constraints(self) -> None:
        """Checks that involve several fields (ParamError when violated)."""

    def is_unset(self, name: str) -> bool:
        """The follower ``name`` was left to follow (its value is resolved, not given)."""
        return name in self._unset

    def replace(self, **changes) -> "Section":
        """A copy with fields changed; followers left unset keep following."""
        return dataclasses.replace(self, **{**dict.fromkeys(self._unset), **changes})

    def resolved(self, **values) -> "Section":
        """A copy with unset followers set to values resolved outside the section (by the
        RunSpec); they stay unset."""
        new = dataclasses.replace(self, **values)
        object.__setattr__(new, "_unset", self._unset)
        return new


def section_settings(cls: type, section: str, aliases: tuple = ()) -> list[Setting]:
    """The Setting of every declared field of a section class."""
    return [Setting(section=section, name=f.name, alias=f.name if f.name in aliases else None,
                    **f.metadata["setting"])
            for f in dataclasses.fields(cls) if "setting" in f.metadata]


def section(cls: type, *, aliases: tuple = (), per_class: bool = False) -> dataclasses.Field:
    """A RunSpec field holding a section: aliases: its fields that are also top-level
    options; per_class: a driver-class section (its compiled fields form a row of the
    per-class matrix instead of fields of the run record)."""
    return dataclasses.field(default_factory=cls,
                             metadata={"section": dict(aliases=aliases, per_class=per_class)})


def is_multiple(value: float, step: float) -> bool:
    """value is a positive whole multiple of step (to 1e-9 relative)."""
    n = round(value / step)
    return n >= 1 and abs(n * step - value) <= 1e-9 * max(1.0, value)
