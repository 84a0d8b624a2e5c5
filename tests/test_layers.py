"""Layering of ``components/``: no import cycle, no late import, nothing from the master.

The import graph is read from the source with ``ast`` (every ``import`` statement,
wherever it stands), so a cycle cannot hide behind an import inside a function, and the
test needs no import of the modules it checks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = "components"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE


def _modules() -> dict[str, Path]:
    return {f"{PACKAGE}.{p.stem}": p for p in sorted(ROOT.glob("*.py"))
            if p.stem != "__init__"}


def _imports(tree: ast.AST, package: str = PACKAGE) -> list[tuple[str, ast.stmt]]:
    """Absolute names of everything imported by a module of ``package``, with the node.

    ``from components import checks`` counts as importing ``components.checks``; relative
    imports (``from . import x``, ``from .x import y``) are resolved against the package.
    """
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = f"{package}.{base}" if base else package
            out.append((base, node))
            out += [(f"{base}.{alias.name}", node) for alias in node.names]
    return out


def import_graph() -> dict[str, set[str]]:
    """``module -> modules of components/ it imports`` (all of them, at any depth)."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        graph[name] = {target for target, _ in _imports(tree) if target in modules} - {name}
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary cycle reachable by depth-first search, each once (as a path)."""
    cycles, seen = [], set()
    state: dict[str, int] = {}          # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt]
                key = frozenset(cycle)
                if key not in seen:
                    seen.add(key)
                    cycles.append(cycle)
            elif nxt not in state:
                visit(nxt, path)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return cycles


def test_cycle_finder_finds_a_cycle():
    """The checker itself: a two-step cycle, a self-contained DAG and a longer loop."""
    assert find_cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b", "a"]]
    assert find_cycles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]


def test_the_graph_is_read():
    """Guard against a vacuous pass: known edges, late and relative imports included."""
    graph = import_graph()
    assert "components.predictors" in graph["components.nmpc"]
    assert "components.checks" in graph["components.references"]
    tree = ast.parse("def f():\n    from . import checks\n    from .kinematics import sinc\n")
    names = {n for n, _ in _imports(tree)}
    assert {"components.checks", "components.kinematics"} <= names


def test_no_import_cycle_inside_components():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles in components/: " + "; ".join(
        " -> ".join(c) for c in cycles)


#: The one engine module components may use: the C toolchain, which holds no engine state.
ENGINE_TOOLS = ("orchestrator.toolchain",)


@pytest.mark.parametrize("name", sorted(_modules()))
def test_components_do_not_import_the_orchestrator(name):
    tree = ast.parse(_modules()[name].read_text())
    bad = [target for target, _ in _imports(tree)
           if (target == "orchestrator" or target.startswith("orchestrator."))
           and not target.startswith(ENGINE_TOOLS)]
    assert not bad, f"{name} imports {sorted(set(bad))}: components must not depend on " \
                    f"the master"


@pytest.mark.parametrize("name", sorted(_modules()))
def test_components_import_each_other_at_module_level(name):
    """An import of a sibling inside a function is how a cycle hides: none is left."""
    tree = ast.parse(_modules()[name].read_text())
    top = {id(node) for node in tree.body}
    late = [f"line {node.lineno}: {target}" for target, node in _imports(tree)
            if target.startswith(PACKAGE + ".") and id(node) not in top]
    assert not late, f"{name} imports components late: {late}"


# -- the engine: orchestrator/ (with orchestrator/fmi/) imports nothing above it ---------------
ENGINE = Path(__file__).resolve().parents[1] / "orchestrator"
#: What the engine must never import: the layers built on it, and the robot's FMUs.
ABOVE_ENGINE = ("components", "wmr_experiments", "wmr_benchmarks", "benchmarks", "fmus")


def _engine_modules() -> dict[str, Path]:
    out = {}
    for p in sorted(ENGINE.rglob("*.py")):
        parts = p.relative_to(ENGINE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _engine_imports(name: str, path: Path) -> list[str]:
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.append(base)
            out += [f"{base}.{alias.name}" for alias in node.names]
    return out


def test_the_engine_graph_is_read():
    mods = _engine_modules()
    assert {"orchestrator.master", "orchestrator.fmi.fmi2", "orchestrator.fmi"} <= set(mods)
    imported = _engine_imports("orchestrator.fmi.host", mods["orchestrator.fmi.host"])
    assert "orchestrator.child" in imported and "orchestrator.fmi.backend" in imported


@pytest.mark.parametrize("name", sorted(_engine_modules()))
def test_the_engine_imports_nothing_above_it(name):
    bad = sorted({t for t in _engine_imports(name, _engine_modules()[name])
                  if t.split(".")[0] in ABOVE_ENGINE})
    assert not bad, f"{name} imports {bad}: the engine must not depend on the components, " \
                    "the experiments or the benchmarks built on it"


def _engine_graph() -> dict[str, set[str]]:
    """``module -> engine modules it imports``, wherever the import stands (a late import
    inside a function counts: it is how a cycle hides)."""
    mods = _engine_modules()
    graph = {}
    for name, path in mods.items():
        targets = set(_engine_imports(name, path))
        graph[name] = {t for t in targets if t in mods and t != name}
    return graph


def test_the_engine_graph_counts_late_imports():
    """Guard against a vacuous pass: a known import inside a function is an edge."""
    graph = _engine_graph()
    assert "orchestrator.python_host" in graph["orchestrator.system"]  # late, in a method
    assert "orchestrator.model_exchange" in graph["orchestrator.system"]


def test_no_import_cycle_in_the_engine():
    """No cycle, late imports included. An edge from a module to a package it lies in is
    left out: Python has begun that package's ``__init__`` before any of its modules, so
    ``from . import x`` inside the package is no cycle at import time."""
    graph = {k: {t for t in v if not k.startswith(t + ".")}
             for k, v in _engine_graph().items()}
    cycles = find_cycles(graph)
    assert not cycles, "import cycles in the engine: " + "; ".join(" -> ".join(c)
                                                                   for c in cycles)
