"""What an FMU's model description says, read without running any of its code.

:func:`read_fmu` checks the archive (:mod:`.archive`), parses ``modelDescription.xml``
with FMPy and returns an :class:`FmuInfo`: the interfaces the FMU offers, its variables
with their FMI types, value kinds on the signal bus and array shapes, which outputs
depend directly on which inputs (``ModelStructure``), its capability flags and its
``DefaultExperiment``. Every problem is an :class:`FmuFileError` naming the file and
what is wrong.

Value kinds (how a value travels on the bus and into ``signals.csv``):

========== ==================================== ==========================================
kind       FMI 2.0                              FMI 3.0
========== ==================================== ==========================================
real       Real                                 Float32, Float64
integer    Integer, Enumeration                 Int8 ... UInt64, Enumeration
boolean    Boolean                              Boolean
string     String                               String
binary     -                                    Binary (parameters only)
clock      -                                    Clock (not supported)
========== ==================================== ==========================================

Array variables (FMI 3.0 ``<Dimension>``) become one bus signal per element, named
``name[i]`` (1-based) or ``name[i,j]`` (row-major, the FMI 3.0 serialisation order).
"""

from __future__ import annotations

import itertools
import math
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr_cosim.hosting.fmi.archive import ArchiveError, check_archive
from wmr_cosim.hosting.fmi.platform import binary_folder, binary_path
from wmr_cosim.safe_zip import whole_from_env

__all__ = ["FmuFileError", "FmuInfo", "INTERFACES", "Variable", "element_names", "read_fmu"]

#: Interfaces by the scenario's name for them.
INTERFACES = {"co-simulation": "coSimulation", "model-exchange": "modelExchange",
              "scheduled-execution": "scheduledExecution"}

_KIND = {
    "Real": "real", "Float32": "real", "Float64": "real",
    "Integer": "integer", "Enumeration": "integer",
    "Int8": "integer", "UInt8": "integer", "Int16": "integer", "UInt16": "integer",
    "Int32": "integer", "UInt32": "integer", "Int64": "integer", "UInt64": "integer",
    "Boolean": "boolean", "String": "string", "Binary": "binary", "Clock": "clock",
}

#: Value range of each integer type (FMI 2 Integer and Enumeration are 32-bit, FMI 3
#: Enumeration is Int64).
INT_RANGE = {
    "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1),
    "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
    "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1),
    "Integer": (-2**31, 2**31 - 1),
}

_C_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: Largest number of elements of one array variable accepted (each is a bus signal).
MAX_ARRAY_ELEMENTS = 100_000


class FmuFileError(ValueError):
    """The file is not an FMU this master can run; the message names file and problem."""


@dataclass(frozen=True)
class Variable:
    """One model variable (scalar or array).

    Attributes
    ----------
    name : str
        The FMU's name for it.
    vr : int
        Value reference.
    fmi_type : str
        ``Real``, ``Integer``, ... (FMI 2) or ``Float64``, ``Int8``, ... (FMI 3).
    kind : str
        Bus kind: ``real``, ``integer``, ``boolean``, ``string``, ``binary`` or ``clock``.
    causality, variability : str
    initial : str or None
    start : str or None
        The start value as the model description writes it (space-separated for arrays).
    shape : tuple of int
        ``()`` for a scalar; an array's extents with structural parameters at their start
        values (or the values a scenario sets, see :meth:`FmuInfo.resolve_shapes`).
    dimension_vrs : tuple of int or None
        For each dimension: the value reference of the structural parameter giving its
        extent, or None for a fixed extent.
    description : str
    enumeration : dict of str to int
        An enumeration's items (name -> value).
    int_range : (int, int) or None
        ``(min, max)`` of an integer type, None for the other kinds.
    """

    name: str
    vr: int
    fmi_type: str
    kind: str
    causality: str
    variability: str
    initial: str | None = None
    start: str | None = None
    shape: tuple[int, ...] = ()
    dimension_vrs: tuple[int | None, ...] = ()
    description: str = ""
    enumeration: dict[str, int] = field(default_factory=dict)
    int_range: tuple[int, int] | None = None

    @property
    def size(self) -> int:
        """Number of values (1 for a scalar)."""
        return math.prod(self.shape) if self.shape else 1

    @property
    def elements(self) -> list[str]:
        """Element names: ``[name]``, or ``name[1]``, ``name[1,2]``, ... row-major."""
        return element_names(self.name, self.shape)


def element_names(name: str, shape: tuple[int, ...]) -> list[str]:
    """``[name]`` for a scalar; ``name[i]`` / ``name[i,j,...]`` (1-based, row-major)."""
    if not shape:
        return [name]
    return [f"{name}[{','.join(str(i + 1) for i in idx)}]"
            for idx in itertools.product(*(range(n) for n in shape))]


@dataclass
class FmuInfo:
    """An FMU's model description, checked; see the module docstring.

    Attributes
    ----------
    path : Path
    md : fmpy.model_description.ModelDescription
        FMPy's parse (for the few details not lifted here).
    fmi_version : int
        2 or 3.
    variables : dict of str to Variable
        By name, in model-description order.
    depends : dict of str to tuple of str
        Output name -> the input names it depends on directly (all inputs when the
        model description does not say).
    members : list of str
        Names in the archive.
    """

    path: Path
    md: Any
    fmi_version: int
    variables: dict[str, Variable]
    depends: dict[str, tuple[str, ...]]
    members: list[str]

    @property
    def name(self) -> str:
        """The FMU's file name, for messages."""
        return self.path.name

    @property
    def token(self) -> str:
        """GUID (FMI 2) or instantiation token (FMI 3)."""
        return self.md.guid

    def interfaces(self) -> list[str]:
        """The interfaces offered, by the scenario's names for them."""
        return [k for k, attr in INTERFACES.items() if getattr(self.md, attr) is not None]

    def interface(self, kind: str):
        """FMPy's description of interface ``kind`` (``co-simulation`` ...), or None."""
        return getattr(self.md, INTERFACES[kind])

    def choose_interface(self, requested: str | None) -> str:
        """The interface to run: ``requested``, or co-simulation when offered, else model
        exchange.

        Raises
        ------
        FmuFileError
            When the requested interface is absent, or the FMU offers neither
            co-simulation nor model exchange (e.g. Scheduled Execution only).
        """
        offered = self.interfaces()
        if requested is not None:
            if requested not in offered:
                raise FmuFileError(f"{self.name} does not offer {requested} (it offers "
                                   f"{', '.join(offered) or 'no interface'})")
            return requested
        for kind in ("co-simulation", "model-exchange"):
            if kind in offered:
                return kind
        if offered == ["scheduled-execution"]:
            raise FmuFileError(f"{self.name} offers only the Scheduled Execution interface, "
                               "which this master does not run; it runs co-simulation and "
                               "model-exchange FMUs")
        raise FmuFileError(f"{self.name} offers no interface this master runs "
                           f"(co-simulation or model exchange); found {offered or 'none'}")

    def model_identifier(self, kind: str) -> str:
        """The model identifier of interface ``kind``."""
        return self.interface(kind).modelIdentifier

    def flag(self, kind: str, name: str, default: Any = False) -> Any:
        """A capability attribute of interface ``kind`` (``canGetAndSetFMUstate``, ...);
        FMI 3 spells some with ``State``, and both spellings are looked up."""
        itf = self.interface(kind)
        for n in (name, name.replace("FMUstate", "FMUState"), name.replace("FMUState",
                                                                             "FMUstate")):
            if hasattr(itf, n):
                return getattr(itf, n)
        return default

    def default_experiment(self) -> dict[str, float]:
        """``DefaultExperiment`` as ``{start, stop, step, tolerance}`` (only those given, s)."""
        de = self.md.defaultExperiment
        out: dict[str, float] = {}
        if de is None:
            return out
        for key, attr in (("start", "startTime"), ("stop", "stopTime"), ("step", "stepSize"),
                          ("tolerance", "tolerance")):
            raw = getattr(de, attr, None)
            if raw is None:
                continue
            try:
                value = float(raw)
            except (TypeError, ValueError):
                raise FmuFileError(f"{self.name}: DefaultExperiment {attr}={raw!r} is not a "
                                   "number") from None
            if math.isfinite(value):
                out[key] = value
        return out

    def by_vr(self) -> dict[int, Variable]:
        """Variables by value reference (the first of aliases sharing one)."""
        out: dict[int, Variable] = {}
        for v in self.variables.values():
            out.setdefault(v.vr, v)
        return out

    def resolve_shapes(self, structural: dict[str, int]) -> FmuInfo:
        """A copy whose arrays take their extents from structural parameter values.

        Parameters
        ----------
        structural : dict of str to int
            Structural parameter name -> value a scenario sets.
        """
        if not structural:
            return self
        values = self.by_vr()
        new = {}
        for name, v in self.variables.items():
            if v.dimension_vrs and any(d is not None for d in v.dimension_vrs):
                shape = []
                for extent, dvr in zip(v.shape, v.dimension_vrs):
                    if dvr is not None and values[dvr].name in structural:
                        extent = int(structural[values[dvr].name])
                    shape.append(extent)
                v = _replace(v, shape=tuple(shape))
            new[name] = v
        return FmuInfo(self.path, self.md, self.fmi_version, new, self.depends, self.members)


def _replace(v: Variable, **changes) -> Variable:
    from dataclasses import replace

    return replace(v, **changes)


def _start_int(raw: Any) -> int | None:
    try:
        value = float(str(raw).split()[0])
    except (TypeError, ValueError, IndexError):
        return None
    return int(value) if value.is_integer() else None


_READ: dict[tuple, FmuInfo] = {}
_READ_LOCK = threading.Lock()
_READ_KEEP = 64  # files remembered; a system rarely holds more distinct FMU files


def read_fmu(path: Path | str, limit_bytes: int | None = None) -> FmuInfo:
    """Check an FMU file and read its model description, once per file.

    The result is remembered by the file's resolved path, size and modification time (and
    the limit), so a hundred instances of one FMU cost one check and one parse, and a
    rebuilt file is read anew. The returned object is shared: treat it as read-only
    (:meth:`FmuInfo.resolve_shapes` returns a new one).

    Parameters
    ----------
    path : Path or str
        The ``.fmu`` file.
    limit_bytes : int, optional
        Extraction size limit for the archive check (:func:`.archive.check_archive`).

    Returns
    -------
    FmuInfo

    Raises
    ------
    FmuFileError
        Not an FMU, an unsafe or oversized archive, an unreadable model description, a
        model identifier that is not a C identifier, array dimensions that cannot be
        resolved.
    """
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_size, st.st_mtime_ns, limit_bytes)
    except OSError:
        key = None  # check_archive names what is wrong with the file
    with _READ_LOCK:
        found = _READ.get(key) if key is not None else None
    if found is not None:
        return found
    info = _read_fmu(path, limit_bytes)
    if key is not None:
        with _READ_LOCK:
            if len(_READ) >= _READ_KEEP:
                _READ.pop(next(iter(_READ)))
            _READ[key] = info
    return info


#: The most variables a model description may declare unless the user says more.
MAX_VARIABLES = 100_000
#: Environment variable that raises (or lowers) :data:`MAX_VARIABLES`.
VARIABLES_ENV = "WMR_COSIM_MAX_FMU_VARIABLES"


#: The elements that declare a model variable: FMI 2.0's, and FMI 3.0's (whose type
#: definitions are named ``...Type``, so these tags mean variables only).
_VARIABLE_TAGS = {2: ("ScalarVariable",),
                  3: ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                      "UInt32", "Int64", "UInt64", "Boolean", "String", "Binary", "Clock",
                      "Enumeration")}


def count_variables(path: Path, limit: int) -> int:
    """The number of model variables ``path``'s ``modelDescription.xml`` declares,
    counted by a streaming parse that keeps no element, and stopped past ``limit``.

    Raises
    ------
    FmuFileError
        When there are more than ``limit`` (the message names the limit and
        :data:`VARIABLES_ENV`), or the XML cannot be read.
    """
    import zipfile

    from lxml import etree

    count = 0
    try:
        with zipfile.ZipFile(path) as zf:
            with zf.open("modelDescription.xml") as f:
                head = f.read(4096).decode("utf-8", "replace")
            m = re.search(r'fmiVersion\s*=\s*["\'](\d)', head)
            tags = _VARIABLE_TAGS.get(int(m.group(1)) if m else 2, _VARIABLE_TAGS[2])
            with zf.open("modelDescription.xml") as f:
                for _, el in etree.iterparse(f, events=("end",), tag=tags,
                                             resolve_entities=False, no_network=True,
                                             load_dtd=False):
                    count += 1
                    if count > limit:
                        raise FmuFileError(
                            f"{path.name} declares more than {limit} model variables; "
                            f"reading them would take minutes and gigabytes. If you trust "
                            f"this FMU, raise the limit with the environment variable "
                            f"{VARIABLES_ENV}")
                    # keep no element: memory stays flat however many there are
                    el.clear()
                    parent = el.getparent()
                    while parent is not None and el.getprevious() is not None:
                        del parent[0]
    except (KeyError, OSError, zipfile.BadZipFile, etree.XMLSyntaxError) as exc:
        raise FmuFileError(f"{str(path)!r}: cannot read modelDescription.xml ({exc})") \
            from None
    return count


def _read_fmu(path: Path, limit_bytes: int | None) -> FmuInfo:
    try:
        members = check_archive(path, limit_bytes)
        max_variables = whole_from_env(VARIABLES_ENV, MAX_VARIABLES, "model variables")
    except ArchiveError as exc:
        raise FmuFileError(str(exc)) from None
    count_variables(path, max_variables)
    from fmpy import read_model_description

    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # FMPy raises bare Exceptions for broken descriptions
        raise FmuFileError(f"{str(path)!r}: cannot read modelDescription.xml ({exc})") \
            from None
    try:
        version = int(str(md.fmiVersion).split(".")[0])
    except ValueError:
        version = 0
    if version not in (2, 3):
        raise FmuFileError(f"{path.name} is an FMI {md.fmiVersion} FMU; this master runs "
                           "FMI 2.0 and FMI 3.0")
    for attr in INTERFACES.values():
        itf = getattr(md, attr)
        if itf is None:
            continue
        ident = itf.modelIdentifier or ""
        if not _C_IDENTIFIER.fullmatch(ident):
            # The identifier names the shared library: a path in it would load a library
            # from anywhere on the host.
            raise FmuFileError(f"{path.name}: modelIdentifier {ident!r} is not a C "
                               "identifier (letters, digits and underscores, not starting "
                               "with a digit); refused, since it names the library to load")
    variables: dict[str, Variable] = {}
    by_vr_start: dict[int, Any] = {}
    for v in md.modelVariables:
        by_vr_start.setdefault(v.valueReference, v)
    for v in md.modelVariables:
        kind = _KIND.get(v.type)
        if kind is None:
            raise FmuFileError(f"{path.name}: variable {v.name!r} has the unknown type "
                               f"{v.type!r}")
        shape, dvrs = [], []
        for d in getattr(v, "dimensions", None) or []:
            if d.start is not None and str(d.start) != "":
                extent = _start_int(d.start)
                dvrs.append(None)
            else:
                ref = by_vr_start.get(d.valueReference)
                extent = _start_int(ref.start) if ref is not None else None
                dvrs.append(d.valueReference)
            if extent is None or extent < 0:
                raise FmuFileError(f"{path.name}: array variable {v.name!r} has a dimension "
                                   "whose extent is not a whole number >= 0")
            shape.append(extent)
        if math.prod(shape) > MAX_ARRAY_ELEMENTS:
            raise FmuFileError(f"{path.name}: array variable {v.name!r} has "
                               f"{math.prod(shape)} elements; at most {MAX_ARRAY_ELEMENTS} "
                               "are supported")
        enum = {}
        if v.type == "Enumeration" and v.declaredType is not None:
            enum = {it.name: int(it.value) for it in (v.declaredType.items or [])
                    if it.value is not None}
        if v.type == "Enumeration":
            int_range = INT_RANGE["Int32"] if version == 2 else INT_RANGE["Int64"]
        else:
            int_range = INT_RANGE.get(v.type)
        if v.name in variables:
            raise FmuFileError(f"{path.name}: two variables are named {v.name!r}")
        variables[v.name] = Variable(
            name=v.name, vr=int(v.valueReference), fmi_type=v.type, kind=kind,
            causality=v.causality or "local", variability=v.variability or "continuous",
            initial=v.initial, start=None if v.start is None else str(v.start),
            shape=tuple(shape), dimension_vrs=tuple(dvrs),
            description=v.description or "", enumeration=enum, int_range=int_range)
    inputs = {n for n, v in variables.items() if v.causality == "input"}
    depends: dict[str, tuple[str, ...]] = {}
    listed = {u.variable.name: u for u in md.outputs if u.variable is not None}
    for name, v in variables.items():
        if v.causality != "output":
            continue
        u = listed.get(name)
        if u is None or u.dependencies is None:
            depends[name] = tuple(sorted(inputs))  # not stated: may depend on every input
        else:
            depends[name] = tuple(d.name for d in u.dependencies if d.name in inputs)
    return FmuInfo(path=path, md=md, fmi_version=version, variables=variables,
                   depends=depends, members=members)


def check_binary(info: FmuInfo, kind: str) -> str:
    """The archive member of the shared library interface ``kind`` loads here.

    Raises
    ------
    FmuFileError
        When the archive has no binary for this platform (naming the ones it has).
    """
    ident = info.model_identifier(kind)
    lib = binary_path(info.fmi_version, ident)
    if lib in info.members:
        return lib
    folder = binary_folder(info.fmi_version)
    found = sorted({n.split("/")[1] for n in info.members
                    if n.startswith("binaries/") and n.count("/") >= 2})
    hint = ""
    if info.fmi_version == 3 and "linux64" in found:
        hint = f" (FMI 3.0 names the folder by platform tuple, {folder}, not linux64)"
    raise FmuFileError(f"{info.name} has no binary for this platform (expected {lib}; it has "
                       f"binaries for {found or 'no platform'}){hint}")
