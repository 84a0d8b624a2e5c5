"""Check that a file is a usable FMI 2.0 or FMI 3.0 co-simulation FMU for this platform.

Used by ``wmr-cosim validate FMU``: :func:`validate_fmu_file` returns the problems found
(an empty list means valid) and :func:`main_validate` prints them and gives an exit
status.
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

# The binary folders FMPy loads from here: PLATFORM for FMI 1.0/2.0 (linux64),
# PLATFORM_TUPLE for FMI 3.0 (x86_64-linux).
from fmpy import platform as PLATFORM
from fmpy import platform_tuple as PLATFORM_TUPLE
from fmpy import sharedLibraryExtension

__all__ = ["PLATFORM", "PLATFORM_TUPLE", "binary_folder", "binary_path", "main_validate",
           "validate_fmu_file"]

#: Length of the smoke simulation (s).
SMOKE_TIME = 1.0


def binary_folder(fmi_version: str) -> str:
    """The ``binaries/`` sub-folder FMPy loads an FMU of ``fmi_version`` from here:
    ``linux64`` for FMI 1.0/2.0, the platform tuple (``x86_64-linux``) for FMI 3.0."""
    return PLATFORM_TUPLE if str(fmi_version).startswith("3") else PLATFORM


def binary_path(fmi_version: str, model_identifier: str) -> str:
    """Path inside the FMU archive of the shared library this machine loads,
    e.g. ``binaries/linux64/WMR.so``."""
    return f"binaries/{binary_folder(fmi_version)}/{model_identifier}{sharedLibraryExtension}"


def _binary_names(names: list[str], fmi_version: str,
                  model_identifier: str) -> tuple[bool, list[str]]:
    folder = binary_folder(fmi_version)
    binaries = [n for n in names if n.startswith(f"binaries/{folder}/")]
    return binary_path(fmi_version, model_identifier) in names, binaries


def validate_fmu_file(path: str | Path, smoke_time: float = SMOKE_TIME) -> list[str]:
    """List what is wrong with an FMU file.

    Checks, in order, stopping at the first group that fails: that the path is a zip
    file with a ``modelDescription.xml``; FMPy's validation of the model description
    (schema, names, model structure, units); that it offers co-simulation; that it has a
    binary for this platform (``binaries/linux64/`` for FMI 2.0, ``binaries/x86_64-linux/``
    for FMI 3.0, which names binary folders by platform tuple); and a smoke simulation of
    ``smoke_time`` seconds with FMPy.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    smoke_time : float
        Length of the smoke simulation (s); 0 skips it.

    Returns
    -------
    list of str
        The problems, each a sentence; empty when the FMU is valid.
    """
    path = Path(path)
    if not path.exists():
        return [f"{path}: no such file"]
    if not path.is_file():
        return [f"{path}: not a file (an FMU is a zip file)"]
    if not zipfile.is_zipfile(path):
        return [f"{path}: not a zip file, so not an FMU (an FMU is a zip archive)"]
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError) as exc:
        return [f"{path}: cannot read the zip archive: {exc}"]
    if bad is not None:
        return [f"{path}: the zip member {bad!r} is corrupt"]
    if "modelDescription.xml" not in names:
        return [f"{path}: the archive has no modelDescription.xml at its top level"]

    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    try:
        problems = [f"{path}: {p}" for p in validate_fmu(str(path))]
    except Exception as exc:  # fmpy raises many kinds on malformed input
        problems = [f"{path}: FMPy could not validate the FMU: {exc}"]
    if problems:
        return problems
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:
        return [f"{path}: cannot read modelDescription.xml: {exc}"]
    if md.coSimulation is None:
        return [f"{path}: the FMU has no CoSimulation interface (model exchange only); "
                "this master runs co-simulation FMUs"]
    folder = binary_folder(md.fmiVersion)
    has_binary, binaries = _binary_names(names, md.fmiVersion, md.coSimulation.modelIdentifier)
    if not has_binary:
        found = ", ".join(binaries) if binaries else "none"
        others = sorted({n.split("/")[1] for n in names
                         if n.startswith("binaries/") and n.count("/") >= 2} - {folder})
        hint = ""
        if others:
            hint = f"; the archive has binaries for {', '.join(others)}"
            if str(md.fmiVersion).startswith("3") and PLATFORM in others:
                hint += (f" (FMI {md.fmiVersion} names the folder by platform tuple, "
                         f"{folder}, not {PLATFORM})")
        return [f"{path}: no binary for this platform: expected "
                f"{binary_path(md.fmiVersion, md.coSimulation.modelIdentifier)} for FMI "
                f"{md.fmiVersion} "
                f"(found for {folder}: {found}){hint}"]
    if smoke_time > 0:
        from fmpy import simulate_fmu

        try:
            simulate_fmu(str(path), stop_time=smoke_time, fmi_type="CoSimulation")
        except Exception as exc:
            return [f"{path}: the smoke simulation of {smoke_time:g} s failed: "
                    f"{type(exc).__name__}: {exc}"]
    return []


def main_validate(path: str | Path) -> int:
    """Validate an FMU and report on the terminal.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.

    Returns
    -------
    int
        0 when valid (``OK: ...`` on stdout), 2 otherwise (the problems on stderr).
    """
    problems = validate_fmu_file(path)
    if problems:
        print(f"{path}: {len(problems)} problem(s) found:", file=sys.stderr)
        for p in problems:
            print(f"  - {p}", file=sys.stderr)
        return 2
    print(f"OK: {path} is a valid FMI co-simulation FMU for this platform "
          f"(validated and simulated for {SMOKE_TIME:g} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_validate(sys.argv[1]) if len(sys.argv) == 2 else 2)
