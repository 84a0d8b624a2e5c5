"""Scenario files: TOML parsing, ``--set`` overrides and the schema check.

A scenario is data (parsed with :mod:`tomllib`, never evaluated). Its schema::

    name = "paper_case1"              # optional, default: the file name without .toml
    description = "..."               # optional

    [simulation]
    stop_time = 60.0                  # s, > start_time, a multiple of base_step
    base_step = 0.02                  # s, > 0: the master's tick and the CSV's time step
    start_time = 0.0                  # s, optional
    algorithm = "gauss-seidel"        # or "jacobi"; see orchestrator.master
    settle_time = 10.0                # s, optional: metrics use t >= settle_time
    order = ["reference", "controller", "plant"]   # optional exchange order
    loops = "iterate"                 # algebraic loops: "iterate", "delay" or "error"
    loop_tolerance = 1e-10            # iteration stops when every loop signal changes
    loop_max_iterations = 100         #   by less than tol * (1 + |value|)
    loop_relaxation = 1.0             # new = old + w (computed - old), 0 < w <= 1
    workers = "auto"                  # threads stepping co-simulation FMUs within a
                                      # tick, and components in processes of their own
                                      # stepping at once (1: one after the other)
    step_control = { rtol = 1e-3 }    # optional: error-controlled communication steps

    [shared]                          # optional: stated once, given to every Python
    trajectory = { kind = "circle" }  # component whose constructor takes that name

    [limits]                          # optional
    fmu_extract_mb = 1024             # largest uncompressed size of an FMU

    [metrics]                         # optional: which components the metrics read
    plant = "plant"
    reference = "reference"
    controller = "controller"
    u_limit = 12.0                    # V, for the saturation metric
    windows = { onset = 5.0 }         # further metric windows from these times

    [components.plant]
    fmu = "wmr"                       # a built-in FMU name or a path to any .fmu
    step = 0.02                       # s, an integer multiple of base_step
    parameters = { m_c = 36.0 }       # set before initialisation mode
    map = { x = "pos_x" }             # optional: our name = the FMU's variable name
    record = ["x", "y"]               # optional: outputs to record (default: all)
    retries = 2                       # optional, FMUs: retry a failed step from the saved
                                      # FMU state in 2, then 4 sub-steps
    interface = "co-simulation"       # optional: or "model-exchange"
    rtol = 1e-6                       # optional: relative tolerance given to the FMU

    [components.controller]
    type = "components.nmpc:NMPCController"   # "module:Class" of a Python component
    step = 0.1
    parameters = { Np = 5 }           # passed as keyword arguments
    isolation = "process"             # optional: a process of its own (steps in parallel)

Where the scenario gives no ``stop_time``, ``base_step`` or a component ``step``, the
first FMU's ``DefaultExperiment`` (stop time, step size) does; a component's step then
defaults to the base step.

    connections = [["plant.x", "controller.x"], ...]   # [from output, to input]
    # (top-level keys stand before the first [table]; or write, anywhere,
    #  [[connections]]
    #  from = "plant.x"
    #  to = "controller.x")

This module checks everything that can be checked without loading components; the
variables themselves are checked when the components are built
(``orchestrator.system.build_system``), still before the first step. Every problem
raises :class:`ScenarioError` naming the file, the dotted key and what is expected.
"""

from __future__ import annotations

import copy
import json
import math
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

__all__ = ["ComponentSpec", "LoopSettings", "SCENARIO_GROUP", "Scenario", "ScenarioEvent",
           "StepControl",
           "apply_overrides",
           "find_scenario", "load_scenario", "parse_scenario", "shipped_scenarios"]

#: Entry-point group of the packages whose scenario folders ``run NAME`` searches.
SCENARIO_GROUP = "wmr_cosim.scenarios"

TOP_KEYS = {"name", "description", "simulation", "components", "connections", "metrics",
            "shared", "limits", "events"}
SIMULATION_KEYS = {"stop_time", "base_step", "start_time", "algorithm", "settle_time", "order",
                   "loops", "loop_tolerance", "loop_max_iterations", "loop_relaxation",
                   "step_control", "workers"}
STEP_CONTROL_KEYS = {"rtol", "atol", "max_depth"}
COMPONENT_KEYS = {"fmu", "type", "step", "parameters", "map", "record", "retries",
                  "interface", "rtol", "atol", "isolation", "timeout_s", "thread_safe"}
ISOLATIONS = ("none", "process")
LIMIT_KEYS = {"fmu_extract_mb", "max_csv_mb", "max_memory_mb"}
LOOP_MODES = ("iterate", "delay", "error")
INTERFACES = ("co-simulation", "model-exchange")
MAX_RETRIES = 10
METRIC_KEYS = {"plant", "reference", "controller", "u_limit", "windows"}
METRIC_ROLES = ("plant", "reference", "controller")
ALGORITHMS = ("gauss-seidel", "jacobi")
# Steps must be integer multiples of the base step up to this relative slack, because
# decimal step sizes such as 0.1 / 0.02 are not exact in binary floating point.
TICK_TOLERANCE = 1e-9
# A run longer than this many base steps is refused as a typo (1e9 steps of 0.02 s are
# 231 days of simulated time); without a bound, base_step = 1e-300 would "run" forever.
MAX_TICKS = 10**9
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def dotted(prefix: str, key: Any) -> str:
    """``prefix.key`` for messages, with ``key`` quoted as TOML writes it when it is not a
    bare key, so that a key holding a newline or a dot still gives a one-line message."""
    k = str(key)
    if not _BARE_KEY.match(k):
        k = json.dumps(k, ensure_ascii=False)
    return f"{prefix}.{k}" if prefix else k


@dataclass
class ComponentSpec:
    """One ``[components.NAME]`` table after the schema check.

    Attributes
    ----------
    name : str
    kind : str
        ``"fmu"`` or ``"python"``.
    target : str
        The FMU name or path (``fmu``), or the ``module:Class`` path (``type``).
    step : float
        Communication step (s).
    ticks : int
        ``step`` in base steps (>= 1).
    parameters : dict
    map : dict[str, str]
        Our variable name -> the component's own name.
    record : list[str] or None
        Outputs to record, None for all.
    retries : int
        FMUs only: how often a failed step is retried from the FMU state saved before
        it, each time in twice as many equal sub-steps (0: a failed step stops the run).
    interface : str or None
        FMUs only: ``co-simulation`` or ``model-exchange`` (None: co-simulation when
        offered).
    rtol, atol : float or None
        FMUs only: relative and absolute tolerance (model exchange integration; the
        relative one is also passed to the FMU's experiment set-up).
    isolation : str or None
        ``"process"`` (a child process of its own: a crash, exit or hang costs the run,
        not the tool; Python components in processes also step in parallel) or
        ``"none"`` (this process). None: the default, ``"none"`` for Python components,
        the built-in FMUs and model-exchange FMUs, ``"process"`` for co-simulation FMU
        files named by path.
    timeout_s : float or None
        The longest wall time of one step (s); needs process isolation.
    thread_safe : bool or None
        FMUs only: instances of this FMU file may step on several threads at once
        (None: only the project's own FMUs are known to be reentrant).
    """

    name: str
    kind: str
    target: str
    step: float
    ticks: int
    parameters: dict[str, Any] = field(default_factory=dict)
    map: dict[str, str] = field(default_factory=dict)
    record: list[str] | None = None
    retries: int = 0
    interface: str | None = None
    rtol: float | None = None
    atol: float | None = None
    isolation: str | None = None
    timeout_s: float | None = None
    thread_safe: bool | None = None


@dataclass(frozen=True)
class ScenarioEvent:
    """``[[events]]``: at ``time`` (s; tick ``tick``), set values by ``component.name``:
    an FMU's tunable parameter or unconnected input, a Python component's parameter
    (through its ``set_parameters(dict)``). Applied before the components run at that
    instant, as libcosim's scenario files do."""

    time: float
    tick: int
    values: dict[str, Any]
    index: int


@dataclass(frozen=True)
class StepControl:
    """Error-controlled communication steps of the co-simulation FMUs (see
    :mod:`orchestrator.master`): a step whose coupling error estimate exceeds
    ``atol + rtol * |value|`` is redone from the saved FMU states as two half steps, at
    most ``max_depth`` halvings deep."""

    rtol: float = 1e-3
    atol: float = 1e-6
    max_depth: int = 6


@dataclass(frozen=True)
class LoopSettings:
    """How algebraic loops are handled (see :mod:`orchestrator.master`)."""

    mode: str = "iterate"
    tolerance: float = 1e-10
    max_iterations: int = 100
    relaxation: float = 1.0


@dataclass
class Scenario:
    """A checked scenario.

    Attributes
    ----------
    name : str
    source : str
        The file it came from (for messages and for resolving relative FMU paths).
    start_time, stop_time, base_step : float
        Seconds.
    n_ticks : int
        Number of base steps from start to stop.
    algorithm : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    settle_time : float
        Metrics use samples with ``t >= settle_time`` (s).
    order : list[str]
        Exchange order of the components.
    components : dict[str, ComponentSpec]
    connections : list[tuple[str, str, str, str]]
        ``(from_component, from_variable, to_component, to_variable)``.
    metrics : dict[str, str]
        Roles ``plant``, ``reference``, ``controller`` -> component names.
    metric_windows : dict[str, float]
        Further metric windows: name -> start time (s).
    u_limit : float or None
        Voltage bound (V) for the saturation metric.
    loops : LoopSettings
    step_control : StepControl or None
        Error-controlled communication steps, or None (fixed steps).
    events : list of ScenarioEvent
        Values set at given times (``[[events]]``), in time order.
    workers : int or None
        Threads that step co-simulation FMUs within a tick, and how many Python
        components in processes of their own step at the same time (None: chosen from
        the cores and the number of FMUs; 1: one after the other).
    shared : dict
        Values given to every Python component whose constructor takes that name.
    extract_limit_bytes : int or None
        Largest uncompressed size of an FMU (None: the default).
    limits : dict of str to float
        The ``[limits]`` table (MB): ``max_csv_mb``, ``max_memory_mb``.
    data : dict
        The raw TOML data after overrides, for writing next to the results.
    """

    name: str
    source: str
    start_time: float
    stop_time: float
    base_step: float
    n_ticks: int
    algorithm: str
    settle_time: float
    order: list[str]
    components: dict[str, ComponentSpec]
    connections: list[tuple[str, str, str, str]]
    metrics: dict[str, str]
    data: dict[str, Any]
    metric_windows: dict[str, float] = field(default_factory=dict)
    u_limit: float | None = None
    loops: LoopSettings = field(default_factory=LoopSettings)
    step_control: StepControl | None = None
    events: list[ScenarioEvent] = field(default_factory=list)
    workers: int | None = None
    shared: dict[str, Any] = field(default_factory=dict)
    extract_limit_bytes: int | None = None
    limits: dict[str, float] = field(default_factory=dict)

    @property
    def base_dir(self) -> Path:
        """Folder that relative paths in the scenario are resolved against."""
        p = Path(self.source)
        return p.parent if p.suffix else Path.cwd()


def shipped_scenarios() -> dict[str, Path]:
    """Scenarios that installed packages ship: name (file stem) -> file.

    Each entry point of :data:`SCENARIO_GROUP` names a package whose ``*.toml`` files
    are scenarios (``wmr_experiments.scenarios``: the paper's and the studies' ones).
    """
    from importlib import metadata, resources

    found: dict[str, Path] = {}
    for ep in metadata.entry_points(group=SCENARIO_GROUP):
        try:
            folder = resources.files(ep.value)
        except (ImportError, TypeError):  # a broken registration: its scenarios are absent
            continue
        for item in folder.iterdir():
            if item.name.endswith(".toml"):
                found.setdefault(item.name[:-5], Path(str(item)))
    return found


def find_scenario(target: str | Path) -> Path:
    """The scenario file ``target`` names: a path, or else a shipped scenario's name.

    ``paper_case1`` (or ``paper_case1.toml``) finds the file an installed package ships
    when no such file exists here, so ``wmr-cosim run paper_case1`` works from any folder.
    """
    path = Path(target)
    if path.exists() or len(path.parts) != 1:
        return path
    name = path.name[:-5] if path.name.endswith(".toml") else path.name
    return shipped_scenarios().get(name, path)


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override and check a scenario file.

    Parameters
    ----------
    path : str or Path
        The TOML file, or the name of a shipped scenario (:func:`find_scenario`).
    overrides : list of str, optional
        ``"dotted.key=value"`` strings as given to ``--set``; a value is read as TOML
        (``40``, ``true``, ``[1, 2]``, ``"text"``) and otherwise taken as a bare string.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        On any problem, naming the file, the key and what is expected.
    """
    path = find_scenario(path)
    source = str(path)
    if not path.exists():
        known = sorted(shipped_scenarios())
        raise ScenarioError(source, "", "no such scenario file (nor a shipped scenario of "
                            f"that name; shipped: {', '.join(known) or 'none'})")
    if path.suffix.lower() == ".ssp":
        # An SSP 1.0 archive: orchestrator.ssp turns it into scenario data.
        from .ssp import read_ssp

        return parse_scenario(apply_overrides(read_ssp(path), overrides or []), source)
    if not path.is_file():
        raise ScenarioError(source, "", "is not a file; expected a TOML scenario file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, "", f"cannot be read as UTF-8 text ({exc})") from None
    # A UTF-8 byte-order mark (some editors write one) is not TOML; it carries nothing.
    text = text.removeprefix("\ufeff")
    if not text.strip():
        raise ScenarioError(source, "", "is empty; expected a TOML scenario with "
                            "[simulation] and [components.*] tables")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"is not valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(source, "", "nests tables or arrays too deeply to be read; "
                            "expected a scenario a few levels deep") from None
    depth = _nesting(data)
    if depth > MAX_NESTING:  # dotted table headers nest without recursion in the parser
        raise ScenarioError(source, "", f"nests tables or arrays more than {MAX_NESTING} "
                            "levels deep; expected a scenario a few levels deep")
    data = apply_overrides(data, overrides or [])
    data.setdefault("name", path.stem)
    return parse_scenario(data, source)


#: Deepest nesting of tables and arrays a scenario file may have (the shipped need 6).
MAX_NESTING = 32


def _walk(value: Any, key: str = "") -> Iterator[tuple[str, Any, int]]:
    """Every node of a TOML value, without recursion: ``(key, node, depth)``, the key as
    messages write it (``a.b[2]``) and the depth in tables and arrays (the top is 1)."""
    todo = [(key, value, 1)]
    while todo:
        where, node, depth = todo.pop()
        yield where, node, depth
        if isinstance(node, dict):
            todo.extend((dotted(where, k), v, depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            todo.extend((f"{where}[{i}]", v, depth + 1) for i, v in enumerate(node))


def _nesting(data: Any) -> int:
    """How many tables and arrays deep ``data`` nests (counted only up to one more than
    :data:`MAX_NESTING`)."""
    deepest = 0
    for _, node, depth in _walk(data):
        if isinstance(node, (dict, list)):
            deepest = max(deepest, depth)
            if depth > MAX_NESTING:
                break
    return deepest


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with ``KEY=VALUE`` overrides applied by dotted path.

    Missing intermediate tables are created (the schema check then refuses keys that do
    not belong). Raises :class:`ScenarioError` with source ``--set`` when an override is
    malformed or its path runs through a value that is not a table.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError("--set", item, "expected KEY=VALUE, e.g. simulation.stop_time=20")
        key, raw = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if not key or any(not p.strip() for p in parts):
            raise ScenarioError("--set", key or item,
                                "expected a dotted key such as components.plant.step")
        value = _parse_value(raw.strip())
        node: Any = data
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise ScenarioError("--set", key, f"{'.'.join(parts[: i + 1])} is a "
                                    f"{type(nxt).__name__}, not a table; cannot set {key}")
            node = nxt
        node[parts[-1]] = value
    return data


def _parse_value(raw: str) -> Any:
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        return raw
    except RecursionError:
        raise ScenarioError("--set", raw[:40], "the value nests too deeply to be read") \
            from None
    # "1\nname = 2" parses, but as two keys: the value is then the text as it stands.
    return parsed["v"] if list(parsed) == ["v"] else raw


def _check_integers(source: str, key: str, value: Any) -> None:
    """Refuse an integer in ``value`` (a parameter, or a table or list of them) that no
    FMI type or numpy array holds (beyond 64 bits), naming its key."""
    for where, node, _ in _walk(value, key):
        if isinstance(node, int) and not isinstance(node, bool) and \
                not -2**63 <= node < 2**64:
            raise ScenarioError(source, where, f"expected a number that fits in 64 bits, got "
                                f"an integer of {len(str(abs(node)))} digits")


def _number(source: str, key: str, value: Any, *, positive: bool = False,
            nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(source, key, f"expected a number, got {_short(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ScenarioError(source, key, f"expected a number of ordinary size, got an integer "
                            f"of {len(str(abs(value)))} digits") from None
    if not math.isfinite(value):
        raise ScenarioError(source, key, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ScenarioError(source, key, f"expected a number > 0, got {value!r}")
    if nonnegative and value < 0:
        raise ScenarioError(source, key, f"expected a number >= 0, got {value!r}")
    return value


def _short(value: Any, n: int = 60) -> str:
    """``repr(value)`` cut to ``n`` characters, for messages about huge values."""
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."


def _table(source: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ScenarioError(source, key, f"expected a table, got {type(value).__name__} {value!r}")
    return value


def _unknown(source: str, prefix: str, table: dict[str, Any], allowed: set[str]) -> None:
    for k in table:
        if k not in allowed:
            hint = ""
            if prefix and k in TOP_KEYS:
                hint = (f" ({k!r} is a top-level key: in TOML it must stand before the first "
                        f"[table], or be written as [[{k}]] tables)")
            raise ScenarioError(source, dotted(prefix.rstrip("."), k),
                                f"unknown key; expected one of {sorted(allowed)}{hint}")


def ticks_of(step: float, base_step: float) -> int | None:
    """``step / base_step`` as an integer, or None when it is not an integer multiple."""
    ratio = step / base_step
    if not math.isfinite(ratio):
        return None
    n = round(ratio)
    if n < 1 or abs(ratio - n) > TICK_TOLERANCE * max(1.0, ratio):
        return None
    return n


def parse_scenario(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Check scenario data (as parsed from TOML) and return a :class:`Scenario`."""
    _table(source, "", data)
    _unknown(source, "", data, TOP_KEYS)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(source, "name", f"expected a non-empty string, got {name!r}")
    if "description" in data and not isinstance(data["description"], str):
        raise ScenarioError(source, "description", "expected a string")

    if "simulation" not in data:
        raise ScenarioError(source, "simulation", "missing table; expected [simulation] with "
                            "stop_time and base_step")
    sim = _table(source, "simulation", data["simulation"])
    _unknown(source, "simulation.", sim, SIMULATION_KEYS)

    if "components" not in data:
        raise ScenarioError(source, "components", "missing; expected [components.NAME] tables")
    comps_raw = _table(source, "components", data["components"])
    if not comps_raw:
        raise ScenarioError(source, "components", "no components; expected at least one")
    raw_specs: dict[str, tuple[str, dict[str, Any]]] = {}
    for cname, craw in comps_raw.items():
        prefix = dotted("components", cname)
        if not cname.isidentifier():
            raise ScenarioError(source, prefix, "component names must be identifiers "
                                "(letters, digits, underscores)")
        raw_specs[cname] = (prefix, _table(source, prefix, craw))

    defaults = _DefaultExperiment(source, raw_specs)
    if "base_step" in sim:
        base = _number(source, "simulation.base_step", sim["base_step"], positive=True)
    else:
        base = defaults.get("step", "simulation.base_step")
    if "start_time" in sim:
        start = _number(source, "simulation.start_time", sim["start_time"], nonnegative=True)
    else:
        start = defaults.get("start", None, default=0.0)
        if start < 0:
            raise ScenarioError(source, "simulation.start_time", f"the FMU's DefaultExperiment "
                                f"gives startTime = {start}; expected a time >= 0")
    if "stop_time" in sim:
        stop = _number(source, "simulation.stop_time", sim["stop_time"], positive=True)
    else:
        stop = defaults.get("stop", "simulation.stop_time")
    if stop <= start:
        raise ScenarioError(source, "simulation.stop_time",
                            f"expected a time > start_time ({start}), got {stop}")
    n_ticks = ticks_of(stop - start, base)
    if n_ticks is None:
        raise ScenarioError(source, "simulation.stop_time", f"stop_time - start_time = "
                            f"{stop - start} s is not a whole number of base steps ({base} s)")
    if n_ticks > MAX_TICKS:
        raise ScenarioError(source, "simulation.base_step", f"{n_ticks} base steps of {base} s "
                            f"from start_time to stop_time; expected at most {MAX_TICKS}")
    algorithm = sim.get("algorithm", "gauss-seidel")
    if algorithm not in ALGORITHMS:
        raise ScenarioError(source, "simulation.algorithm",
                            f"expected one of {list(ALGORITHMS)}, got {algorithm!r}")
    settle = _number(source, "simulation.settle_time", sim.get("settle_time", 0.0),
                     nonnegative=True)
    loops = _loops(source, sim)
    step_control = _step_control(source, sim)
    workers = sim.get("workers", "auto")
    if workers == "auto":
        workers = None
    elif isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256:
        raise ScenarioError(source, "simulation.workers", "expected \"auto\" or a whole "
                            f"number of threads from 1 to 256, got {workers!r}")

    components: dict[str, ComponentSpec] = {}
    for cname, (prefix, craw) in raw_specs.items():
        components[cname] = _component(source, prefix, cname, craw, base, defaults)

    order = sim.get("order", list(components))
    if (not isinstance(order, list) or not all(isinstance(c, str) for c in order)
            or sorted(order) != sorted(components)):
        raise ScenarioError(source, "simulation.order", "expected a list naming every "
                            f"component once, i.e. a permutation of {list(components)}, "
                            f"got {order!r}")

    connections = _connections(source, data.get("connections", []), components)
    events = _events(source, data.get("events", []), components, start, stop, base, n_ticks)

    metrics_raw = _table(source, "metrics", data.get("metrics", {}))
    _unknown(source, "metrics.", metrics_raw, METRIC_KEYS)
    metrics = {role: role for role in METRIC_ROLES}
    for role in METRIC_ROLES:
        if role not in metrics_raw:
            continue
        cname = metrics_raw[role]
        if not isinstance(cname, str) or cname not in components:
            raise ScenarioError(source, f"metrics.{role}", f"names no component; expected one "
                                f"of {list(components)}, got {cname!r}")
        metrics[role] = cname
    u_limit = None
    if "u_limit" in metrics_raw:
        u_limit = _number(source, "metrics.u_limit", metrics_raw["u_limit"], positive=True)
    windows_raw = _table(source, "metrics.windows", metrics_raw.get("windows", {}))
    windows = {}
    for wname, wstart in windows_raw.items():
        key = dotted("metrics.windows", wname)
        if not _BARE_KEY.match(str(wname)):
            raise ScenarioError(source, key, "a window name is a bare key (letters, digits, "
                                "_ and -): it becomes a suffix of the metric names")
        windows[wname] = _number(source, key, wstart, nonnegative=True)

    shared = dict(_table(source, "shared", data.get("shared", {})))
    for cname, spec in components.items():
        for pname in spec.parameters:
            if pname in shared and spec.kind == "python":
                raise ScenarioError(source, f"components.{cname}.parameters.{pname}",
                                    f"{pname!r} is stated once for every component in "
                                    f"[shared]; change shared.{pname} instead of giving "
                                    f"{cname} its own")
    limits = _table(source, "limits", data.get("limits", {}))
    _unknown(source, "limits.", limits, LIMIT_KEYS)
    limit_values = {k: _number(source, f"limits.{k}", v, positive=True)
                    for k, v in limits.items()}
    extract_limit = None
    if "fmu_extract_mb" in limit_values:
        extract_limit = int(limit_values["fmu_extract_mb"] * 2**20)

    return Scenario(
        name=name, source=source, start_time=start, stop_time=stop, base_step=base,
        n_ticks=n_ticks, algorithm=algorithm, settle_time=settle, order=list(order),
        components=components, connections=connections, metrics=metrics, data=data,
        metric_windows=windows, u_limit=u_limit, loops=loops, shared=shared,
        extract_limit_bytes=extract_limit, limits=limit_values, step_control=step_control,
        events=events, workers=workers,
    )


def _events(source: str, raw: Any, components: dict[str, ComponentSpec], start: float,
            stop: float, base: float, n_ticks: int) -> list[ScenarioEvent]:
    if not isinstance(raw, list):
        raise ScenarioError(source, "events", "expected [[events]] tables with time and set")
    out = []
    for i, ev in enumerate(raw):
        key = f"events[{i}]"
        ev = _table(source, key, ev)
        _unknown(source, f"{key}.", ev, {"time", "set"})
        if "time" not in ev or "set" not in ev:
            raise ScenarioError(source, key, "an event takes 'time' (s) and 'set' (a table "
                                "of \"component.name\" = value)")
        t = _number(source, f"{key}.time", ev["time"])
        if not start <= t <= stop:
            raise ScenarioError(source, f"{key}.time", f"{t} s is outside the run "
                                f"[{start}, {stop}] s")
        tick = ticks_of(t - start, base) if t > start else 0
        if tick is None:
            raise ScenarioError(source, f"{key}.time", f"{t} s is not on the grid of "
                                f"simulation.base_step ({base} s)")
        values = _table(source, f"{key}.set", ev["set"])
        if not values:
            raise ScenarioError(source, f"{key}.set", "sets nothing; expected at least one "
                                "\"component.name\" = value")
        for target in values:
            cname, dot, var = str(target).partition(".")
            if not dot or not var or cname not in components:
                raise ScenarioError(source, dotted(f"{key}.set", target), "expected "
                                    "\"component.name\" naming one of the components "
                                    f"{list(components)}")
        out.append(ScenarioEvent(time=t, tick=tick, values=dict(values), index=i))
    return sorted(out, key=lambda e: (e.tick, e.index))


def _step_control(source: str, sim: dict[str, Any]) -> StepControl | None:
    if "step_control" not in sim:
        return None
    raw = sim["step_control"]
    if raw is True:
        return StepControl()
    if raw is False:
        return None
    raw = _table(source, "simulation.step_control", raw)
    _unknown(source, "simulation.step_control.", raw, STEP_CONTROL_KEYS)
    rtol = _number(source, "simulation.step_control.rtol", raw.get("rtol", 1e-3), positive=True)
    atol = _number(source, "simulation.step_control.atol", raw.get("atol", 1e-6), positive=True)
    depth = raw.get("max_depth", 6)
    if isinstance(depth, bool) or not isinstance(depth, int) or not 1 <= depth <= 20:
        raise ScenarioError(source, "simulation.step_control.max_depth",
                            f"expected a whole number from 1 to 20, got {depth!r}")
    return StepControl(rtol=rtol, atol=atol, max_depth=depth)


def _loops(source: str, sim: dict[str, Any]) -> LoopSettings:
    mode = sim.get("loops", "iterate")
    if mode not in LOOP_MODES:
        raise ScenarioError(source, "simulation.loops",
                            f"expected one of {list(LOOP_MODES)}, got {mode!r}")
    tol = _number(source, "simulation.loop_tolerance", sim.get("loop_tolerance", 1e-10),
                  positive=True)
    n = sim.get("loop_max_iterations", 100)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 10_000:
        raise ScenarioError(source, "simulation.loop_max_iterations",
                            f"expected a whole number from 1 to 10000, got {n!r}")
    w = _number(source, "simulation.loop_relaxation", sim.get("loop_relaxation", 1.0),
                positive=True)
    if w > 1.0:
        raise ScenarioError(source, "simulation.loop_relaxation",
                            f"expected a number in (0, 1], got {w}")
    return LoopSettings(mode=mode, tolerance=tol, max_iterations=n, relaxation=w)


class _DefaultExperiment:
    """The first FMU's ``DefaultExperiment``, read (without running the FMU) only when
    the scenario leaves a time or a step to it."""

    def __init__(self, source: str, raw_specs: dict[str, tuple[str, dict[str, Any]]]) -> None:
        self.source = source
        self.raw = raw_specs
        self._found: dict[str, tuple[float, str]] | None = None

    def _read(self) -> dict[str, tuple[float, str]]:
        if self._found is None:
            from .fmi.builtins import resolve_fmu
            from .fmi.description import FmuFileError, read_fmu

            self._found = {}
            base_dir = Path(self.source).parent if Path(self.source).suffix else Path.cwd()
            seen: dict[str, dict] = {}
            for cname, (_prefix, raw) in self.raw.items():
                target = raw.get("fmu")
                if not isinstance(target, str) or not target.strip():
                    continue
                if target not in seen:
                    try:
                        seen[target] = read_fmu(resolve_fmu(target, base_dir)
                                                ).default_experiment()
                    except (FmuFileError, OSError, RuntimeError):
                        seen[target] = {}  # the component check reports it itself
                de = seen[target]
                for k, v in de.items():
                    self._found.setdefault(k, (v, cname))
        return self._found

    def get(self, what: str, key: str | None, default: float | None = None) -> float:
        """The default for ``what`` (``start``, ``stop``, ``step``); a missing one is an
        error naming ``key`` unless ``default`` is given."""
        found = self._read().get(what)
        if found is not None:
            value = found[0]
            if what != "start" and not value > 0:
                raise ScenarioError(self.source, key or "", f"the DefaultExperiment of "
                                    f"component {found[1]!r} gives {value}; expected > 0")
            return value
        if default is not None:
            return default
        raise ScenarioError(self.source, key or "", "missing; expected a number of seconds "
                            "(no FMU of the scenario gives it in its DefaultExperiment)")

    def step_of(self, cname: str) -> float | None:
        """The DefaultExperiment step size of component ``cname``'s own FMU, if any."""
        _prefix, raw = self.raw[cname]
        target = raw.get("fmu")
        if not isinstance(target, str):
            return None
        from .fmi.builtins import resolve_fmu
        from .fmi.description import FmuFileError, read_fmu

        base_dir = Path(self.source).parent if Path(self.source).suffix else Path.cwd()
        try:
            return read_fmu(resolve_fmu(target, base_dir)).default_experiment().get("step")
        except (FmuFileError, OSError, RuntimeError):
            return None


def _component(source: str, prefix: str, name: str, raw: dict[str, Any],
               base: float, defaults: _DefaultExperiment) -> ComponentSpec:
    _unknown(source, f"{prefix}.", raw, COMPONENT_KEYS)
    has_fmu, has_type = "fmu" in raw, "type" in raw
    if has_fmu == has_type:
        raise ScenarioError(source, prefix, "expected exactly one of 'fmu' (an FMU name or "
                            "path) or 'type' (a Python component as \"module:Class\")")
    kind = "fmu" if has_fmu else "python"
    target = raw["fmu"] if has_fmu else raw["type"]
    key = f"{prefix}.{kind if has_fmu else 'type'}"
    if not isinstance(target, str) or not target.strip():
        raise ScenarioError(source, key, f"expected a non-empty string, got {target!r}")
    if kind == "python" and (target.count(":") != 1 or not all(target.split(":"))):
        raise ScenarioError(source, key, f"expected \"module:Class\", got {target!r}")
    if "step" in raw:
        step = _number(source, f"{prefix}.step", raw["step"], positive=True)
    elif kind == "fmu":
        own = defaults.step_of(name)
        step = own if own is not None and ticks_of(own, base) is not None else base
    else:
        raise ScenarioError(source, f"{prefix}.step", "missing; expected the component's "
                            "communication step in seconds")
    ticks = ticks_of(step, base)
    if ticks is None:
        raise ScenarioError(source, f"{prefix}.step", f"{step} s is not an integer multiple "
                            f"of simulation.base_step ({base} s)")
    params = _table(source, f"{prefix}.parameters", raw.get("parameters", {}))
    _check_integers(source, f"{prefix}.parameters", params)
    mapping = _table(source, f"{prefix}.map", raw.get("map", {}))
    for k, v in mapping.items():
        if not isinstance(v, str) or not v:
            raise ScenarioError(source, dotted(f"{prefix}.map", k), "expected the component's own "
                                f"variable name as a string, got {v!r}")
    record = raw.get("record")
    if record is not None and (not isinstance(record, list)
                               or not all(isinstance(r, str) for r in record)):
        raise ScenarioError(source, f"{prefix}.record", "expected a list of output names")
    retries = raw.get("retries", 0)
    if isinstance(retries, bool) or not isinstance(retries, int) \
            or not 0 <= retries <= MAX_RETRIES:
        raise ScenarioError(source, f"{prefix}.retries", f"expected a whole number from 0 to "
                            f"{MAX_RETRIES}, got {retries!r}")
    for fmu_only in ("retries", "interface", "rtol", "atol", "thread_safe"):
        if fmu_only in raw and kind != "fmu" and raw[fmu_only] != 0:
            raise ScenarioError(source, f"{prefix}.{fmu_only}", f"{fmu_only} is for FMUs; this "
                                "component has 'type'")
    interface = raw.get("interface")
    if interface is not None and interface not in INTERFACES:
        raise ScenarioError(source, f"{prefix}.interface",
                            f"expected one of {list(INTERFACES)}, got {interface!r}")
    tols = {}
    for tk in ("rtol", "atol"):
        if tk in raw:
            tols[tk] = _number(source, f"{prefix}.{tk}", raw[tk], positive=True)
    timeout = None
    if "timeout_s" in raw:
        timeout = _number(source, f"{prefix}.timeout_s", raw["timeout_s"], positive=True)
    isolation = raw.get("isolation")
    if isolation is None:
        # Default (for an FMU resolved with its interface, see FMUComponent; a Python
        # component runs in this process); a step timeout needs a process of its own.
        isolation = "process" if timeout is not None else None
    elif isolation not in ISOLATIONS:
        raise ScenarioError(source, f"{prefix}.isolation",
                            f"expected one of {list(ISOLATIONS)}, got {isolation!r}")
    if timeout is not None and isolation != "process":
        raise ScenarioError(source, f"{prefix}.timeout_s", "a step timeout needs the "
                            "component in a process of its own; expected isolation = "
                            "\"process\" (or no isolation key)")
    thread_safe = raw.get("thread_safe")
    if thread_safe is not None and not isinstance(thread_safe, bool):
        raise ScenarioError(source, f"{prefix}.thread_safe",
                            f"expected true or false, got {thread_safe!r}")
    return ComponentSpec(name=name, kind=kind, target=target, step=step, ticks=ticks,
                         parameters=dict(params), map=dict(mapping), record=record,
                         retries=retries, interface=interface, rtol=tols.get("rtol"),
                         atol=tols.get("atol"), isolation=isolation, timeout_s=timeout,
                         thread_safe=thread_safe)


def _connections(source: str, raw: Any, components: dict[str, ComponentSpec]
                 ) -> list[tuple[str, str, str, str]]:
    if not isinstance(raw, list):
        raise ScenarioError(source, "connections", "expected a list of "
                            "[\"component.output\", \"component.input\"] pairs")
    result = []
    seen_inputs: dict[str, int] = {}
    for i, pair in enumerate(raw):
        key = f"connections[{i}]"
        if isinstance(pair, dict):
            extra = set(pair) - {"from", "to"}
            if extra or not {"from", "to"} <= set(pair):
                raise ScenarioError(source, key, "a [[connections]] table takes exactly the "
                                    f"keys 'from' and 'to', got {sorted(pair)}")
            pair = [pair["from"], pair["to"]]
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(p, str) for p in pair)):
            raise ScenarioError(source, key, f"expected [\"component.output\", "
                                f"\"component.input\"], got {pair!r}")
        ends = []
        for end in pair:
            cname, dot, var = end.partition(".")
            if not dot or not var:
                raise ScenarioError(source, key, f"{end!r} is not \"component.variable\"")
            if cname not in components:
                raise ScenarioError(source, key, f"{end!r} names no component; expected one "
                                    f"of {list(components)}")
            ends.append((cname, var))
        if pair[1] in seen_inputs:
            raise ScenarioError(source, key, f"input {pair[1]!r} is already connected by "
                                f"connections[{seen_inputs[pair[1]]}]; an input takes one source")
        if ends[0][0] == ends[1][0]:
            raise ScenarioError(source, key, "connects a component to itself")
        seen_inputs[pair[1]] = i
        result.append((ends[0][0], ends[0][1], ends[1][0], ends[1][1]))
    return result
