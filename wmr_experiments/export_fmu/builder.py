"""Building an exported FMU: the component checked and described, its code bundled,
PythonFMU (or PythonFMU3) run on the slave script, the model description finished, the
result validated and written (see :mod:`wmr_experiments.export_fmu`)."""

from __future__ import annotations

import copy
import hashlib
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path

from wmr_cosim.errors import MissingExtra, ScenarioError
from wmr_cosim.hosting.python_component import (
    load_python_component,
    named_parameters,
    real_module,
    resolve_class,
)
from wmr_cosim.scenario.schema import Scenario, load_scenario

from ..output_file import OutputFile
from . import runtime
from .bundle import bundle_files, source_file, third_party
from .model_description import finish
from .runtime import EXPORT_DIR, EXPORT_FORMAT
from .variables import variables

__all__ = ["SLAVES", "builder", "export_fmu", "validate_fmu_file"]

#: The slave scripts (``fmi2.py``, ``fmi3.py``), copied into each FMU.
SLAVES = Path(__file__).resolve().parent / "slaves"
#: The slave class's name in them, replaced by the FMU's model identifier.
SLAVE_CLASS = "ExportedComponent"


def export_fmu(scenario, component: str, out: str | Path, overrides=(), fmi_version: int = 2,
               model_identifier: str | None = None, allow_modules=()) -> Path:
    """Export ``component`` of ``scenario`` as a co-simulation FMU (the package
    docstring says what it holds and how it keeps time).

    Parameters
    ----------
    scenario : str, Path or wmr_cosim.scenario.schema.Scenario
        A scenario file (or a shipped scenario's name), or a loaded scenario.
    component : str
        The component's name in the scenario; it must have ``type = "module:Class"``.
    out : str or Path
        The ``.fmu`` file to write (its folder is created). It is refused when it is a
        folder or an input of the export, and written whole or not at all
        (:class:`~wmr_experiments.output_file.OutputFile`).
    overrides : sequence of str
        ``--set`` values applied to the scenario file first.
    fmi_version : int
        2 (PythonFMU) or 3 (PythonFMU3).
    model_identifier : str, optional
        Default: the component's name.
    allow_modules : iterable of path
        Folders whose modules the component's ``type`` may name (as ``run --allow-module``).

    Returns
    -------
    Path
        The FMU, validated with ``fmpy.validation.validate_fmu``.

    Raises
    ------
    wmr_cosim.errors.MissingExtra
        Without PythonFMU (PythonFMU3 for FMI 3), before anything is built.
    wmr_cosim.errors.ScenarioError
        For a component that cannot be exported (unknown, an FMU, refusing its
        parameters, a parameter named like an input or output), or an ``out`` that
        cannot be written.
    RuntimeError
        When the FMU PythonFMU built does not validate.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, list(overrides))
    spec = sc.components.get(component)
    if spec is None:
        raise ScenarioError(sc.source, "--component", f"no component {component!r}; expected "
                            f"one of {list(sc.components)}")
    key = f"components.{component}"
    if spec.kind != "python":
        raise ScenarioError(sc.source, f"{key}.fmu", f"{component!r} is an FMU already "
                            f"({spec.target}); export-fmu exports Python components")
    if fmi_version not in (2, 3):
        raise ScenarioError("--fmi-version", "", f"expected 2 or 3, got {fmi_version!r}")
    builder(fmi_version)  # before anything is built or written
    cls = resolve_class(spec.target, component, sc.source, allow_modules)
    params = dict(spec.parameters)
    takes = named_parameters(cls)
    for k, v in sc.shared.items():
        if k in takes and k not in params:
            params[k] = copy.deepcopy(v)
    obj = load_python_component(spec.target, params, component, sc.source, allow_modules)
    try:
        inputs, outputs = list(obj.inputs), list(obj.outputs)
        kinds = dict(getattr(obj, "kinds", None) or {})
        sampled = bool(getattr(obj, "sampled", True))
        doc = (cls.__doc__ or "").strip().splitlines()
    finally:
        obj.terminate()
    ident = model_identifier or component
    if not ident.isidentifier():
        raise ScenarioError("--model-identifier", "", f"{ident!r} is not an identifier")
    found, exposed = variables(sc, component, cls, params, inputs, outputs, kinds, sampled)
    module, attr = spec.target.split(":")
    module = real_module(module)  # a registered prefix: the package it stands for
    bundle = bundle_files(module)
    requires = third_party(bundle)
    summary = doc[0] if doc else spec.target
    description = (f"{summary} ({spec.target}, component {component!r} of scenario "
                   f"{sc.name!r}; {'sampled every' if sampled else 'step'} {spec.step:g} s)")
    export = {
        "format": EXPORT_FORMAT, "type": spec.target, "module": module, "class": attr,
        "component": component, "scenario": sc.name,
        "sample_step": spec.step, "sampled": sampled, "start_time": sc.start_time,
        "default_experiment": {"start": sc.start_time, "stop": sc.stop_time,
                               "step": spec.step},
        "parameters": params, "exposed": exposed, "variables": found,
        "packages": sorted({p.split("/")[0].removesuffix(".py") for p in bundle}),
        "requires": requires,
        "fmi_version": fmi_version,
    }
    blob = json.dumps(export, sort_keys=True, default=str)
    digest = hashlib.sha256(blob.encode() + b"".join(
        source_file(p).read_bytes() for p in sorted(bundle))).hexdigest()[:12]
    py_module = f"wmr_{re.sub(r'[^A-Za-z0-9_]', '_', component)}_{digest}"
    sources = [sc.source, *(source_file(p) for p in bundle)]
    with OutputFile(out, inputs=sources) as target:
        _build(target, ident, py_module, export, bundle, description, fmi_version)
        return target.commit()


def builder(fmi_version: int = 2, what: str | None = None):
    """PythonFMU's (FMI 2) or PythonFMU3's (FMI 3) ``FmuBuilder`` class.

    Parameters
    ----------
    fmi_version : int
        2 or 3.
    what : str, optional
        The command that needs it, for the message (default: ``export-fmu``).

    Raises
    ------
    MissingExtra
        When that package is not installed (the ``interop`` extra).
    """
    try:
        if fmi_version == 2:
            from pythonfmu.builder import FmuBuilder
        else:
            from pythonfmu3.builder import FmuBuilder
    except ImportError:
        if what is None:
            what = "export-fmu" if fmi_version == 2 else "export-fmu --fmi-version 3"
        raise MissingExtra(what, "PythonFMU" if fmi_version == 2 else "PythonFMU3",
                           "interop") from None
    return FmuBuilder


def _build(target: OutputFile, ident: str, py_module: str, export: dict, bundle: list[str],
           description: str, fmi_version: int) -> None:
    """Build the FMU with PythonFMU(3) in a folder of its own, finish and validate it,
    and write it to ``target`` (not yet committed)."""
    FmuBuilder = builder(fmi_version)
    slave = (SLAVES / f"fmi{fmi_version}.py").read_text(encoding="utf-8")
    if slave.count(f"class {SLAVE_CLASS}(") != 1:
        raise RuntimeError(f"{SLAVES}: the slave script must define class {SLAVE_CLASS} once")
    with tempfile.TemporaryDirectory(prefix="wmr-export-") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{py_module}.py"
        # PythonFMU names the FMU after the slave class: the model identifier.
        script.write_text(slave.replace(f"class {SLAVE_CLASS}(", f"class {ident}("),
                          encoding="utf-8")
        folder = tmp / EXPORT_DIR
        (folder / "lib").mkdir(parents=True)
        for rel in bundle:
            dest = folder / "lib" / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source_file(rel), dest)
        shutil.copyfile(Path(runtime.__file__), folder / "runtime.py")
        (folder / "export.json").write_text(json.dumps(export, indent=1, default=str) + "\n",
                                            encoding="utf-8")
        built_dir = tmp / "built"
        saved_path = list(sys.path)
        saved = {n: sys.modules.pop(n) for n in (py_module, f"{py_module}_runtime")
                 if n in sys.modules}
        try:
            built = Path(FmuBuilder.build_FMU(script, dest=built_dir, project_files=[folder]))
        except Exception as exc:  # noqa: BLE001 - re-raised with context
            raise RuntimeError(f"PythonFMU failed to build {target.path.name}: "
                               f"{type(exc).__name__}: {exc}") from exc
        finally:
            sys.path[:] = saved_path
            for n in (py_module, f"{py_module}_runtime"):
                sys.modules.pop(n, None)
            sys.modules.update(saved)
        finish(built, export, description, fmi_version)
        problems = validate_fmu_file(built)
        if problems:
            raise RuntimeError(f"the exported {target.path} does not validate: "
                               + "; ".join(problems))
        with open(built, "rb") as f:
            shutil.copyfileobj(f, target.file)


def validate_fmu_file(path: str | Path) -> list[str]:
    """``fmpy.validation.validate_fmu`` on ``path``: the problems, empty when valid."""
    from fmpy.validation import validate_fmu

    return [str(p) for p in validate_fmu(str(path))]
