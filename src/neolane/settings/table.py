"""Every setting as a Markdown table (docs/settings.md), derived from the schema.

    python -m neolane.settings.table > docs/settings.md
"""

from __future__ import annotations

from neolane.settings import RUN_SETTINGS, SPEC_SETTINGS, Setting
from neolane.settings.schema import REQUIRED, section_settings


def _default(s: Setting) -> str:
    if s.default is REQUIRED:
        return "required"
    if s.entry is not None:
        return "[]"
    if s.default is None:
        return "none"
    if isinstance(s.default, bool):
        return str(s.default).lower()
    return f"{s.default:g}" if isinstance(s.default, float) else str(s.default)


def markdown() -> str:
    """The settings reference page."""
    lines = ["# Settings", "",
             "Generated from the schema (`python -m neolane.settings.table > docs/settings.md`; "
             "a test fails when this page is stale). Every parameter can be set in a config "
             "file as `[section] name = value`, on the command line as `--set section.name=value`, "
             "in a sweep's `[base]`/`[grid]` (as a table or a dotted key), and is a column of "
             "the result store (`column`). Options with an alias are also top-level keys and "
             "`--alias` flags. `compiled`: read by the compiled simulators (a field of the run "
             "record, or a column of the per-class matrix for `human` and `cav`). Scenarios and "
             "`--model` presets may set other values than the defaults below. A list setting "
             "(`road.onramps`, `road.offramps`, `road.closures`, `incident.extra`) is a TOML "
             "array of tables (`[[road.onramps]]` with the fields of the rows "
             "`road.onramps[i].*` below) in a config file or a sweep, and with `--set` an "
             "array of inline tables (`--set 'incident.extra=[{kind = \"stopped\", lane = 1, "
             "pos = 900.0}]'`) or its JSON text; its store column holds it as compact JSON "
             "text.", ""]
    header = "| setting | alias / column | unit | allowed | default | compiled | meaning |"
    lines += ["## Run options", "", header, "|---|---|---|---|---|---|---|"]
    for s in RUN_SETTINGS:
        lines.append(_row(s, s.name))
    lines += ["", "## Parameters", "", header, "|---|---|---|---|---|---|---|"]
    for s in SPEC_SETTINGS:
        lines.append(_row(s, s.key))
        if s.entry is not None:
            lines += [_row(f, f.key) for f in section_settings(s.entry, f"{s.key}[i]")]
    return "\n".join(lines) + "\n"


def _row(s: Setting, name: str) -> str:
    column = s.alias if s.section == "run" else f"{s.alias or ''} / `{s.column}`".strip(" /")
    if s.section != "run" and not s.alias:
        column = f"`{s.column}`" if "[" not in s.section else ""
    return (f"| `{name}` | {column} | {s.unit or '-'} | {s.allowed()} | {_default(s)} | "
            f"{'yes' if s.compiled else ''} | {s.help} |")


if __name__ == "__main__":
    print(markdown(), end="")
