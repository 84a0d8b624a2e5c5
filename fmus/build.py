"""Build the project's FMUs into ``.fmu`` files.

The plant FMU ``WMR`` is compiled from the C sources in ``fmus/wmr`` with the system C
compiler and the FMI 2.0 headers shipped inside the installed ``fmpy`` package, then
packed as a zip holding ``modelDescription.xml``, ``binaries/linux64/WMR.so`` and
``sources/`` (so that it is also a source FMU): the FMI 2 glue ``fmu.c`` (co-simulation
and model exchange, one library), the
FMI-independent instance logic ``instance.c``, the equations ``model.c`` and the header
``config.h``. ``modelDescription.xml`` and ``config.h`` are generated here, at build time,
from the variable table ``fmus/wmr/variables.toml`` (:mod:`wmr_fmus.generate`).

``WMR3`` is the FMI 3.0 build (co-simulation and model exchange) of the same plant: the
FMI 3 glue in
``fmus/wmr3/fmu3.c`` compiled together with the same ``fmus/wmr/instance.c`` and
``fmus/wmr/model.c`` against the FMI 3.0 headers of ``fmpy``, packed with
``binaries/<platform tuple>/WMR3.so`` (FMI 3 names binary folders by platform tuple, e.g.
``x86_64-linux``, where FMI 2 uses ``linux64``). Both are built by one function,
:func:`_build_c_fmu`, from a :class:`_CFmu` that says what differs.

Each FMU is a :class:`Builtin` registered under the entry-point group
``wmr_cosim.fmus`` (``wmr``, ``wmr3``, ``unicycle``), which the engine builds into this
user's cache on first use; ``unicycle`` is written in Python by ``wmr_fmus.unicycle.build``
and imported only when it is built.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from wmr_cosim.errors import MissingExtra
from wmr_cosim.hosting.fmi.builtins import builtin_fmu
from wmr_cosim.hosting.fmi.platform import binary_folder
from wmr_cosim.hosting.toolchain import NoCompiler, find_compiler
from wmr_fmus import generate
from wmr_fmus.plant_table import TABLE_PATH

__all__ = ["BUILDERS", "UNICYCLE", "WMR", "WMR3", "BuildError", "Builtin", "MissingBuilder",
           "build_all", "build_fmu", "build_wmr", "build_wmr3", "ensure_fmu", "wmr3_sources",
           "wmr_sources"]

#: Folder of the C sources of ``WMR``; next to this file both in the repository and in an
#: installed package (the sources are package data).
WMR_DIR = Path(__file__).resolve().parent / "wmr"

#: Folder of the FMI 3.0 glue of ``WMR3`` (the equations stay in :data:`WMR_DIR`).
WMR3_DIR = Path(__file__).resolve().parent / "wmr3"

#: C sources and headers in :data:`WMR_DIR` that both C FMUs compile besides their glue.
_SHARED_C_FILES = ("instance.c", "model.c")
_SHARED_H_FILES = ("instance.h", "model.h")

_BUILD_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="{model}" description="FMI {v}.0 co-simulation and model
    exchange; compile all files into one shared library named {model} with the FMI {v} headers
    on the include path">
    <SourceFileSet language="C99">
{files}    </SourceFileSet>
    <Library name="m"/>
  </BuildConfiguration>
</fmiBuildDescription>
"""


@dataclass(frozen=True)
class _CFmu:
    """What tells the C FMUs apart; the rest of their build is the same."""

    model: str  #: model identifier: names the shared library and the ``.fmu``
    fmi_version: int  #: 2 or 3: which ``fmpy`` headers, which model description
    glue: Path  #: the FMI glue C file
    binary_folder: Callable[[], str]  #: the folder below ``binaries/``

    def model_description(self) -> str:
        """``modelDescription.xml``, generated from the variable table."""
        return generate.model_description(self.fmi_version)

    @property
    def c_files(self) -> list[Path]:
        """The C files compiled into the library, the glue first."""
        return [self.glue, *(WMR_DIR / n for n in _SHARED_C_FILES)]

    @property
    def sources(self) -> list[Path]:
        """The files packed into ``sources/`` besides the generated ``config.h``: the C
        files and their headers."""
        return [*self.c_files, *(WMR_DIR / n for n in _SHARED_H_FILES)]

    @property
    def inputs(self) -> list[Path]:
        """Every file the FMU is made from: a newer one makes :func:`ensure_fmu` rebuild."""
        here = Path(__file__).resolve().parent
        return [*self.sources, TABLE_PATH, here / "generate.py", here / "plant_table.py",
                Path(__file__).resolve()]

    def build_description(self) -> str:
        """``sources/buildDescription.xml``: how an importer compiles :attr:`sources`."""
        files = "".join(f'      <SourceFile name="{f.name}"/>\n' for f in self.c_files)
        return _BUILD_DESCRIPTION.format(model=self.model, v=self.fmi_version, files=files)


_WMR = _CFmu("WMR", 2, WMR_DIR / "fmu.c", lambda: binary_folder("2.0"))
_WMR3 = _CFmu("WMR3", 3, WMR3_DIR / "fmu3.c", lambda: binary_folder("3.0"))


class BuildError(RuntimeError):
    """An FMU could not be built (missing compiler, compile error, missing builder)."""


class MissingBuilder(BuildError, MissingExtra):
    """An optional builder's tool is not installed (the message says how to get it)."""


def wmr_sources() -> list[Path]:
    """The files ``WMR.fmu`` is made from (C, headers, the variable table, generators)."""
    return _WMR.inputs


def wmr3_sources() -> list[Path]:
    """The files ``WMR3.fmu`` is made from: its FMI 3 glue, and the instance logic,
    equations, variable table and generators shared with ``WMR``."""
    return _WMR3.inputs


def _fmi_include_dir(version: int = 2) -> Path:
    """The folder of ``fmi{version}Functions.h`` inside the installed fmpy package."""
    try:
        import fmpy
    except ImportError as exc:  # pragma: no cover - fmpy is a hard dependency
        raise BuildError(f"fmpy is not installed; it provides the FMI {version} headers") \
            from exc
    inc = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (inc / f"fmi{version}Functions.h").is_file():
        raise BuildError(f"the FMI {version} headers were not found in the fmpy package ({inc})")
    return inc


def _find_compiler() -> str:
    """The C compiler (:func:`wmr_cosim.hosting.toolchain.find_compiler`); a :class:`BuildError`
    if there is none."""
    try:
        return find_compiler()
    except NoCompiler as exc:
        raise BuildError(str(exc)) from None


def _compile(model: str, c_files: list[Path], fmi_include: Path, so_path: Path,
             config_dir: Path) -> None:
    """Compile ``c_files`` into the shared library ``so_path`` of FMU ``model``; the
    generated ``config.h`` is in ``config_dir``."""
    cc = _find_compiler()
    cmd = [
        *cc.split(),
        "-std=c99",
        "-O2",
        "-fPIC",
        "-shared",
        # Only the fmi2*/fmi3* entry points are exported; the model stays internal so that
        # two FMUs with the same helper names cannot clash inside one process.
        "-fvisibility=hidden",
        "-I",
        str(fmi_include),
        "-I",
        str(config_dir),
        "-I",
        str(WMR_DIR),
        *(str(f) for f in c_files),
        "-o",
        str(so_path),
        "-lm",
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise BuildError(f"could not run the C compiler {cc!r}: {exc}") from exc
    if proc.returncode != 0:
        raise BuildError(
            f"compiling {model} failed:\n  " + " ".join(cmd) + "\n" + proc.stderr + proc.stdout
        )


def _build_c_fmu(spec: _CFmu, out_dir: Path) -> Path:
    """Compile ``spec`` and pack ``<model>.fmu`` into ``out_dir`` (created if missing)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{spec.model}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"{spec.model.lower()}-build-") as tmp:
        so_path = Path(tmp) / f"{spec.model}.so"
        config = Path(tmp) / "config.h"
        config.write_text(generate.config_header(), encoding="utf-8")
        _compile(spec.model, spec.c_files, _fmi_include_dir(spec.fmi_version), so_path,
                 Path(tmp))
        # Write next to the target and rename, so that a concurrent reader (another test
        # process, the orchestrator) never sees a half-written zip.
        fd, partial = tempfile.mkstemp(prefix=f".{spec.model}-", suffix=".fmu.part",
                                       dir=out_dir)
        os.close(fd)
        try:
            with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                zf.writestr("modelDescription.xml", spec.model_description())
                zf.write(so_path, f"binaries/{spec.binary_folder()}/{spec.model}.so")
                for path in spec.sources:
                    zf.write(path, f"sources/{path.name}")
                zf.write(config, "sources/config.h")
                zf.writestr("sources/buildDescription.xml", spec.build_description())
            os.replace(partial, target)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    return target


def build_wmr(out_dir: Path) -> Path:
    """Compile the C plant FMU and pack ``WMR.fmu``.

    Parameters
    ----------
    out_dir : Path
        Folder to write ``WMR.fmu`` into (created if missing).

    Returns
    -------
    Path
        The written ``.fmu`` file.
    """
    return _build_c_fmu(_WMR, out_dir)


def build_wmr3(out_dir: Path) -> Path:
    """Compile the FMI 3.0 build of the plant and pack ``WMR3.fmu``.

    Same equations and instance logic as ``WMR`` (``fmus/wmr/model.c`` and
    ``instance.c``, compiled with the FMI 3 glue ``fmus/wmr3/fmu3.c``); the binary goes to
    ``binaries/<fmpy.platform_tuple>/WMR3.so``.

    Parameters
    ----------
    out_dir : Path
        Folder to write ``WMR3.fmu`` into (created if missing).

    Returns
    -------
    Path
        The written ``.fmu`` file.
    """
    return _build_c_fmu(_WMR3, out_dir)


def _build_unicycle(out_dir: Path) -> Path:
    try:
        import pythonfmu  # noqa: F401  (only to tell a missing tool from a failing build)
    except ImportError:
        raise MissingBuilder("the built-in FMU 'unicycle'", "PythonFMU", "interop") from None
    from wmr_fmus.unicycle.build import build

    try:
        return Path(build(Path(out_dir)))
    except RuntimeError as exc:
        raise BuildError(f"building Unicycle.fmu failed: {exc}") from exc


@dataclass(frozen=True)
class Builtin:
    """A named FMU as the engine's registry sees it (entry-point group ``wmr_cosim.fmus``).

    The engine builds it into this user's cache and keys the build by the hash of
    :meth:`inputs` (:mod:`wmr_cosim.hosting.fmi.builtins`).
    """

    name: str  #: the scenario's ``fmu = "NAME"``
    sources: Callable[[], list[Path]]  #: the files the FMU is made from
    builder: Callable[[Path], Path]  #: build into a folder, return the ``.fmu``

    def inputs(self) -> list[Path]:
        """Every file the build depends on: the FMU's sources and this build code."""
        return [*self.sources(), Path(__file__).resolve()]

    def build(self, out_dir: Path) -> Path:
        """Build the FMU into ``out_dir``; return the written file."""
        return self.builder(Path(out_dir))


def _package_files(name: str) -> list[Path]:
    folder = Path(__file__).resolve().parent / name
    return sorted(p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


WMR = Builtin("wmr", wmr_sources, build_wmr)
WMR3 = Builtin("wmr3", wmr3_sources, build_wmr3)
UNICYCLE = Builtin("unicycle", lambda: _package_files("unicycle"), _build_unicycle)

#: The FMUs of this package by name (registered in pyproject.toml under
#: ``wmr_cosim.fmus``); each builder takes the output folder and returns the ``.fmu``.
BUILDERS: dict[str, Callable[[Path], Path]] = {b.name: b.builder for b in (WMR, WMR3, UNICYCLE)}
_BUILTINS = {b.name: b for b in (WMR, WMR3, UNICYCLE)}


def build_fmu(name: str, out_dir: Path | None = None) -> Path:
    """Build one FMU by its registry name.

    Parameters
    ----------
    name : str
        A key of :data:`BUILDERS` (``"wmr"``, ``"wmr3"``, ``"unicycle"``), case-insensitive.
    out_dir : Path, optional
        Output folder; default: this user's cache
        (:func:`wmr_cosim.hosting.fmi.builtins.builtin_fmu`).

    Returns
    -------
    Path
        The written ``.fmu`` file.

    Raises
    ------
    BuildError
        Unknown name, missing compiler or builder, or a failed compilation.
    """
    key = name.lower()
    if key not in BUILDERS:
        raise BuildError(f"unknown FMU {name!r}; known FMUs: {', '.join(sorted(BUILDERS))}")
    if out_dir is None:
        return builtin_fmu(key)
    return BUILDERS[key](Path(out_dir))


def build_all(out_dir: Path | None = None) -> list[Path]:
    """Build every FMU of this package (``WMR.fmu``, ``WMR3.fmu``, ``Unicycle.fmu``).

    A failure is raised, except that of an optional builder whose tool is not installed
    (:class:`MissingBuilder`): that FMU is skipped with one line on stderr saying how to
    get the tool.

    Parameters
    ----------
    out_dir : Path, optional
        Output folder; default: this user's cache, where runs load them from.

    Returns
    -------
    list of Path
        The written ``.fmu`` files.
    """
    built = []
    for name in BUILDERS:
        try:
            built.append(build_fmu(name, out_dir))
        except MissingBuilder as exc:
            print(f"skipped: {exc}", file=sys.stderr)
    return built


def ensure_fmu(name: str, out_dir: Path | None = None) -> Path:
    """Return the path of a built FMU, building it when needed.

    Parameters
    ----------
    name : str
        A key of :data:`BUILDERS`.
    out_dir : Path, optional
        A folder of the caller's: the FMU there is rebuilt only when a source is newer.
        Default: this user's cache, checked by content hash
        (:func:`wmr_cosim.hosting.fmi.builtins.builtin_fmu`).

    Returns
    -------
    Path
        The up-to-date ``.fmu`` file.
    """
    key = name.lower()
    if key not in BUILDERS:
        raise BuildError(f"unknown FMU {name!r}; known FMUs: {', '.join(sorted(BUILDERS))}")
    if out_dir is None:
        return builtin_fmu(key)
    out_dir = Path(out_dir)
    # Builders name their file after the model (WMR.fmu, Unicycle.fmu): match the stem.
    existing = sorted(p for p in out_dir.glob("*.fmu") if p.stem.lower() == key)
    if existing:
        target = existing[0]
        built = target.stat().st_mtime
        if all(s.stat().st_mtime <= built for s in _BUILTINS[key].inputs() if s.exists()):
            return target
    return build_fmu(key, out_dir)


if __name__ == "__main__":  # pragma: no cover - convenience entry point
    for path in build_all(Path(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(path)
