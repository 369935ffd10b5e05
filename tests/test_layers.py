"""The layout: layers as folders, imports down the layers only, no circles,
modules a reader can hold in mind (docs/design.md, "Layers").

Every module of ``pfep_graph`` and ``factors`` is parsed with :mod:`ast` (nothing
is imported); every ``import`` statement counts, function-level ones included.
An import of ``a.b.c`` is an edge to ``a.b.c`` and to the packages ``a.b`` and
``a`` whose ``__init__`` it runs (except the importer's own packages).
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("pfep_graph", "factors")

# layer -> (module prefixes, layers it may import). The order is the layer order of
# docs/design.md; test_design_table_is_this_table holds the document to it.
LAYERS = {
    "base": (("pfep_graph", "pfep_graph.errors", "pfep_graph._version"), ()),
    "physics": (("pfep_graph.physics",), ("base",)),
    "data": (("pfep_graph.data",), ("base", "physics")),
    "model": (("pfep_graph.model",), ("base", "physics", "data")),
    "factors": (("factors",), ("base", "physics")),
    "estimation": (("pfep_graph.estimation",), ("base", "physics", "data", "model", "factors")),
    "output": (("pfep_graph.output",),
               ("base", "physics", "data", "model", "factors", "estimation")),
    "analysis": (("pfep_graph.analysis",),
                 ("base", "physics", "data", "model", "factors", "estimation", "output")),
    "cli": (("pfep_graph.cli", "pfep_graph.__main__"),
            ("base", "physics", "data", "model", "factors", "estimation", "output", "analysis")),
}
# Thin re-exports at the module paths of release 0.1 (the public entry points
# pfep_graph.linearize.build, pfep_graph.graph.solve_covariance, ...): they may
# import anything, and nothing in the package may import them.
COMPAT = ("pfep_graph.linearize", "pfep_graph.graph", "pfep_graph.sequential",
          "pfep_graph.nominal", "pfep_graph.cases")

MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict:
    """Module name -> path, for every module of the two packages."""
    out = {}
    for pkg in PACKAGES:
        for p in sorted((REPO / pkg).rglob("*.py")):
            out[_module_name(p)] = p
    return out


def _compiled_modules() -> dict:
    """The C extension modules (setup.py): module name -> source. They import no
    package module, so they are leaves of the import graph."""
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.c"))}


def _imported(mod: str, is_pkg: bool, node, modules) -> list[str]:
    """Absolute names an import statement loads: ``import a.b`` -> a.b;
    ``from p import x`` -> p.x when that is a module, else p (x is an attribute)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level:
        base = mod.split(".") if is_pkg else mod.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        src = ".".join(base + ([node.module] if node.module else []))
    else:
        src = node.module or ""
    return [f"{src}.{a.name}" if f"{src}.{a.name}" in modules else src for a in node.names]


def import_graph(modules: dict | None = None, sources: dict | None = None) -> dict:
    """Module -> set of package modules it imports (see the module docstring).

    ``sources`` (module -> source text) overrides files, for the planted-cycle test.
    """
    modules = modules or _modules()
    leaves = {m: p for m, p in _compiled_modules().items() if m not in modules}
    modules = {**modules, **leaves}
    graph = {m: set() for m in leaves}
    for mod, path in modules.items():
        if mod in leaves:
            continue
        text = (sources or {}).get(mod) or path.read_text(encoding="utf-8")
        tree = ast.parse(text, filename=str(path))
        own = {".".join(mod.split(".")[:i]) for i in range(1, mod.count(".") + 1)}
        if path.name == "__init__.py":
            own.add(mod)
        deps = set()
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            if isinstance(node, ast.ImportFrom) and node.module == "__future__":
                continue
            for name in _imported(mod, path.name == "__init__.py", node, modules):
                parts = name.split(".")
                target = next((".".join(parts[:i]) for i in range(len(parts), 0, -1)
                               if ".".join(parts[:i]) in modules), None)
                if target is None:
                    continue
                t = target.split(".")
                for i in range(1, len(t) + 1):
                    dep = ".".join(t[:i])
                    if dep != mod and dep in modules and (dep not in own or i == len(t)):
                        deps.add(dep)
        deps.discard(mod)
        graph[mod] = deps
    return graph


def find_cycle(graph: dict) -> list[str] | None:
    """One import circle as a list of modules (first = last), or None."""
    state = {}
    stack = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def layer_of(mod: str) -> str | None:
    if mod in COMPAT:
        return "compat"
    best, best_len = None, -1
    for layer, (prefixes, _) in LAYERS.items():
        for p in prefixes:
            exact = p in ("pfep_graph",)
            if (mod == p or (not exact and mod.startswith(p + "."))) and len(p) > best_len:
                best, best_len = layer, len(p)
    return best


def test_every_module_has_a_layer():
    missing = [m for m in _modules() if layer_of(m) is None]
    assert not missing, (f"modules outside every layer: {missing}; put them in a layer folder or "
                         "declare them in LAYERS and docs/design.md")


def test_no_import_circles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_imports_point_down_the_layers():
    bad = []
    for mod, deps in sorted(import_graph().items()):
        lay = layer_of(mod)
        for d in sorted(deps):
            dl = layer_of(d)
            if dl == "compat" and lay != "compat":
                bad.append(f"{mod} ({lay}) imports the compatibility module {d}; import the new path")
            elif lay not in ("compat",) and dl != lay and dl not in LAYERS[lay][1]:
                bad.append(f"{mod} ({lay}) imports {d} ({dl}), which {lay} may not import")
    assert not bad, "\n".join(bad)


def test_planted_cycle_is_found():
    """The cycle test can fail: plant physics.gravity -> analysis.budget (a
    circle through the budget's own imports of physics) and an upward import."""
    modules = _modules()
    path = modules["pfep_graph.physics.gravity"]
    planted = path.read_text() + "\n\ndef _planted():\n    from ..analysis import budget  # noqa\n"
    graph = import_graph(modules, {"pfep_graph.physics.gravity": planted})
    cycle = find_cycle(graph)
    assert cycle is not None and "pfep_graph.physics.gravity" in cycle
    assert "pfep_graph.analysis.budget" in graph["pfep_graph.physics.gravity"]
    assert layer_of("pfep_graph.analysis.budget") not in LAYERS["physics"][1]


def test_design_table_is_this_table():
    """docs/design.md's layer table says what this test enforces."""
    text = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    start = text.index("<!-- layer-table")
    rows = []
    for line in text[start:].splitlines()[1:]:
        if not line.startswith("|"):
            if rows:
                break
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0] in ("layer",) or set(cells[0]) <= {"-", ":"}:
            continue
        rows.append(cells)
    table = {r[0]: r for r in rows}
    assert list(table) == list(LAYERS) + ["compat"]
    for layer, (_, may) in LAYERS.items():
        said = [s.strip() for s in table[layer][3].split(",")]
        expected = list(may) if may else ["nothing of the package"]
        assert said == expected, (layer, said, expected)


def test_every_package_says_what_lives_there():
    """Each subpackage's docstring names what it holds and what it may import."""
    for mod, path in _modules().items():
        if path.name != "__init__.py" or mod in PACKAGES:
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        assert re.search(r"may import", doc, re.IGNORECASE), f"{path}: docstring lacks 'may import'"


def test_modules_and_functions_are_short():
    """No module over ~600 lines, no function over ~80 (docs/design.md, "Layers")."""
    long = []
    for mod, path in _modules().items():
        text = path.read_text()
        n = text.count("\n")
        if n > MAX_MODULE_LINES:
            long.append(f"{path.relative_to(REPO)}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name}: {length} lines")
    assert not long, "\n".join(long)
