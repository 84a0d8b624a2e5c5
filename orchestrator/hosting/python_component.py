"""Python components named by a scenario's ``type = "module:Class"``.

A scenario is data, but ``type`` names code: importing a module runs its top-level code
and the class's methods run in the simulation. So a ``type`` is resolved with care,
before anything of it is called:

1. The module must come from an allowed place: the engine's own components
   (:data:`ENGINE_COMPONENTS`); a package registered by an installed distribution under
   the entry-point group ``wmr_cosim.components`` (the entry point's value is a module
   or package whose modules may be used, and its name a prefix that stands for it in a
   ``type``: ``components = "wmr_components"`` lets a scenario write
   ``components.nmpc:NMPCController`` for ``wmr_components.nmpc``); or a folder
   the user names (``wmr-cosim run --allow-module PATH``, ``Simulation(...,
   allow_modules=[...])``, or the environment variable ``WMR_COSIM_ALLOW_MODULES``, a
   list of folders separated by ``os.pathsep``). A scenario cannot grant this itself.
2. The attribute must be a class defined in that module (not a function, a builtin or
   a name the module imported), with the component interface's methods.
3. Only then is the class called with the scenario's parameters.

Anything else is refused with a :class:`ScenarioError` (exit 2, nothing ran).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import inspect
import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from wmr_cosim.errors import ScenarioError

__all__ = ["ALLOW_ENV", "COMPONENT_GROUP", "REQUIRED_METHODS", "load_python_component"]

#: Entry-point group of packages whose modules scenarios may name.
COMPONENT_GROUP = "wmr_cosim.components"
#: Environment variable: folders (``os.pathsep``-separated) whose modules may be named.
ALLOW_ENV = "WMR_COSIM_ALLOW_MODULES"
#: Methods a component class must have (see :mod:`wmr_cosim.master.component`).
REQUIRED_METHODS = ("initialize", "set_inputs", "do_step", "get_outputs", "terminate")
#: Modules of the engine's own components, which every scenario may name (the SSP
#: reader's LinearTransformation on a connection).
ENGINE_COMPONENTS = ("wmr_cosim.scenario.ssp.transform",)


def _registrations() -> dict[str, str]:
    """``prefix -> package`` of the entry-point group :data:`COMPONENT_GROUP`."""
    from importlib import metadata

    return {ep.name: ep.value for ep in metadata.entry_points(group=COMPONENT_GROUP)}


def _registered() -> list[str]:
    return sorted(set(_registrations().values()))


def real_module(module_name: str) -> str:
    """``module_name`` with a registered prefix replaced by the package it stands for
    (``components.nmpc`` -> ``wmr_components.nmpc``); any other name as it is."""
    for prefix, package in _registrations().items():
        if prefix != package and (module_name == prefix
                                  or module_name.startswith(prefix + ".")):
            return package + module_name[len(prefix):]
    return module_name


def allowed_folders(extra: Iterable[str | Path] = ()) -> list[Path]:
    """Folders whose modules may be named: ``extra`` and the environment's."""
    folders = [Path(p) for p in extra]
    env = os.environ.get(ALLOW_ENV, "")
    folders += [Path(p) for p in env.split(os.pathsep) if p.strip()]
    return [f.expanduser().resolve() for f in folders]


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder)
        return True
    except ValueError:
        return False


def _check_module(module_name: str, source: str, key: str,
                  folders: list[Path]) -> None:
    """Refuse ``module_name`` unless it comes from an allowed place (before importing)."""
    top = module_name.split(".")[0]
    if not all(part.isidentifier() for part in module_name.split(".")):
        raise ScenarioError(source, key, f"{module_name!r} is not a module name")
    if module_name in ENGINE_COMPONENTS:
        return
    for prefix in _registered():
        if module_name == prefix or module_name.startswith(prefix + "."):
            return
    for folder in folders:
        if not folder.is_dir():
            continue
        spec = importlib.machinery.PathFinder.find_spec(top, [str(folder)])
        if spec is not None:
            loaded = sys.modules.get(top)
            if loaded is not None and not _inside(Path(getattr(loaded, "__file__", "") or
                                                       "/"), folder):
                raise ScenarioError(source, key, f"module {top!r} is already loaded from "
                                    f"elsewhere ({getattr(loaded, '__file__', '?')}), not "
                                    f"from the allowed folder {folder}")
            if str(folder) not in sys.path:
                sys.path.insert(0, str(folder))
            return
    where = []
    registered = [f"{k} = {v}" if k != v else v for k, v in _registrations().items()]
    if registered:
        where.append(f"packages registered under {COMPONENT_GROUP} ({', '.join(registered)})")
    where.append("folders you allow with --allow-module PATH or the environment variable "
                 f"{ALLOW_ENV}")
    raise ScenarioError(source, key, f"module {module_name!r} is not allowed: a scenario's "
                        "type may name classes from " + "; ".join(where))


def resolve_class(type_path: str, name: str, source: str = "<scenario>",
                  allow_modules: Iterable[str | Path] = ()) -> type:
    """The component class ``type_path`` (``"module:Class"``) names, checked.

    Raises
    ------
    ScenarioError
        The module is not allowed or cannot be imported, the attribute is missing, is
        not a class defined in that module, or lacks the component interface.
    """
    key = f"components.{name}.type"
    module_name, _, attr = type_path.partition(":")
    module_name = real_module(module_name)
    _check_module(module_name, source, key, allowed_folders(allow_modules))
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ScenarioError(source, key, f"cannot import module {module_name!r} ({exc})") \
            from None
    except Exception as exc:  # the module's own top-level code failed
        raise ScenarioError(source, key, f"importing {module_name!r} failed "
                            f"({type(exc).__name__}: {exc})") from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise ScenarioError(source, key, f"module {module_name!r} has no {attr!r}")
    if not inspect.isclass(cls):
        raise ScenarioError(source, key, f"{type_path} is a {type(cls).__name__}, not a "
                            "class; a component is a class with the component interface")
    if cls.__module__ != module.__name__:
        raise ScenarioError(source, key, f"{type_path} is {cls.__module__}.{cls.__qualname__}"
                            f", imported into {module_name!r}; name the class where it is "
                            "defined")
    missing = [m for m in REQUIRED_METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise ScenarioError(source, key, f"{type_path} lacks the component interface "
                            f"(missing methods {missing}); see wmr_cosim.master.component")
    return cls


def named_parameters(cls: type) -> set[str]:
    """Parameters the constructor of ``cls`` names explicitly (not via ``**kwargs``)."""
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        return set()
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return {p.name for p in sig.parameters.values() if p.kind in kinds}


def load_python_component(type_path: str, parameters: Mapping[str, Any], name: str,
                          source: str = "<scenario>",
                          allow_modules: Iterable[str | Path] = (),
                          shared: Mapping[str, Any] | None = None):
    """Resolve ``module:Class`` (see the module docstring) and build it with
    ``parameters`` as keyword arguments.

    ``shared`` values (the scenario's ``[shared]`` table) are added for every name the
    constructor takes explicitly, so that a fact such as the reference trajectory is
    stated once for every component that needs it.

    Raises
    ------
    ScenarioError
        When the class cannot be used or its constructor refuses the parameters (the
        message names the parameter table).
    """
    cls = resolve_class(type_path, name, source, allow_modules)
    params = dict(parameters)
    if shared:
        takes = named_parameters(cls)
        params.update({k: v for k, v in shared.items() if k in takes and k not in params})
    try:
        obj = cls(**params)
    except ScenarioError:
        raise
    except (TypeError, ValueError, KeyError) as exc:
        raise ScenarioError(source, f"components.{name}.parameters", str(exc)) from None
    except Exception as exc:
        raise ScenarioError(source, f"components.{name}.parameters",
                            f"{type_path} refused its parameters ({type(exc).__name__}: "
                            f"{exc})") from None
    for attr in ("inputs", "outputs"):
        value = getattr(obj, attr, None)
        if not isinstance(value, (tuple, list)) or not all(isinstance(v, str) for v in value):
            raise ScenarioError(source, f"components.{name}.type", f"{type_path}.{attr} must "
                                f"be a tuple of names, got {value!r}")
        if len(set(value)) != len(value):
            raise ScenarioError(source, f"components.{name}.type", f"{type_path}.{attr} "
                                f"names a variable twice: {list(value)}")
    if not hasattr(obj, "sampled"):
        obj.sampled = True
    return obj
