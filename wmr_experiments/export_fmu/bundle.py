"""What goes into an exported FMU besides the runtime: the project code the component
imports, its data files, and the third-party packages it needs where it runs.

:func:`bundle_files` follows the component module's imports (with :mod:`ast`, nothing is
imported) through the project's packages (:data:`PROJECT_PACKAGES`; for ``components``
the whole package) and adds each package's ``__init__.py`` and its data files
(:data:`PACKAGE_DATA`); :func:`third_party` names the other top-level packages the
bundle imports, with the versions installed here.
"""

from __future__ import annotations

import ast
import importlib.util
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["PACKAGE_DATA", "PROJECT_PACKAGES", "bundle_files", "source_root", "third_party"]

#: Top-level packages of the project that a bundle may carry.
PROJECT_PACKAGES = ("components", "fmus", "orchestrator")
#: Data files of bundled packages (relative to the package) that the code reads.
PACKAGE_DATA = {"fmus": ("wmr/variables.toml",), "components": ("fuzzy_native.c",)}


def source_root(rel: str) -> Path:
    """The folder that ``rel`` (a bundle path like ``components/nmpc.py``) is relative to."""
    top = rel.split("/")[0].removesuffix(".py")
    spec = importlib.util.find_spec(top)
    if spec is None or not spec.origin:
        raise RuntimeError(f"cannot find the project package {top!r} to bundle")
    origin = Path(spec.origin).resolve()
    return origin.parent.parent if origin.name == "__init__.py" else origin.parent


def _module_file(name: str) -> tuple[str, Path] | None:
    """``(bundle path, file)`` of a project module, or None when it is not one."""
    top = name.split(".")[0]
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    origin = Path(spec.origin).resolve()
    root = source_root(top)
    try:
        rel = origin.relative_to(root).as_posix()
    except ValueError:
        return None
    return rel, origin


def bundle_files(module: str) -> list[str]:
    """Bundle paths (relative to their source root) of the project code ``module``
    imports: its package (for ``components``: the whole package), the project modules
    it imports, transitively, each package's ``__init__.py`` and its data files."""
    top = module.split(".")[0]
    tops = set(PROJECT_PACKAGES) | {top}
    files: dict[str, Path] = {}
    todo = [module]
    if top == "components":
        root = source_root("components") / "components"
        todo += [f"components.{p.stem}" for p in sorted(root.glob("*.py"))
                 if p.stem != "__init__"]
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        found = _module_file(name)
        if found is None:
            continue
        rel, path = found
        files[rel] = path
        parts = name.split(".")
        for i in range(1, len(parts)):
            todo.append(".".join(parts[:i]))
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            todo += [t for t in targets if t.split(".")[0] in tops]
    out = set(files)
    for rel in list(files):
        pkg = rel.split("/")[0]
        for data in PACKAGE_DATA.get(pkg, ()):
            if (source_root(pkg) / pkg / data).is_file():
                out.add(f"{pkg}/{data}")
    return sorted(out)


def third_party(bundle: list[str]) -> dict[str, str]:
    """Third-party top-level packages the bundled code imports, with their versions."""
    names: set[str] = set()
    for rel in bundle:
        if not rel.endswith(".py"):
            continue
        tree = ast.parse((source_root(rel) / rel).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    std = set(getattr(sys, "stdlib_module_names", ()))
    own = {r.split("/")[0].removesuffix(".py") for r in bundle}
    out = {}
    dists = None
    for n in sorted(names - std - own - {"__future__"}):
        if n in ("tomli",) and sys.version_info >= (3, 11):
            continue
        if importlib.util.find_spec(n) is None:
            continue
        try:
            out[n] = metadata.version(n)
            continue
        except metadata.PackageNotFoundError:
            pass
        if dists is None:
            dists = metadata.packages_distributions()
        out[n] = ""
        for d in dists.get(n, []):
            try:
                out[n] = metadata.version(d)
                break
            except metadata.PackageNotFoundError:
                continue
    return out
