"""Build the kit's small C test FMUs (see ``README.md`` next to this file).

Each FMU is one shared library linked from:

* ``c/kit.c``: logging, the state-machine check, variable access, FMU states;
* ``c/fmi2.c`` or ``c/fmi3.c``: every function of the FMI 2.0 / 3.0 API, written once;
* ``models/<model>.c``: the model (its data, a table of its variables and a few hooks);
* ``c/identity.c``: the model identifier and GUID / instantiation token, read from the model
  description and passed to the compiler, so that the binary and the XML cannot disagree;

packed with its hand-written ``descriptions/<name>.xml`` as ``modelDescription.xml``. The
version-neutral ``kit.c`` and the FMI glue are compiled once per FMI version into object files
kept in ``<out_dir>/.kit-objects``; only the model and its identity are compiled per FMU.

Usage: ``build("Loop2", out_dir)`` returns ``out_dir / "Loop2.fmu"``; in the tests, the
session fixture ``test_fmu("Loop2")`` (``tests/conftest.py``) does it once per session.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["NAMES", "KitBuildError", "build", "build_all", "fmi_version", "sources"]

HERE = Path(__file__).resolve().parent
C_DIR = HERE / "c"
MODEL_DIR = HERE / "models"
DESCRIPTION_DIR = HERE / "descriptions"


@dataclass(frozen=True)
class _Spec:
    fmi: int  #: FMI major version: 2 or 3
    model: str  #: the C file in ``models/`` (a few are shared by the FMI 2 and 3 variants)


_SPECS: dict[str, _Spec] = {
    # FMI 2.0
    "Types2": _Spec(2, "types2.c"),
    "Feedthrough2": _Spec(2, "feedthrough2.c"),
    "Loop2": _Spec(2, "loop2.c"),
    "Stop2": _Spec(2, "stop.c"),
    "Faults2": _Spec(2, "faults.c"),
    "NullInstance2": _Spec(2, "null_instance2.c"),
    "Once2": _Spec(2, "once2.c"),
    "FixedStep2": _Spec(2, "fixed_step2.c"),
    "Experiment2": _Spec(2, "experiment2.c"),
    "Names2": _Spec(2, "names2.c"),
    "BouncingBall2": _Spec(2, "bouncing_ball.c"),
    "Stiff2": _Spec(2, "stiff2.c"),
    "TimeEvents2": _Spec(2, "time_events2.c"),
    "Integrator2": _Spec(2, "integrator2.c"),
    "Overlap2": _Spec(2, "overlap2.c"),
    # FMI 3.0
    "Types3": _Spec(3, "types3.c"),
    "Arrays3": _Spec(3, "arrays3.c"),
    "Stop3": _Spec(3, "stop.c"),
    "Faults3": _Spec(3, "faults.c"),
    "Scheduled3": _Spec(3, "scheduled3.c"),
    "BouncingBall3": _Spec(3, "bouncing_ball.c"),
    "Clocked3": _Spec(3, "clocked3.c"),
}

#: Every FMU of the kit, by name (= model identifier = file name without ``.fmu``).
NAMES: tuple[str, ...] = tuple(_SPECS)

_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra")


class KitBuildError(RuntimeError):
    """A test FMU could not be built (unknown name, no compiler, compile error)."""


def _spec(name: str) -> _Spec:
    try:
        return _SPECS[name]
    except KeyError:
        raise KitBuildError(f"unknown test FMU {name!r}; the kit has: {', '.join(NAMES)}") \
            from None


def fmi_version(name: str) -> int:
    """The FMI major version (2 or 3) of the test FMU ``name``."""
    return _spec(name).fmi


def _glue_sources(fmi: int) -> list[Path]:
    return [C_DIR / "kit.c", C_DIR / f"fmi{fmi}.c"]


def _common_inputs() -> list[Path]:
    return [C_DIR / "kit.h", Path(__file__).resolve()]


def sources(name: str) -> list[Path]:
    """The files ``name`` is built from (a change to any of them triggers a rebuild)."""
    spec = _spec(name)
    return [*_common_inputs(), *_glue_sources(spec.fmi), C_DIR / "identity.c",
            MODEL_DIR / spec.model, DESCRIPTION_DIR / f"{name}.xml"]


def _newer_than(target: Path, inputs: list[Path]) -> bool:
    """True if ``target`` exists and is not older than any of ``inputs``."""
    newest = max(p.stat().st_mtime for p in inputs)
    return target.is_file() and target.stat().st_mtime >= newest


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def _binary_folder(fmi: int) -> str:
    import fmpy

    # FMI 2 names binary folders by platform ("linux64"), FMI 3 by tuple ("x86_64-linux")
    return fmpy.platform if fmi == 2 else fmpy.platform_tuple


def _compiler() -> list[str]:
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise KitBuildError("no C compiler: install gcc or set CC")
    return cc.split()


def _identity(description: Path, fmi: int) -> tuple[str, str]:
    """``(model identifier, token)`` from a model description."""
    root = ET.parse(description).getroot()
    token = root.get("guid" if fmi == 2 else "instantiationToken")
    identifiers = {e.get("modelIdentifier") for e in root
                   if e.tag in ("ModelExchange", "CoSimulation", "ScheduledExecution")}
    if not token or len(identifiers) != 1:
        raise KitBuildError(f"{description}: need a token and exactly one modelIdentifier")
    return identifiers.pop(), token


def _run(name: str, cmd: list[str]) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise KitBuildError(f"could not run the C compiler for {name}: {exc}") from exc
    if proc.returncode != 0:
        raise KitBuildError(f"compiling {name} failed:\n  {' '.join(cmd)}\n{proc.stderr}")


def _includes() -> list[str]:
    return ["-I", str(_fmi_headers()), "-I", str(C_DIR)]


def _glue_objects(fmi: int, out_dir: Path) -> list[Path]:
    """``kit.o`` and ``fmi<fmi>.o``, compiled once per FMI version into ``out_dir``."""
    obj_dir = out_dir / ".kit-objects" / f"fmi{fmi}"
    obj_dir.mkdir(parents=True, exist_ok=True)
    objects = []
    for src in _glue_sources(fmi):
        obj = obj_dir / f"{src.stem}.o"
        if not _newer_than(obj, [src, *_common_inputs()]):
            fd, partial = tempfile.mkstemp(prefix=f".{src.stem}-", suffix=".o.part", dir=obj_dir)
            os.close(fd)
            try:
                _run(f"{src.name} (FMI {fmi})", [*_compiler(), *_CFLAGS, f"-DKIT_FMI_VERSION={fmi}",
                                                 *_includes(), "-c", str(src), "-o", partial])
                os.replace(partial, obj)  # concurrent builders never see a partial object
            except BaseException:
                Path(partial).unlink(missing_ok=True)
                raise
        objects.append(obj)
    return objects


def _link(name: str, spec: _Spec, identifier: str, token: str, out_dir: Path,
          so_path: Path) -> None:
    cmd = [
        *_compiler(), *_CFLAGS, "-shared",
        f"-DKIT_FMI_VERSION={spec.fmi}",
        f'-DKIT_MODEL_IDENTIFIER="{identifier}"',
        f'-DKIT_TOKEN="{token}"',
        *_includes(),
        str(C_DIR / "identity.c"), str(MODEL_DIR / spec.model),
        *(str(o) for o in _glue_objects(spec.fmi, out_dir)),
        "-o", str(so_path), "-lm",
    ]
    _run(name, cmd)


def build(name: str, out_dir: Path) -> Path:
    """Compile the test FMU ``name`` and pack ``<out_dir>/<name>.fmu``; returns its path.

    The FMU is rebuilt only when one of :func:`sources` is newer than an existing file. It is
    written to a temporary file in ``out_dir`` and renamed, so that a concurrent reader (another
    test process) never sees a half-written zip.
    """
    spec = _spec(name)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{name}.fmu"
    if _newer_than(target, sources(name)):
        return target
    description = DESCRIPTION_DIR / f"{name}.xml"
    identifier, token = _identity(description, spec.fmi)
    if identifier != name:
        raise KitBuildError(f"{description}: modelIdentifier {identifier!r} is not {name!r}")
    with tempfile.TemporaryDirectory(prefix=f"testfmu-{name}-") as tmp:
        so_path = Path(tmp) / f"{name}.so"
        _link(name, spec, identifier, token, out_dir, so_path)
        fd, partial = tempfile.mkstemp(prefix=f".{name}-", suffix=".fmu.part", dir=out_dir)
        os.close(fd)
        try:
            with zipfile.ZipFile(partial, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                zf.write(description, "modelDescription.xml")
                zf.write(so_path, f"binaries/{_binary_folder(spec.fmi)}/{name}.so")
            os.replace(partial, target)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    return target


def build_all(out_dir: Path) -> dict[str, Path]:
    """Build every FMU of the kit into ``out_dir``: ``{name: path}``."""
    return {name: build(name, out_dir) for name in NAMES}
