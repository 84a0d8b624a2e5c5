"""Build ``Unicycle.fmu`` from the PythonFMU script ``unicycle.py`` beside this file.

The FMU contains ``modelDescription.xml``, the PythonFMU export library as
``binaries/<platform>/Unicycle.so`` (``.dll`` on Windows, ``.dylib`` on macOS) and, under
``resources/``, the script and a copy of the ``pythonfmu`` runtime. The library does not
link a Python of its own: it calls into the Python interpreter of the importing process,
so it runs in Python-based importers (FMPy, libcosimpy inside Python, ...) whose
interpreter can import the script (it only needs the standard library).
"""

from __future__ import annotations

import pathlib
import sys
import xml.etree.ElementTree as ET
import zipfile

__all__ = ["FMU_NAME", "SCRIPT", "build"]

#: File name of the built FMU (the modelIdentifier is ``Unicycle``).
FMU_NAME = "Unicycle.fmu"
#: The PythonFMU script that defines the slave class.
SCRIPT = pathlib.Path(__file__).with_name("unicycle.py")


def build(out_dir: pathlib.Path) -> pathlib.Path:
    """Build ``Unicycle.fmu`` into ``out_dir`` with PythonFMU's builder.

    Parameters
    ----------
    out_dir : pathlib.Path
        Destination folder; created if missing. An existing ``Unicycle.fmu`` there is
        replaced.

    Returns
    -------
    pathlib.Path
        Path of the built FMU, ``out_dir / "Unicycle.fmu"``.

    Raises
    ------
    RuntimeError
        If PythonFMU is not installed, or if it has no export library for this platform,
        or if the build fails.
    """
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError as exc:
        raise RuntimeError(
            "building Unicycle.fmu needs PythonFMU, which is not installed "
            f"({exc}): pip install pythonfmu"
        ) from exc

    if not FmuBuilder.has_binary():
        raise RuntimeError(
            "the installed PythonFMU has no FMU export library for this platform; "
            "cannot build Unicycle.fmu"
        )
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / FMU_NAME
    if target.is_dir():
        raise RuntimeError(f"cannot build {target}: a directory of that name exists")

    # FmuBuilder imports the script as a top-level module and puts its folder on
    # sys.path; undo both so the caller's import state is left as it was.
    # A module of that name may also be loaded already by an instantiated Unicycle FMU
    # (PythonFMU runs the slave in the host interpreter); hide it during the build.
    module_name = SCRIPT.stem
    saved_path = list(sys.path)
    had_module = module_name in sys.modules
    saved_module = sys.modules.pop(module_name, None)
    try:
        built = FmuBuilder.build_FMU(SCRIPT, dest=target, canGetAndSetFMUstate=True)
    except Exception as exc:  # noqa: BLE001 - re-raised with context
        raise RuntimeError(f"PythonFMU failed to build {target}: {exc}") from exc
    finally:
        sys.path[:] = saved_path
        if had_module:
            sys.modules[module_name] = saved_module
        else:
            sys.modules.pop(module_name, None)
    built = pathlib.Path(built)
    if not built.is_file():
        raise RuntimeError(f"PythonFMU reported {built} but no such file was written")
    _add_initial_unknowns(built)
    return built


def _add_initial_unknowns(fmu: pathlib.Path) -> None:
    """List the outputs under ``ModelStructure/InitialUnknowns`` in ``fmu``, in place.

    PythonFMU 0.7 writes ``ModelStructure/Outputs`` only, but FMI 2.0 requires every
    output with ``initial="calculated"`` (the default for continuous outputs) to be an
    initial unknown too; without it ``fmpy.validation.validate_fmu`` complains. No
    ``dependencies`` attribute means "may depend on all knowns", which is correct.
    """
    with zipfile.ZipFile(fmu) as zf:
        members = [(info, zf.read(info)) for info in zf.infolist()]
    names = [info.filename for info, _ in members]
    if "modelDescription.xml" not in names:
        raise RuntimeError(f"{fmu} has no modelDescription.xml")
    index = names.index("modelDescription.xml")
    root = ET.fromstring(members[index][1])
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs") if structure is not None else None
    if outputs is None or structure.find("InitialUnknowns") is not None:
        return
    initial = ET.Element("InitialUnknowns")
    for unknown in outputs.findall("Unknown"):
        ET.SubElement(initial, "Unknown", index=unknown.get("index"))
    children = list(structure)
    position = children.index(outputs) + 1
    if structure.find("Derivatives") is not None:
        position = children.index(structure.find("Derivatives")) + 1
    structure.insert(position, initial)
    ET.indent(root, space="\t")
    text = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    members[index] = (members[index][0], text)
    tmp = fmu.with_suffix(".fmu.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in members:
            zf.writestr(info, data)
    tmp.replace(fmu)
