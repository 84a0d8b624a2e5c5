"""Build the components a scenario names and check how they are connected.

This is the second half of the scenario check: it needs the components themselves
(an FMU's model description, a Python component's ``inputs`` and ``outputs``), and it
still runs before the first step, so every problem is a :class:`ScenarioError`.

Connections
-----------
A connection joins an output to an input of the same value kind (``real``,
``integer``, ``boolean``, ``string``; an integer output may also feed a real input).
Whole arrays of equal shape are connected element by element (``a.y -> b.u``), single
elements by their names (``a.y[2] -> b.v``). A component's kinds come from its FMU, or
from a Python component's optional ``kinds`` mapping (default ``real``).

Algebraic loops
---------------
An output that depends directly on an input (an FMU's ``ModelStructure``, where an
output without a ``dependencies`` attribute depends on every input; a Python
component's optional ``feedthrough`` mapping of output -> inputs) passes a value
through within one communication point. A sampled component that declares none samples
its inputs as they stand when it runs and closes no loop. When such paths form a cycle
across components, the system has an algebraic loop: :attr:`System.loops` lists them,
and the master solves them by fixed-point iteration (or, with
``simulation.loops = "delay"``, breaks them with a one-step delay); see
:mod:`wmr_cosim.master.algorithm`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr_cosim.errors import ScenarioError
from wmr_cosim.hosting.child import check_process_count
from wmr_cosim.hosting.fmi.builtins import is_builtin, resolve_fmu
from wmr_cosim.hosting.fmu_component import FMUComponent
from wmr_cosim.hosting.python_component import load_python_component
from wmr_cosim.master.component import Capabilities, capabilities, join
from wmr_cosim.scenario.schema import Scenario

__all__ = ["KINDS", "Loop", "System", "build_system"]

KINDS = ("real", "integer", "boolean", "string")


@dataclass
class Loop:
    """One algebraic loop: the components on it (exchange order) and its signals."""

    components: list[str]
    signals: list[str]

    def describe(self) -> str:
        """The loop as ``a.y -> b.u -> ...`` for messages."""
        return " -> ".join(self.signals + self.signals[:1])


@dataclass
class System:
    """Components and their resolved connections.

    Attributes
    ----------
    scenario : Scenario
    components : dict of str to component
        In exchange order.
    signals : list of str
        Every published output as ``component.variable``: the bus.
    kinds : list of str
        Value kind of each signal: ``real``, ``integer``, ``boolean`` or ``string``.
    index : dict of str to int
        Position of each signal on the bus.
    sources : dict of str to list of (str, int)
        For each component, its connected inputs as ``(input name, bus index)``.
    outputs : dict of str to list of str
        Each component's outputs in bus order.
    recorded : list of int
        Bus indices of the recorded signals (every output unless a component's
        ``record`` list names fewer), in bus order.
    feedthrough : dict of str to dict of str to tuple of str
        Per component: output -> the inputs it depends on directly.
    loops : list of Loop
    me_groups : list of MEGroup
        Model-exchange FMUs connected to each other, integrated together.
    """

    scenario: Scenario
    components: dict[str, Any]
    signals: list[str] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)
    index: dict[str, int] = field(default_factory=dict)
    sources: dict[str, list[tuple[str, int]]] = field(default_factory=dict)
    outputs: dict[str, list[str]] = field(default_factory=dict)
    recorded: list[int] = field(default_factory=list)
    #: What each component offers beyond the interface, read once
    #: (:func:`wmr_cosim.master.component.capabilities`).
    caps: dict[str, Capabilities] = field(default_factory=dict)
    feedthrough: dict[str, dict[str, tuple[str, ...]]] = field(default_factory=dict)
    loops: list[Loop] = field(default_factory=list)
    me_groups: list[Any] = field(default_factory=list)

    @property
    def recorded_signals(self) -> list[str]:
        """Names of the recorded signals: the columns of ``signals.csv`` after ``time``."""
        return [self.signals[i] for i in self.recorded]

    def kind_of(self, signal: str) -> str:
        """The value kind of a signal on the bus (``real``, ``integer``, ``boolean``,
        ``string``)."""
        return self.kinds[self.index[signal]]

    def terminate(self) -> list[tuple[str, str]]:
        """Terminate every component; a failure does not keep the others from it.

        Returns
        -------
        list of (str, str)
            The components whose terminate failed, with what they raised or their
            ``terminate_error`` (the caller reports them; they must not hide the error
            that stopped a run).
        """
        failed = []
        for name, comp in self.components.items():
            try:
                comp.terminate()
                error = getattr(comp, "terminate_error", None)
                if error:
                    failed.append((name, str(error)))
            except (Exception, SystemExit, KeyboardInterrupt) as exc:
                # a stop request during one terminate: on with the others, then the
                # results (the run's stop is its error already)
                failed.append((name, f"{type(exc).__name__}: {exc}"))
        return failed


def build_system(scenario: Scenario, allow_modules=()) -> System:
    """Build the scenario's components (not yet initialised) and check the wiring.

    Parameters
    ----------
    scenario : Scenario
    allow_modules : iterable of path
        Folders whose modules the scenario's ``type`` keys may name (besides the
        project's own and registered ones; see :mod:`wmr_cosim.hosting.python_component`).

    Raises
    ------
    ScenarioError
        Unknown variables, connections between wrong causalities or kinds, unconnected
        inputs of Python components, bad parameters, files that are not FMUs, modules
        that are not allowed, more processes than one system may start.
    """
    check_process_count(scenario)  # before any component's process starts
    src = scenario.source
    built: dict[str, Any] = {}
    paths: dict[str, Path] = {}  # target -> file: a built-in is checked for rebuild once
    try:
        for cname in scenario.order:
            spec = scenario.components[cname]
            if spec.kind == "fmu":
                path = paths.get(spec.target)
                if path is None:
                    path = paths[spec.target] = resolve_fmu(spec.target, scenario.base_dir)
                built[cname] = FMUComponent(
                    path, cname, spec.parameters, spec.map, src, retries=spec.retries,
                    interface=spec.interface, stop_time=scenario.stop_time,
                    tolerance=spec.rtol, extract_limit_bytes=scenario.extract_limit_bytes,
                    isolation=spec.isolation, timeout_s=spec.timeout_s, atol=spec.atol,
                    trusted=is_builtin(spec.target),
                    thread_safe=spec.thread_safe)
            else:
                if spec.map:
                    raise ScenarioError(src, f"components.{cname}.map",
                                        "map is for FMUs; a Python component uses its own names")
                if spec.isolation == "process":
                    from wmr_cosim.hosting.python_host import ProcessComponent

                    built[cname] = ProcessComponent(spec.target, spec.parameters, cname, src,
                                                    allow_modules, scenario.shared,
                                                    timeout_s=spec.timeout_s)
                else:
                    built[cname] = load_python_component(spec.target, spec.parameters,
                                                         cname, src, allow_modules,
                                                         scenario.shared)
        for comp in built.values():  # components building in their own processes
            join(comp)
        caps = {cname: capabilities(comp) for cname, comp in built.items()}
        _check_once_per_process(scenario, built)
        _check_shared_facts(scenario, built, caps)
        system = System(scenario=scenario, components=built, caps=caps)
        _wire(system)
        system.loops = find_loops(system)
        system.me_groups = me_groups(system)
        _check_events(system)
        if system.loops and scenario.loops.mode == "error":
            raise ScenarioError(src, "simulation.loops", "the system has algebraic loop(s): "
                                + "; ".join(lp.describe() for lp in system.loops)
                                + "; expected loops = \"iterate\" (solve them at each "
                                "communication point) or \"delay\" (a one-step delay)")
    except BaseException:
        for comp in built.values():
            try:
                comp.terminate()
            except Exception:
                pass
        raise
    return system


def _check_once_per_process(scenario: Scenario, built: dict[str, Any]) -> None:
    seen: dict[tuple[str, str], str] = {}
    for cname, comp in built.items():
        if not isinstance(comp, FMUComponent) or not comp.once_per_process or \
                comp.isolation == "process":
            continue
        key = (str(comp.path.resolve()), comp.info.model_identifier(comp.interface))
        if key in seen:
            raise ScenarioError(scenario.source, f"components.{cname}.fmu",
                                f"{comp.info.name} declares canBeInstantiatedOnlyOncePer"
                                f"Process, and component {seen[key]!r} already uses it in "
                                "this process; host one of them in its own process "
                                "(isolation = \"process\") or use one instance")
        seen[key] = cname


def _check_events(system: System) -> None:
    """Every value an ``[[events]]`` table sets can be set during the run."""
    sc = system.scenario
    connected = {c: {name for name, _ in pairs} for c, pairs in system.sources.items()}
    for ev in sc.events:
        for target, value in ev.values.items():
            cname, _, var = target.partition(".")
            comp = system.components[cname]
            key = f"events[{ev.index}].set.{target}" if target.replace(".", "").replace(
                "_", "").isalnum() else f"events[{ev.index}].set"
            if isinstance(comp, FMUComponent):
                problem = comp.settable_problem(var, value, connected[cname])
            elif system.caps[cname].set_values is None:
                problem = (f"{cname} ({type(comp).__name__}) cannot change parameters during "
                           "a run: it has no set_parameters(dict) method")
            else:
                problem = None
            if problem:
                raise ScenarioError(sc.source, key, problem)


def _check_shared_facts(scenario: Scenario, built: dict[str, Any],
                        caps: dict[str, Capabilities]) -> None:
    """Facts that components must agree on (each lists its own in ``shared_facts``, e.g.
    the reference trajectory of a controller and of the reference component): a
    component that was not told the fact (it holds its default) and another holding a
    different value are refused. Components each given their own value in their
    ``parameters`` table may differ: several robots, each with its own trajectory."""
    holders: dict[str, list[tuple[str, Any, bool]]] = {}
    for cname, comp in built.items():
        told = scenario.components[cname].parameters
        for fact in caps[cname].shared_facts:
            value = getattr(comp, fact, None)  # the fact itself: the component named it
            mine = fact in told
            for other, held, theirs in holders.get(fact, ()):
                if mine and theirs or held == value:
                    continue
                raise ScenarioError(scenario.source, f"components.{cname}.parameters.{fact}",
                                    f"{cname} and {other} hold different {fact} values "
                                    f"({value!r} vs {held!r}); state it once in [shared] "
                                    "so that every component uses the same, or give each "
                                    "its own in its parameters")
            holders.setdefault(fact, []).append((cname, value, mine))


def _feedthrough(comp, cap: Capabilities) -> dict[str, tuple[str, ...]]:
    # Undeclared: none. A sampled component samples its inputs as they stand when it
    # runs (before the continuous components' inputs change at that instant), so it
    # closes no loop unless it declares otherwise.
    return {o: tuple(cap.feedthrough.get(o, ())) for o in comp.outputs}


def _expand(comp, var: str, names: tuple[str, ...]) -> list[str] | None:
    """``[var]`` when ``var`` is one of ``names``; the array's elements when ``var`` is
    an array's base name; None otherwise."""
    if var in names:
        return [var]
    elems = [n for n in names if n.startswith(var + "[") and n.endswith("]")]
    return elems or None


def _suffix(name: str, base: str) -> str:
    return name[len(base):]


def _not_exchanged(cap: Capabilities, var: str) -> str | None:
    reasons = cap.not_exchanged
    if var in reasons:
        return reasons[var]
    for n, why in reasons.items():
        if n.startswith(var + "["):
            return why
    return None


def _wire(system: System) -> None:
    sc = system.scenario
    src = sc.source
    kinds: dict[str, dict[str, str]] = {}
    for cname, comp in system.components.items():
        outs = list(comp.outputs)
        cap = system.caps[cname]
        kinds[cname] = dict(cap.kinds)
        for k in kinds[cname].values():
            if k not in KINDS:
                raise ScenarioError(src, f"components.{cname}", f"a variable of kind {k!r}; "
                                    f"expected one of {list(KINDS)}")
        record = sc.components[cname].record
        keep: set[str] = set(outs)
        if record is not None:
            keep = set()
            for i, r in enumerate(record):
                elems = _expand(comp, r, tuple(outs))
                if elems is None:
                    why = _not_exchanged(cap, r)
                    raise ScenarioError(src, f"components.{cname}.record[{i}]", why or
                                        f"{cname} has no output {r!r}; expected one of {outs}")
                keep.update(elems)
        system.outputs[cname] = outs
        system.feedthrough[cname] = _feedthrough(comp, cap)
        for var in outs:
            if var in keep:
                system.recorded.append(len(system.signals))
            system.index[f"{cname}.{var}"] = len(system.signals)
            system.signals.append(f"{cname}.{var}")
            system.kinds.append(kinds[cname][var])
        system.sources[cname] = []
    seen_inputs: dict[str, int] = {}
    for i, (fc, fv, tc, tv) in enumerate(sc.connections):
        key = f"connections[{i}]"
        fcomp, tcomp = system.components[fc], system.components[tc]
        f_elems = _expand(fcomp, fv, tuple(fcomp.outputs))
        if f_elems is None:
            extra = ""
            if _expand(fcomp, fv, tuple(fcomp.inputs)):
                extra = f" ({fv!r} is an input of {fc}, a connection goes output -> input)"
            why = _not_exchanged(system.caps[fc], fv)
            raise ScenarioError(src, key, why or f"{fc} has no output {fv!r}{extra}; "
                                f"expected one of {list(fcomp.outputs)}")
        t_elems = _expand(tcomp, tv, tuple(tcomp.inputs))
        if t_elems is None:
            extra = ""
            if _expand(tcomp, tv, tuple(tcomp.outputs)):
                extra = f" ({tv!r} is an output of {tc}, a connection goes output -> input)"
            why = _not_exchanged(system.caps[tc], tv)
            raise ScenarioError(src, key, why or f"{tc} has no input {tv!r}{extra}; "
                                f"expected one of {list(tcomp.inputs)}")
        if len(f_elems) > 1 or len(t_elems) > 1:
            if [_suffix(e, fv) for e in f_elems] != [_suffix(e, tv) for e in t_elems]:
                raise ScenarioError(src, key, f"{fc}.{fv} ({len(f_elems)} elements) and "
                                    f"{tc}.{tv} ({len(t_elems)} elements) are arrays of "
                                    "different shapes; connect arrays of equal shape, or "
                                    "single elements such as name[1]")
        for fe, te in zip(f_elems, t_elems):
            fk, tk = kinds[fc][fe], kinds[tc][te]
            if not (fk == tk or (fk == "integer" and tk == "real")):
                ftype = system.caps[fc].fmi_types.get(fe, fk)
                ttype = system.caps[tc].fmi_types.get(te, tk)
                raise ScenarioError(src, key, f"{fc}.{fe} ({ftype}) -> {tc}.{te} ({ttype}): "
                                    f"a {tk} input takes {tk} outputs"
                                    + (" (or integer ones)" if tk == "real" else "")
                                    + f", not {fk} ones")
            target = f"{tc}.{te}"
            if target in seen_inputs:
                raise ScenarioError(src, key, f"input {target!r} is already connected by "
                                    f"connections[{seen_inputs[target]}]; an input takes one "
                                    "source")
            seen_inputs[target] = i
            system.sources[tc].append((te, system.index[f"{fc}.{fe}"]))
    for cname, comp in system.components.items():
        if isinstance(comp, FMUComponent) or not system.caps[cname].sampled:
            continue  # plant inputs have start values; leaving one open is allowed
        connected = {name for name, _ in system.sources[cname]}
        optional = system.caps[cname].optional_inputs
        missing = [n for n in comp.inputs if n not in connected and n not in optional]
        if missing:
            raise ScenarioError(src, "connections", f"input(s) {missing} of component "
                                f"{cname!r} are not connected; expected a connection "
                                f"[\"<component>.<output>\", \"{cname}.{missing[0]}\"] "
                                f"for each")


def me_groups(system: System) -> list:
    """Group the model-exchange FMUs that are connected to each other (each group is
    integrated by one solver, :mod:`wmr_cosim.master.model_exchange`).

    Raises
    ------
    ScenarioError
        When connected model-exchange FMUs have different steps, or one is isolated in
        a process of its own (its right-hand side would cross a pipe at every
        evaluation: refused rather than slow).
    """
    sc = system.scenario
    me = [c for c, comp in system.components.items()
          if isinstance(comp, FMUComponent) and comp.model_exchange]
    if not me:
        return []
    from wmr_cosim.master.model_exchange import (
        MEGroup,  # only now: it loads FMPy's SUNDIALS bindings
    )
    parent = {c: c for c in me}

    def find(c):
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    links = []
    for fc, _fv, tc, _tv in sc.connections:
        if fc in parent and tc in parent:
            parent[find(fc)] = find(tc)
    for fc, fv, tc, tv in sc.connections:
        if fc in parent and tc in parent:
            links.append((fc, fv, tc, tv))
    groups: dict[str, list[str]] = {}
    for c in me:
        groups.setdefault(find(c), []).append(c)
    out = []
    for members in groups.values():
        steps = {sc.components[c].ticks for c in members}
        if len(steps) > 1:
            raise ScenarioError(sc.source, f"components.{members[1]}.step", "model-exchange "
                                f"FMUs connected to each other ({', '.join(members)}) are "
                                "integrated together and need the same step")
        for c in members:
            if system.components[c].isolation == "process":
                raise ScenarioError(sc.source, f"components.{c}.isolation", "a model-exchange "
                                    "FMU is integrated by the master's solver, which calls it "
                                    "at every evaluation; expected isolation = \"none\" "
                                    "(co-simulation FMUs can be isolated)")
        comps = [system.components[c] for c in members]
        index = {c: i for i, c in enumerate(members)}
        expanded = []
        for fc, fv, tc, tv in links:
            if fc in index and tc in index:
                f_elems = _expand(comps[index[fc]], fv, tuple(comps[index[fc]].outputs))
                t_elems = _expand(comps[index[tc]], tv, tuple(comps[index[tc]].inputs))
                expanded += [(index[fc], fe, index[tc], te) for fe, te in zip(f_elems, t_elems)]
        group = MEGroup(comps, expanded)
        for comp in comps:
            comp.group = group
        out.append(group)
    return out


def find_loops(system: System) -> list[Loop]:
    """The algebraic loops of a wired system (cycles of direct-feedthrough paths).

    Nodes are outputs; ``a.y -> b.z`` when ``a.y`` is connected to an input of ``b``
    that ``b.z`` depends on directly. Each strongly connected set of more than one
    output (or an output feeding itself) is a loop.
    """
    consumers: dict[int, list[tuple[str, str]]] = {}
    for tc, pairs in system.sources.items():
        for te, idx in pairs:
            consumers.setdefault(idx, []).append((tc, te))
    edges: dict[int, list[int]] = {}
    for i in range(len(system.signals)):
        out = []
        for tc, te in consumers.get(i, ()):
            for o, deps in system.feedthrough[tc].items():
                if te in deps:
                    out.append(system.index[f"{tc}.{o}"])
        edges[i] = out
    sccs = _tarjan(len(system.signals), edges)
    order = list(system.components)
    loops = []
    for comp_nodes in sccs:
        if len(comp_nodes) == 1 and comp_nodes[0] not in edges[comp_nodes[0]]:
            continue
        names = sorted((system.signals[i] for i in comp_nodes),
                       key=lambda s: (order.index(s.split(".")[0]), s))
        members = sorted({s.split(".")[0] for s in names}, key=order.index)
        loops.append(Loop(components=members, signals=names))
    return loops


def _tarjan(n: int, edges: dict[int, list[int]]) -> list[list[int]]:
    """Strongly connected components (iterative Tarjan)."""
    index = [None] * n
    low = [0] * n
    on_stack = [False] * n
    stack: list[int] = []
    out: list[list[int]] = []
    counter = 0
    for root in range(n):
        if index[root] is not None:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on_stack[v] = True
            succ = edges.get(v, [])
            if i < len(succ):
                work.append((v, i + 1))
                w = succ[i]
                if index[w] is None:
                    work.append((w, 0))
                elif on_stack[w]:
                    low[v] = min(low[v], index[w])
                continue
            if low[v] == index[v]:
                scc = []
                while True:
                    w = stack.pop()
                    on_stack[w] = False
                    scc.append(w)
                    if w == v:
                        break
                out.append(scc)
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return out
