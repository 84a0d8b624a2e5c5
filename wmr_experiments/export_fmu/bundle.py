"""What goes into an exported FMU besides the runtime: the project code the component
imports, its data files, and the third-party packages it needs where it runs.

:func:`bundle_files` follows the component module's imports (with :mod:`ast`, nothing is
imported) through the project's packages (:data:`PROJECT_PACKAGES`; for
``wmr_components`` the whole package) and adds each package's ``__init__.py`` and its data files
(:data:`PACKAGE_DATA`); :func:`third_party` names the other top-level packages the
bundle imports, with the versions installed here.
"""

from __future__ import annotations

import ast
import importlib.util
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["PACKAGE_DATA", "PROJECT_PACKAGES", "bundle_files", "source_file", "third_party"]

#: Top-level packages of the project that a bundle may carry (by their installed names).
PROJECT_PACKAGES = ("wmr_components", "wmr_fmus", "wmr_cosim")
#: Data files of bundled packages (relative to the package) that the code reads.
PACKAGE_DATA = {"wmr_fmus": ("wmr/variables.toml",),
                "wmr_components": ("fuzzy/native.c",)}


def _top_origin(top: str) -> Path:
    """The file of the top-level module or package ``top`` (its ``__init__.py``), by its
    installed name, whatever the repository calls its folder."""
    spec = importlib.util.find_spec(top)
    if spec is None or not spec.origin:
        raise RuntimeError(f"cannot find the project package {top!r} to bundle")
    return Path(spec.origin).resolve()


def _package_folder(top: str) -> Path:
    return _top_origin(top).parent


def source_file(rel: str) -> Path:
    """The file behind the bundle path ``rel``: ``wmr_components/nmpc.py`` (the import
    name, then the path inside the package) or ``probe_components.py`` (a module)."""
    top, _, rest = rel.partition("/")
    if not rest:
        return _top_origin(top.removesuffix(".py"))
    return _package_folder(top) / rest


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
    top_origin = _top_origin(top)
    if top_origin.name != "__init__.py":  # a module of its own, not a package
        return (top_origin.name, origin) if origin == top_origin else None
    try:
        rel = f"{top}/{origin.relative_to(top_origin.parent).as_posix()}"
    except ValueError:
        return None
    return rel, origin


def bundle_files(module: str) -> list[str]:
    """Bundle paths (relative to their source root) of the project code ``module``
    imports: its package (for ``wmr_components``: the whole package), the project modules
    it imports, transitively, each package's ``__init__.py`` and its data files."""
    top = module.split(".")[0]
    tops = set(PROJECT_PACKAGES) | {top}
    files: dict[str, Path] = {}
    todo = [module]
    if top == "wmr_components":
        root = _package_folder(top)
        todo += [".".join((top, *p.relative_to(root).with_suffix("").parts))
                 for p in sorted(root.rglob("*.py")) if p.stem != "__init__"]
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
            if (_package_folder(pkg) / data).is_file():
                out.add(f"{pkg}/{data}")
    return sorted(out)


def third_party(bundle: list[str]) -> dict[str, str]:
    """Third-party top-level packages the bundled code imports, with their versions."""
    names: set[str] = set()
    for rel in bundle:
        if not rel.endswith(".py"):
            continue
        tree = ast.parse(source_file(rel).read_text(encoding="utf-8"))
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
