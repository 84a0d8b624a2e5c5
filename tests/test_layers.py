"""Layering, read from the source's import graph with ``ast`` (every ``import``
statement, wherever it stands, so a cycle cannot hide behind an import inside a
function; nothing is imported to check it).

- ``components/`` (installed as ``wmr_components``): no import cycle, no late import of
  its own modules, nothing of the engine but its C toolchain;
- ``orchestrator/`` (installed as ``wmr_cosim``): no import cycle, nothing of the
  packages built on it or of the robot's.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _package_modules(folder: str, package: str) -> dict[str, Path]:
    """``dotted name -> file`` of every module below ``REPO / folder``, by the names the
    package is installed under."""
    root = REPO / folder
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = p.relative_to(root).with_suffix("").parts
        name = ".".join([package, *(parts[:-1] if parts[-1] == "__init__" else parts)])
        out[name] = p
    return out


def _imports(tree: ast.AST, package: str) -> list[tuple[str, ast.stmt]]:
    """Absolute names of everything a module of ``package`` (its own package, dotted)
    imports, with the statement: ``from x import y`` counts ``x`` and ``x.y``; relative
    imports are resolved against ``package``."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.append((base, node))
            out += [(f"{base}.{alias.name}", node) for alias in node.names]
    return out


def _own_package(name: str, path: Path) -> str:
    return name if path.stem == "__init__" else name.rpartition(".")[0]


def graph_of(modules: dict[str, Path]) -> dict[str, set[str]]:
    """``module -> modules of the same tree it imports``, without the edge from a module
    to a package it lies in (Python has begun that package's ``__init__`` before any of
    its modules, so ``from . import x`` inside it is no cycle at import time)."""
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        targets = {t for t, _ in _imports(tree, _own_package(name, path)) if t in modules}
        graph[name] = {t for t in targets if t != name and not name.startswith(t + ".")}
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


# -- components/ ---------------------------------------------------------------------
COMPONENTS = _package_modules("components", "wmr_components")
#: The one engine module components may use: the C toolchain, which holds no engine state.
ENGINE_TOOLS = ("wmr_cosim.hosting.toolchain",)


def test_the_components_graph_is_read():
    """Guard against a vacuous pass: known edges, late and relative imports included."""
    graph = graph_of(COMPONENTS)
    assert "wmr_components.predictors" in graph["wmr_components.nmpc"]
    assert "wmr_components.checks" in graph["wmr_components.references"]
    assert "wmr_components.fuzzy.system" in graph["wmr_components.fuzzy.predictor"]
    tree = ast.parse("def f():\n    from . import checks\n    from ..kinematics import sinc\n")
    names = {n for n, _ in _imports(tree, "wmr_components.fuzzy")}
    assert {"wmr_components.fuzzy.checks", "wmr_components.kinematics"} <= names


def test_no_import_cycle_inside_components():
    cycles = find_cycles(graph_of(COMPONENTS))
    assert not cycles, "import cycles in components/: " + "; ".join(
        " -> ".join(c) for c in cycles)


@pytest.mark.parametrize("name", sorted(COMPONENTS))
def test_components_do_not_import_the_engine(name):
    path = COMPONENTS[name]
    bad = [t for t, _ in _imports(ast.parse(path.read_text()), _own_package(name, path))
           if t.split(".")[0] in ("wmr_cosim", "orchestrator")
           and not t.startswith(ENGINE_TOOLS)]
    assert not bad, f"{name} imports {sorted(set(bad))}: components must not depend on " \
                    f"the engine (its toolchain aside)"


@pytest.mark.parametrize("name", sorted(COMPONENTS))
def test_components_import_each_other_at_module_level(name):
    """An import of a sibling inside a function is how a cycle hides: none is left."""
    path = COMPONENTS[name]
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    late = [f"line {node.lineno}: {target}"
            for target, node in _imports(tree, _own_package(name, path))
            if target.startswith("wmr_components.") and id(node) not in top]
    assert not late, f"{name} imports components late: {late}"


# -- the engine: orchestrator/ imports nothing above it ---------------------------------
ENGINE = _package_modules("orchestrator", "wmr_cosim")
#: What the engine must never import: the layers built on it, and the robot's.
ABOVE_ENGINE = ("wmr_components", "wmr_experiments", "wmr_benchmarks", "wmr_fmus",
                "components", "fmus", "benchmarks", "orchestrator")


def test_the_engine_graph_is_read():
    """Guard against a vacuous pass: known modules and edges, late imports included."""
    graph = graph_of(ENGINE)
    assert {"wmr_cosim.master.algorithm", "wmr_cosim.hosting.fmi.fmi2",
            "wmr_cosim.hosting.fmi"} <= set(graph)
    assert "wmr_cosim.hosting.child" in graph["wmr_cosim.hosting.fmi.host"]
    # inside functions of system.py: the Python host, the model-exchange group
    assert "wmr_cosim.hosting.python_host" in graph["wmr_cosim.master.system"]
    assert "wmr_cosim.master.model_exchange" in graph["wmr_cosim.master.system"]


@pytest.mark.parametrize("name", sorted(ENGINE))
def test_the_engine_imports_nothing_above_it(name):
    path = ENGINE[name]
    bad = sorted({t for t, _ in _imports(ast.parse(path.read_text()), _own_package(name, path))
                  if t.split(".")[0] in ABOVE_ENGINE})
    assert not bad, f"{name} imports {bad}: the engine must not depend on the components, " \
                    "the experiments, the benchmarks or the robot's FMUs"


def test_no_import_cycle_in_the_engine():
    cycles = find_cycles(graph_of(ENGINE))
    assert not cycles, "import cycles in the engine: " + "; ".join(" -> ".join(c)
                                                                   for c in cycles)
