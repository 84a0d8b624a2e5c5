"""Build the components a scenario names and check how they are connected.

This is the second half of the scenario check: it needs the components themselves
(an FMU's model description, a Python component's ``inputs`` and ``outputs``), and it
still runs before the first step, so every problem is a :class:`ScenarioError`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from .adapters import FMUComponent, load_python_component, resolve_fmu
from .errors import ScenarioError
from .scenario import Scenario

__all__ = ["System", "build_system"]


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
    recorded : list of int
        Bus indices of the recorded signals (every output unless a component's
        ``record`` list names fewer), in bus order.
    index : dict of str to int
        Position of each signal on the bus.
    sources : dict of str to list of (str, int)
        For each component, its connected inputs as ``(input name, bus index)``.
    """

    scenario: Scenario
    components: dict[str, Any]
    signals: list[str] = field(default_factory=list)
    index: dict[str, int] = field(default_factory=dict)
    sources: dict[str, list[tuple[str, int]]] = field(default_factory=dict)
    outputs: dict[str, list[str]] = field(default_factory=dict)
    recorded: list[int] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)

    @property
    def recorded_signals(self) -> list[str]:
        """Names of the recorded signals: the columns of ``signals.csv`` after ``time``."""
        return [self.signals[i] for i in self.recorded]

    def terminate(self) -> None:
        """Terminate every component, ignoring failures of the ones already broken."""
        for comp in self.components.values():
            try:
                comp.terminate()
            except Exception:  # terminate must not hide the error that stopped the run
                pass


def build_system(scenario: Scenario) -> System:
    """Instantiate the scenario's components (not yet initialised) and check the wiring.

    Raises
    ------
    ScenarioError
        Unknown variables, connections between wrong causalities, unconnected inputs of
        Python components, bad parameters, files that are not FMUs.
    """
    src = scenario.source
    built: dict[str, Any] = {}
    try:
        for cname in scenario.order:
            spec = scenario.components[cname]
            if spec.kind == "fmu":
                path = resolve_fmu(spec.target, scenario.base_dir)
                if path.is_dir():
                    raise ScenarioError(src, f"components.{cname}.fmu", f"{str(path)!r} is a "
                                        "folder; expected an .fmu file (an FMU is a zip "
                                        "archive: zip an extracted FMU's contents)")
                comp = FMUComponent(path, cname, spec.parameters, spec.map, src,
                                    retries=spec.retries)
                built[cname] = comp
            else:
                if spec.map:
                    raise ScenarioError(src, f"components.{cname}.map",
                                        "map is for FMUs; a Python component uses its own names")
                built[cname] = _python_component(spec.target, spec.parameters, cname, src)
        system = System(scenario=scenario, components=built)
        _wire(system)
    except BaseException:
        for comp in built.values():
            try:
                comp.terminate()
            except Exception:
                pass
        raise
    return system


def _python_component(target: str, parameters: dict[str, Any], cname: str, src: str):
    """:func:`load_python_component`, with any failure of the user's code as a ScenarioError.

    The module's import may raise anything (a SyntaxError, an error at import time) and
    so may the constructor when given odd parameters; both are bad input, found before
    the run, so they are refused like every other scenario problem.
    """
    try:
        return load_python_component(target, parameters, cname, src)
    except ScenarioError:
        raise
    except Exception as exc:
        module = target.partition(":")[0]
        if module in sys.modules:
            key, what = f"components.{cname}.parameters", f"{target} refused its parameters"
        else:
            key, what = f"components.{cname}.type", f"importing {module!r} failed"
        raise ScenarioError(src, key, f"{what} ({type(exc).__name__}: {exc})") from None


def _wire(system: System) -> None:
    sc = system.scenario
    src = sc.source
    for cname, comp in system.components.items():
        outs = list(comp.outputs)
        record = sc.components[cname].record
        if record is not None:
            for i, r in enumerate(record):
                if r not in outs:
                    raise ScenarioError(src, f"components.{cname}.record[{i}]",
                                        f"{cname} has no output {r!r}; expected one of {outs}")
        system.outputs[cname] = outs
        keep = set(outs if record is None else record)
        for var in outs:
            if var in keep:
                system.recorded.append(len(system.signals))
            system.index[f"{cname}.{var}"] = len(system.signals)
            system.signals.append(f"{cname}.{var}")
            system.kinds.append("real")
        system.sources[cname] = []
    for i, (fc, fv, tc, tv) in enumerate(sc.connections):
        key = f"connections[{i}]"
        fcomp, tcomp = system.components[fc], system.components[tc]
        if fv not in fcomp.outputs:
            extra = ""
            if fv in getattr(fcomp, "inputs", ()):
                extra = f" ({fv!r} is an input of {fc}, a connection goes output -> input)"
            raise ScenarioError(src, key, f"{fc} has no output {fv!r}{extra}; "
                                f"expected one of {list(fcomp.outputs)}")
        if tv not in tcomp.inputs:
            extra = ""
            if tv in tcomp.outputs:
                extra = f" ({tv!r} is an output of {tc}, a connection goes output -> input)"
            raise ScenarioError(src, key, f"{tc} has no input {tv!r}{extra}; "
                                f"expected one of {list(tcomp.inputs)}")
        system.sources[tc].append((tv, system.index[f"{fc}.{fv}"]))
    for cname, comp in system.components.items():
        if isinstance(comp, FMUComponent) or not getattr(comp, "sampled", True):
            continue  # plant inputs have start values; leaving one open is allowed
        connected = {name for name, _ in system.sources[cname]}
        optional = set(getattr(comp, "optional_inputs", ()))
        missing = [n for n in comp.inputs if n not in connected and n not in optional]
        if missing:
            raise ScenarioError(src, "connections", f"input(s) {missing} of component "
                                f"{cname!r} are not connected; expected a connection "
                                f"[\"<component>.<output>\", \"{cname}.{missing[0]}\"] "
                                f"for each")
