"""The package's architecture, read from the source with `ast`: no import cycles, no upward
imports, no private name imported across subpackages, rerun and OMPL each in one module.

Layers, lowest first: the top-level modules (config, errors, methods), mi, mapping, sim, plan,
explore, app, bench. Imports inside functions count like top-level ones (a lazy import is still
a dependency), `if TYPE_CHECKING:` blocks included.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "carexplore"
LAYERS = ("", "mi", "mapping", "sim", "plan", "explore", "app", "bench")
# Top-level aliases kept for imports the README documents; they sit in the layer they re-export.
ALIASES = {"carexplore.recording": "app"}
ONLY_IMPORTER = {"rerun": "carexplore.app.recording", "ompl": "carexplore.plan.rrt"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


MODULES = _modules()


def _resolve(module: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str) -> list[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) of every import statement."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    out: list[tuple[str, str | None, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((a.name, None, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            src = _resolve(module, path.name == "__init__.py", node)
            for a in node.names:
                sub = f"{src}.{a.name}"
                if sub in MODULES:  # `from carexplore.plan import rrt` imports a module
                    out.append((sub, None, node.lineno))
                else:
                    out.append((src, a.name, node.lineno))
    return out


def _subpackage(module: str) -> str:
    if module in ALIASES:
        return ALIASES[module]
    parts = module.split(".")
    if len(parts) >= 2 and (PKG / parts[1]).is_dir():
        return parts[1]
    return ""  # a top-level module (config, errors, methods) or the package itself


def _internal_edges() -> list[tuple[str, str, str | None, int]]:
    edges = []
    for m in MODULES:
        for target, name, line in _imports(m):
            if target == "carexplore" or target.startswith("carexplore."):
                edges.append((m, target, name, line))
    return edges


EDGES = _internal_edges()


def test_every_module_is_in_a_layer() -> None:
    for m in MODULES:
        assert _subpackage(m) in LAYERS, f"{m} is in no layer of {LAYERS}"


def test_no_upward_imports() -> None:
    bad = []
    for src, dst, _name, line in EDGES:
        if dst == "carexplore":
            continue
        if LAYERS.index(_subpackage(dst)) > LAYERS.index(_subpackage(src)):
            bad.append(f"{MODULES[src].relative_to(PKG.parent)}:{line} imports {dst}")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_private_names_across_subpackages() -> None:
    bad = []
    for src, dst, name, line in EDGES:
        if _subpackage(src) == _subpackage(dst):
            continue
        private_module = any(p.startswith("_") and p != "__init__" for p in dst.split("."))
        if private_module or (name is not None and name.startswith("_")):
            what = f"{dst}.{name}" if name else dst
            bad.append(f"{MODULES[src].relative_to(PKG.parent)}:{line} imports {what}")
    assert not bad, "private names imported across subpackages:\n" + "\n".join(bad)


def test_no_import_cycles() -> None:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for src, dst, _name, _line in EDGES:
        if dst in MODULES and dst != src:
            graph[src].add(dst)
    # A package's __init__ importing its own submodules is not a cycle with them: Python runs
    # the __init__ first; submodules importing the package's public names would be one.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d) :] + [d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("library", sorted(ONLY_IMPORTER))
def test_one_module_imports_each_engine(library: str) -> None:
    importers = sorted(
        {
            m
            for m in MODULES
            for target, _n, _l in _imports(m)
            if target == library or target.startswith(library + ".")
        }
    )
    assert importers == [ONLY_IMPORTER[library]], f"{library} is imported by {importers}"


def test_the_checker_sees_what_it_checks() -> None:
    """The graph is not vacuous: known edges are found, lazy imports included."""
    pairs = {(s, d) for s, d, _n, _l in EDGES}
    assert ("carexplore.app.runner", "carexplore.explore.loop") in pairs
    assert ("carexplore.plan.pathscore", "carexplore.mi") in pairs
    assert len(MODULES) > 25
