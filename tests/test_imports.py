"""The package's import graph: no cycle and no upward import, counting every import
statement (module level and inside functions, relative imports resolved).

A module's layer is that of the longest entry of LAYERS naming it or a package above it
(``settings.resolve`` has its own entry, every other ``settings.*`` module is ``settings``).
A module may import its own entry's modules and those of lower layers, never a higher
layer nor another entry of its own layer (the simulators engine, backends and reference
import none of one another). Each edge is one import statement: ``from a import b`` is an
edge to the module ``a.b`` where that is a module, else to ``a`` (its ``__init__``);
importing ``a.b`` is not counted as importing ``a``. The same layers are in
docs/architecture.md.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "neolane"

LAYERS = (
    ("__init__", "errors", "codes", "rng", "stats", "spacetime"),  # import nothing of neolane
    ("layout",),
    ("settings",),
    ("scenarios",),
    ("settings.resolve",),
    ("controller", "arrivals", "detectors", "sumo_names"),
    ("accounting", "recording"),  # what every simulator counts and records
    ("engine", "backends", "reference"),  # the simulators
    ("metrics", "io"),
    ("plots",),
    ("viewer",),
    ("outputs", "summary"),
    ("runs",),
    ("paper", "tuning", "gym"),
    ("runs.command", "paper.command", "tuning.command", "viewer.command", "viewer.screenshot"),
    ("cli",),
    ("__main__",),
)
"""The layers, lowest first; ``__init__`` is the package root (``neolane.__version__``)."""


def modules() -> dict[str, tuple[Path, bool]]:
    """Dotted name relative to neolane ('__init__' for the root) -> (file, is a package)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
        package = parts[-1] == "__init__"
        if package:
            parts = parts[:-1]
        out[".".join(parts) or "__init__"] = (path, package)
    return out


def _absolute(name: str) -> str:
    """'neolane.a.b' -> 'a.b'; 'neolane' -> '__init__'; '' for names outside neolane."""
    if name == "neolane":
        return "__init__"
    return name[len("neolane."):] if name.startswith("neolane.") else ""


def edges() -> dict[str, dict[str, int]]:
    """module -> {imported module: line of the first import statement}."""
    mods = modules()

    def known(name: str) -> str:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or "__init__"

    graph = {}
    for name, (path, package) in mods.items():
        here = "" if name == "__init__" else name
        base = here if package else here.rpartition(".")[0]
        out = graph.setdefault(name, {})
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [_absolute(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = base.split(".") if base else []
                    parts = parts[:len(parts) - (node.level - 1)]
                    start = ".".join(parts + ([node.module] if node.module else []))
                else:
                    start = _absolute(node.module)
                    if not start:
                        continue
                prefix = "" if start == "__init__" else start
                for a in node.names:
                    sub = f"{prefix}.{a.name}" if prefix else a.name
                    targets.append(sub if sub in mods else start or "__init__")
            for t in targets:
                if t:
                    t = known(t)
                    if t != name:
                        out.setdefault(t, node.lineno)
    return graph


def entry(module: str) -> str | None:
    """The LAYERS entry of a module: the longest naming it or a package above it."""
    names = [e for layer in LAYERS for e in layer
             if module == e or module.startswith(e + ".")]
    return max(names, key=len) if names else None


def layer_of(e: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if e in layer)


def find_cycle(graph: dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle of the graph as its modules (the first repeated at the end), or None."""
    state = {}
    stack = []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for t in sorted(graph.get(m, {})):
            if state.get(t) == "open":
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[m] = "done"
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_every_module_has_a_layer():
    missing = [m for m in modules() if entry(m) is None]
    assert not missing, f"modules in no layer of LAYERS: {', '.join(missing)}"


def test_no_import_cycle():
    cycle = find_cycle(edges())
    assert cycle is None, "import cycle: " + " -> ".join(f"neolane.{m}" for m in cycle)


def test_no_upward_import():
    wrong = []
    for module, targets in sorted(edges().items()):
        a = entry(module)
        for target, line in sorted(targets.items()):
            b = entry(target)
            if a is None or b is None or a == b:
                continue
            if layer_of(b) > layer_of(a):
                wrong.append(f"neolane.{module}:{line} imports neolane.{target} (layer "
                             f"{layer_of(b)} above its {layer_of(a)})")
            elif layer_of(b) == layer_of(a):
                wrong.append(f"neolane.{module}:{line} imports neolane.{target} (another "
                             f"entry, {b}, of its layer {layer_of(a)})")
    assert not wrong, "upward imports:\n" + "\n".join(wrong)


def test_the_graph_sees_function_level_and_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "neolane"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "low.py").write_text("def f():\n    from neolane.sub import high\n")
    (pkg / "sub" / "__init__.py").write_text("from . import high\n")
    (pkg / "sub" / "high.py").write_text("from .. import low\nfrom ..low import f\n")
    monkeypatch.setitem(globals(), "PACKAGE", pkg)
    graph = edges()
    assert graph["low"] == {"sub.high": 2}
    assert graph["sub"] == {"sub.high": 1}
    assert graph["sub.high"] == {"low": 1}
    assert find_cycle(graph) == ["low", "sub.high", "low"]
