"""Scenario files: TOML parsing, ``--set`` overrides and the schema check.

A scenario is data (parsed with :mod:`tomllib`, never evaluated). Its schema::

    name = "paper_case1"              # optional, default: the file name without .toml
    description = "..."               # optional

    [simulation]
    stop_time = 60.0                  # s, > start_time, a multiple of base_step
    base_step = 0.02                  # s, > 0: the master's tick and the CSV's time step
    start_time = 0.0                  # s, optional
    algorithm = "gauss-seidel"        # or "jacobi"; see wmr_cosim.master.algorithm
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

    [limits]                          # optional, MB: may lower a limit, never raise it
    fmu_extract_mb = 1024             # largest uncompressed size of an FMU (and
                                      # max_csv_mb, max_memory_mb; see wmr_cosim.scenario.limits)

    [metrics]                         # a table of an installed analysis: checked by it
    plant = "plant"                   # (this one: wmr_experiments.tracking, the robot's
    u_limit = 12.0                    # tracking metrics and plots)

    [components.plant]
    fmu = "wmr"                       # a named FMU (wmr_cosim.hosting.fmi.builtins) or a path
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
(``wmr_cosim.master.system.build_system``), still before the first step. Every problem
raises :class:`ScenarioError` naming the file, the dotted key and what is expected.
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from wmr_cosim.errors import ScenarioError
from wmr_cosim.output.analyses import check_tables, context_of, table_names
from wmr_cosim.scenario.checks import (
    boolean,
    dotted,
    fits_64_bits,
    number,
    one_of,
    short,
    strings,
    table,
    text,
    unknown_keys,
    walk,
    whole,
)
from wmr_cosim.scenario.limits import LIMITS, scenario_limits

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

#: The engine's own top-level keys; installed analyses add tables of their own
#: (wmr_cosim.output.analyses: ``[metrics]`` is the robot's).
TOP_KEYS = {"name", "description", "simulation", "components", "connections", "shared",
            "limits", "events"}
SIMULATION_KEYS = {"stop_time", "base_step", "start_time", "algorithm", "settle_time", "order",
                   "loops", "loop_tolerance", "loop_max_iterations", "loop_relaxation",
                   "step_control", "workers"}
STEP_CONTROL_KEYS = {"rtol", "atol", "max_depth"}
COMPONENT_KEYS = {"fmu", "type", "step", "parameters", "map", "record", "retries",
                  "interface", "rtol", "atol", "isolation", "timeout_s", "thread_safe"}
ISOLATIONS = ("none", "process")
#: The ``[limits]`` keys: a scenario may lower each limit, never raise it
#: (wmr_cosim.scenario.limits).
LIMIT_KEYS = set(LIMITS)
LOOP_MODES = ("iterate", "delay", "error")
INTERFACES = ("co-simulation", "model-exchange")
MAX_RETRIES = 10
ALGORITHMS = ("gauss-seidel", "jacobi")
# Steps must be integer multiples of the base step up to this relative slack, because
# decimal step sizes such as 0.1 / 0.02 are not exact in binary floating point.
TICK_TOLERANCE = 1e-9
# A run longer than this many base steps is refused as a typo (1e9 steps of 0.02 s are
# 231 days of simulated time); without a bound, base_step = 1e-300 would "run" forever.
MAX_TICKS = 10**9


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
    :mod:`wmr_cosim.master.algorithm`): a step whose coupling error estimate exceeds
    ``atol + rtol * |value|`` is redone from the saved FMU states as two half steps, at
    most ``max_depth`` halvings deep."""

    rtol: float = 1e-3
    atol: float = 1e-6
    max_depth: int = 6


@dataclass(frozen=True)
class LoopSettings:
    """How algebraic loops are handled (see :mod:`wmr_cosim.master.algorithm`)."""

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
    analyses : dict
        The tables of installed analyses (``[metrics]``...), as read; each was checked by
        its analysis (:mod:`wmr_cosim.output.analyses`).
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
        The ``[limits]`` table (MB), each at most its ceiling (:mod:`wmr_cosim.scenario.limits`).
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
    data: dict[str, Any]
    analyses: dict[str, Any] = field(default_factory=dict)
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
        # An SSP 1.0 archive: wmr_cosim.scenario.ssp turns it into scenario data.
        from wmr_cosim.scenario.ssp import read_ssp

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


def _nesting(data: Any) -> int:
    """How many tables and arrays deep ``data`` nests (counted only up to one more than
    :data:`MAX_NESTING`)."""
    deepest = 0
    for _, node, depth in walk(data):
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


def _top_key_hint(key: str) -> str:
    """More words for an unknown key inside a table that is a top-level key's name."""
    if key in TOP_KEYS:
        return (f" ({key!r} is a top-level key: in TOML it must stand before the first "
                f"[table], or be written as [[{key}]] tables)")
    return ""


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
    """Check scenario data (as parsed from TOML) and return a :class:`Scenario`.

    Each part of the file is checked by a function of its own, in this order (the first
    problem found is the one reported): the top-level keys, ``[simulation]``'s keys, the
    component tables, the times, the run's settings, each component, the exchange
    order, ``connections``, ``[[events]]``, ``[shared]``, ``[limits]``, and last the
    tables of installed analyses (:mod:`wmr_cosim.output.analyses`), each by its analysis.
    """
    table(source, "", data)
    analysis_tables = table_names()
    unknown_keys(source, "", data, TOP_KEYS | analysis_tables)
    name = _name(source, data)
    sim = _simulation_table(source, data)
    raw_specs = _component_tables(source, data)
    defaults = _DefaultExperiment(source, raw_specs)
    times = _times(source, sim, defaults)
    settings = _run_settings(source, sim)
    components = {cname: _component(source, prefix, cname, craw, times.base_step, defaults)
                  for cname, (prefix, craw) in raw_specs.items()}
    order = _order(source, sim, components)
    connections = _connections(source, data.get("connections", []), components)
    events = _events(source, data.get("events", []), components, times.start_time,
                     times.stop_time, times.base_step, times.n_ticks)
    shared = _shared(source, data, components)
    limits = scenario_limits(source, table(source, "limits", data.get("limits", {})))
    extract_limit = None
    if "fmu_extract_mb" in limits:
        extract_limit = int(limits["fmu_extract_mb"] * 2**20)
    scenario = Scenario(
        name=name, source=source, **times._asdict(), **settings, order=order,
        components=components, connections=connections, data=data,
        analyses={k: data[k] for k in sorted(analysis_tables) if k in data},
        shared=shared, extract_limit_bytes=extract_limit, limits=limits, events=events,
    )
    check_tables(scenario.analyses, context_of(scenario, frozenset(TOP_KEYS)))
    return scenario


class _Times(NamedTuple):
    """The run's times (s) and its number of base steps."""

    start_time: float
    stop_time: float
    base_step: float
    n_ticks: int


def _name(source: str, data: dict[str, Any]) -> str:
    """``name`` (default: the file name) and ``description``."""
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(source, "name", f"expected a non-empty string, got {short(name)}")
    if "description" in data and not isinstance(data["description"], str):
        raise ScenarioError(source, "description", "expected a string")
    return name


def _simulation_table(source: str, data: dict[str, Any]) -> dict[str, Any]:
    """The ``[simulation]`` table, its keys checked (their values come later)."""
    if "simulation" not in data:
        raise ScenarioError(source, "simulation", "missing table; expected [simulation] with "
                            "stop_time and base_step")
    sim = table(source, "simulation", data["simulation"])
    unknown_keys(source, "simulation", sim, SIMULATION_KEYS, _top_key_hint)
    return sim


def _component_tables(source: str, data: dict[str, Any]
                      ) -> dict[str, tuple[str, dict[str, Any]]]:
    """``[components.NAME]``: name -> (its key for messages, its table)."""
    if "components" not in data:
        raise ScenarioError(source, "components", "missing; expected [components.NAME] tables")
    comps_raw = table(source, "components", data["components"])
    if not comps_raw:
        raise ScenarioError(source, "components", "no components; expected at least one")
    raw_specs: dict[str, tuple[str, dict[str, Any]]] = {}
    for cname, craw in comps_raw.items():
        prefix = dotted("components", cname)
        if not cname.isidentifier():
            raise ScenarioError(source, prefix, "component names must be identifiers "
                                "(letters, digits, underscores)")
        raw_specs[cname] = (prefix, table(source, prefix, craw))
    return raw_specs


def _times(source: str, sim: dict[str, Any], defaults: _DefaultExperiment) -> _Times:
    """Start, stop and base step, from ``[simulation]`` or the FMUs' DefaultExperiment,
    and the number of base steps between start and stop."""
    if "base_step" in sim:
        base = number(source, "simulation.base_step", sim["base_step"], positive=True)
    else:
        base = defaults.get("step", "simulation.base_step")
    if "start_time" in sim:
        start = number(source, "simulation.start_time", sim["start_time"], nonnegative=True)
    else:
        start = defaults.get("start", None, default=0.0)
        if start < 0:
            raise ScenarioError(source, "simulation.start_time", f"the FMU's DefaultExperiment "
                                f"gives startTime = {start}; expected a time >= 0")
    if "stop_time" in sim:
        stop = number(source, "simulation.stop_time", sim["stop_time"], positive=True)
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
    return _Times(start, stop, base, n_ticks)


def _run_settings(source: str, sim: dict[str, Any]) -> dict[str, Any]:
    """The ``[simulation]`` settings besides the times, as :class:`Scenario` fields."""
    algorithm = one_of(source, "simulation.algorithm", sim.get("algorithm", "gauss-seidel"),
                       ALGORITHMS)
    settle = number(source, "simulation.settle_time", sim.get("settle_time", 0.0),
                    nonnegative=True)
    loops = _loops(source, sim)
    step_control = _step_control(source, sim)
    workers = sim.get("workers", "auto")
    if workers == "auto":
        workers = None
    elif isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256:
        raise ScenarioError(source, "simulation.workers", "expected \"auto\" or a whole "
                            f"number of threads from 1 to 256, got {short(workers)}")
    return {"algorithm": algorithm, "settle_time": settle, "loops": loops,
            "step_control": step_control, "workers": workers}


def _order(source: str, sim: dict[str, Any], components: dict[str, ComponentSpec]
           ) -> list[str]:
    """``simulation.order``: every component once (default: the file's order)."""
    order = sim.get("order", list(components))
    if (not isinstance(order, list) or not all(isinstance(c, str) for c in order)
            or sorted(order) != sorted(components)):
        raise ScenarioError(source, "simulation.order", "expected a list naming every "
                            f"component once, i.e. a permutation of {list(components)}, "
                            f"got {short(order)}")
    return list(order)


def _shared(source: str, data: dict[str, Any], components: dict[str, ComponentSpec]
            ) -> dict[str, Any]:
    """``[shared]``: values stated once; no Python component may give its own."""
    shared = dict(table(source, "shared", data.get("shared", {})))
    for cname, spec in components.items():
        for pname in spec.parameters:
            if pname in shared and spec.kind == "python":
                raise ScenarioError(source, f"components.{cname}.parameters.{pname}",
                                    f"{pname!r} is stated once for every component in "
                                    f"[shared]; change shared.{pname} instead of giving "
                                    f"{cname} its own")
    return shared


def _events(source: str, raw: Any, components: dict[str, ComponentSpec], start: float,
            stop: float, base: float, n_ticks: int) -> list[ScenarioEvent]:
    if not isinstance(raw, list):
        raise ScenarioError(source, "events", "expected [[events]] tables with time and set")
    out = []
    for i, ev in enumerate(raw):
        key = f"events[{i}]"
        ev = table(source, key, ev)
        unknown_keys(source, key, ev, {"time", "set"})
        if "time" not in ev or "set" not in ev:
            raise ScenarioError(source, key, "an event takes 'time' (s) and 'set' (a table "
                                "of \"component.name\" = value)")
        t = number(source, f"{key}.time", ev["time"])
        if not start <= t <= stop:
            raise ScenarioError(source, f"{key}.time", f"{t} s is outside the run "
                                f"[{start}, {stop}] s")
        tick = ticks_of(t - start, base) if t > start else 0
        if tick is None:
            raise ScenarioError(source, f"{key}.time", f"{t} s is not on the grid of "
                                f"simulation.base_step ({base} s)")
        values = table(source, f"{key}.set", ev["set"])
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
    raw = table(source, "simulation.step_control", raw)
    unknown_keys(source, "simulation.step_control", raw, STEP_CONTROL_KEYS)
    rtol = number(source, "simulation.step_control.rtol", raw.get("rtol", 1e-3), positive=True)
    atol = number(source, "simulation.step_control.atol", raw.get("atol", 1e-6), positive=True)
    depth = whole(source, "simulation.step_control.max_depth", raw.get("max_depth", 6), 1, 20)
    return StepControl(rtol=rtol, atol=atol, max_depth=depth)


def _loops(source: str, sim: dict[str, Any]) -> LoopSettings:
    mode = one_of(source, "simulation.loops", sim.get("loops", "iterate"), LOOP_MODES)
    tol = number(source, "simulation.loop_tolerance", sim.get("loop_tolerance", 1e-10),
                 positive=True)
    n = whole(source, "simulation.loop_max_iterations", sim.get("loop_max_iterations", 100),
              1, 10_000)
    w = number(source, "simulation.loop_relaxation", sim.get("loop_relaxation", 1.0),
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
            from wmr_cosim.hosting.fmi.builtins import resolve_fmu
            from wmr_cosim.hosting.fmi.description import FmuFileError, read_fmu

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
        from wmr_cosim.hosting.fmi.builtins import resolve_fmu
        from wmr_cosim.hosting.fmi.description import FmuFileError, read_fmu

        base_dir = Path(self.source).parent if Path(self.source).suffix else Path.cwd()
        try:
            return read_fmu(resolve_fmu(target, base_dir)).default_experiment().get("step")
        except (FmuFileError, OSError, RuntimeError):
            return None


def _component(source: str, prefix: str, name: str, raw: dict[str, Any],
               base: float, defaults: _DefaultExperiment) -> ComponentSpec:
    """One ``[components.NAME]`` table (``prefix`` is its key for messages)."""
    unknown_keys(source, prefix, raw, COMPONENT_KEYS, _top_key_hint)
    kind, target = _component_target(source, prefix, raw)
    step, ticks = _component_step(source, prefix, name, raw, kind, base, defaults)
    params = table(source, f"{prefix}.parameters", raw.get("parameters", {}))
    fits_64_bits(source, f"{prefix}.parameters", params)
    mapping = table(source, f"{prefix}.map", raw.get("map", {}))
    for k, v in mapping.items():
        if not isinstance(v, str) or not v:
            raise ScenarioError(source, dotted(f"{prefix}.map", k), "expected the component's own "
                                f"variable name as a string, got {short(v)}")
    record = raw.get("record")
    if record is not None:
        strings(source, f"{prefix}.record", record, "a list of output names")
    isolation, timeout = _isolation(source, prefix, raw)
    return ComponentSpec(name=name, kind=kind, target=target, step=step, ticks=ticks,
                         parameters=dict(params), map=dict(mapping), record=record,
                         isolation=isolation, timeout_s=timeout,
                         **_fmu_options(source, prefix, raw, kind))


def _component_target(source: str, prefix: str, raw: dict[str, Any]) -> tuple[str, str]:
    """``("fmu", name or path)`` or ``("python", "module:Class")``."""
    has_fmu, has_type = "fmu" in raw, "type" in raw
    if has_fmu == has_type:
        raise ScenarioError(source, prefix, "expected exactly one of 'fmu' (an FMU name or "
                            "path) or 'type' (a Python component as \"module:Class\")")
    kind = "fmu" if has_fmu else "python"
    key = f"{prefix}.{'fmu' if has_fmu else 'type'}"
    target = text(source, key, raw["fmu"] if has_fmu else raw["type"])
    if kind == "python" and (target.count(":") != 1 or not all(target.split(":"))):
        raise ScenarioError(source, key, f"expected \"module:Class\", got {short(target)}")
    return kind, target


def _component_step(source: str, prefix: str, name: str, raw: dict[str, Any], kind: str,
                    base: float, defaults: _DefaultExperiment) -> tuple[float, int]:
    """The communication step (s; an FMU's default: its DefaultExperiment's where that
    is on the base grid, else the base step) and the base steps in it."""
    if "step" in raw:
        step = number(source, f"{prefix}.step", raw["step"], positive=True)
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
    return step, ticks


def _fmu_options(source: str, prefix: str, raw: dict[str, Any], kind: str) -> dict[str, Any]:
    """The keys for FMUs only (retries, interface, tolerances, thread_safe), as
    :class:`ComponentSpec` fields."""
    retries = whole(source, f"{prefix}.retries", raw.get("retries", 0), 0, MAX_RETRIES)
    for fmu_only in ("retries", "interface", "rtol", "atol", "thread_safe"):
        if fmu_only in raw and kind != "fmu" and raw[fmu_only] != 0:
            raise ScenarioError(source, f"{prefix}.{fmu_only}", f"{fmu_only} is for FMUs; this "
                                "component has 'type'")
    interface = raw.get("interface")
    if interface is not None:
        one_of(source, f"{prefix}.interface", interface, INTERFACES)
    tols = {tk: number(source, f"{prefix}.{tk}", raw[tk], positive=True)
            for tk in ("rtol", "atol") if tk in raw}
    thread_safe = raw.get("thread_safe")
    if thread_safe is not None:
        boolean(source, f"{prefix}.thread_safe", thread_safe)
    return {"retries": retries, "interface": interface, "rtol": tols.get("rtol"),
            "atol": tols.get("atol"), "thread_safe": thread_safe}


def _isolation(source: str, prefix: str, raw: dict[str, Any]) -> tuple[str | None, float | None]:
    """``isolation`` and ``timeout_s`` (a step timeout needs a process of its own)."""
    timeout = None
    if "timeout_s" in raw:
        timeout = number(source, f"{prefix}.timeout_s", raw["timeout_s"], positive=True)
    isolation = raw.get("isolation")
    if isolation is None:
        # Default (for an FMU resolved with its interface, see FMUComponent; a Python
        # component runs in this process); a step timeout needs a process of its own.
        isolation = "process" if timeout is not None else None
    else:
        one_of(source, f"{prefix}.isolation", isolation, ISOLATIONS)
    if timeout is not None and isolation != "process":
        raise ScenarioError(source, f"{prefix}.timeout_s", "a step timeout needs the "
                            "component in a process of its own; expected isolation = "
                            "\"process\" (or no isolation key)")
    return isolation, timeout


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
