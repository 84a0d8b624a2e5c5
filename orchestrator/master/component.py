"""The component interface every co-simulation participant offers the master.

A component is any object with the attributes and methods of :class:`Component`; it need
not inherit from anything (``components/`` never imports this package). The master calls,
in this order::

    initialize(t0, step)              once, before the first step
    set_inputs({name: value}) -> do_step(t, h) -> get_outputs()   at each of its steps
    terminate()                       once, also after a failure

Two kinds of timing exist, told by the boolean attribute ``sampled``:

- ``sampled = True`` (controllers, references, disturbances): ``do_step(t, h)`` reads the
  inputs at time ``t`` and sets outputs that hold over ``[t, t + h)``; they are visible to
  the other components at time ``t`` already.
- ``sampled = False`` (plants, every FMU): ``do_step(t, h)`` integrates from ``t`` to
  ``t + h`` with the inputs held; the outputs then describe time ``t + h`` and the master
  publishes them when its clock reaches ``t + h``.

Optional attributes the engine reads when present, once per component when the system
is built (:func:`capabilities`; :class:`Capabilities` lists them all):

- ``events``: a list of dicts ``{"time": s, "component": name, "kind": str, "message": str}``
  that the component appends to (solver fallbacks, warnings); they end up in
  ``metrics.json``.
- ``step_times``: a list of the wall-clock seconds each ``do_step`` took (controllers), for
  ``controller_step_ms_median`` and ``controller_step_ms_p99``.
- ``get_output_values()``: the outputs as a sequence in the order of ``outputs``, and
  ``input_setter(names)``: a function that takes input values in the order of ``names``.
  Fast paths that spare building a dict per exchange (the FMU adapter has both); without
  them the master uses ``get_outputs`` and ``set_inputs``, with the same effect.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

__all__ = ["Capabilities", "Component", "capabilities", "join"]


@runtime_checkable
class Component(Protocol):
    """Structural type of a co-simulation component (see the module docstring)."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    sampled: bool

    def initialize(self, t0: float, step: float) -> None:
        """Prepare for a run starting at ``t0`` (s) with communication step ``step`` (s)."""

    def set_inputs(self, values: Mapping[str, float]) -> None:
        """Set input values by name (SI units); called before every ``do_step``."""

    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` (s)."""

    def get_outputs(self) -> dict[str, float]:
        """Current output values by name (SI units)."""

    def terminate(self) -> None:
        """Release resources; called once at the end, also after a failure."""


@dataclass(frozen=True)
class Capabilities:
    """What a component offers beyond :class:`Component`, resolved once per component.

    Every optional attribute the engine reads is read here, when the system is built,
    and nowhere else; each field says which attribute gives it and what its absence
    means.

    Attributes
    ----------
    sampled : bool
        ``sampled`` (default False: continuous).
    kinds : mapping of str to str
        ``kinds``: value kind of each input and output (default ``real``).
    feedthrough : mapping of str to tuple of str
        ``feedthrough``: output -> the inputs it depends on directly (default none).
    optional_inputs : frozenset of str
        ``optional_inputs``: inputs that need no connection (sampled components).
    fmi_types, not_exchanged : mapping of str to str
        ``fmi_types`` (a variable's FMI type, for connection checks) and
        ``not_exchanged`` (why a variable cannot be connected), FMUs.
    shared_facts : tuple of str
        ``shared_facts``: attributes that every component stating them must agree on.
    holds_inputs : bool
        ``holds_inputs``: inputs keep their values between calls, so unchanged ones need
        no call (FMUs).
    reread_after_set : bool
        ``reread_after_set`` (default True): outputs may be read again after an input is
        set at the same instant (False: an FMI 3 co-simulation FMU in Step Mode).
    stateful : bool
        ``get_state()`` and ``set_state(state)``: a step can be repeated (loops).
    parallel : bool
        ``start_step(t, h)`` and ``finish_step()``: the step runs elsewhere meanwhile.
    model_exchange : bool or None
        ``model_exchange``: an FMU integrated by the master (None: not an FMU).
    can_save_state : bool
        ``can_save_state``: a co-simulation FMU that can save and restore its state
        (step control, retries).
    variable_step : bool
        ``variable_step`` (default True): takes communication steps of any size.
    set_values : callable or None
        ``set_values(mapping)`` (tunable values during the run), else
        ``set_parameters(mapping)``: what scenario events call.
    exit_initialization, native_job, ready : callable or None
        ``exit_initialization()``, ``native_job()`` (a job for the C batch stepper, or
        None), ``ready()`` (a component in another process that is started in parallel
        and joined here).
    output_values : callable or None
        ``get_output_values()``: outputs as a sequence in the order of ``outputs``.
    input_setter : callable or None
        ``input_setter(names)``: a function taking input values in the order of ``names``.
    """

    sampled: bool = False
    kinds: Mapping[str, str] = field(default_factory=dict)
    feedthrough: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    optional_inputs: frozenset[str] = frozenset()
    fmi_types: Mapping[str, str] = field(default_factory=dict)
    not_exchanged: Mapping[str, str] = field(default_factory=dict)
    shared_facts: tuple[str, ...] = ()
    holds_inputs: bool = False
    reread_after_set: bool = True
    stateful: bool = False
    parallel: bool = False
    model_exchange: bool | None = None
    can_save_state: bool = False
    variable_step: bool = True
    set_values: Callable[[Mapping[str, Any]], None] | None = None
    exit_initialization: Callable[[], None] | None = None
    native_job: Callable[[], Any] | None = None
    ready: Callable[[], Any] | None = None
    output_values: Callable[[], Any] | None = None
    input_setter: Callable[[Sequence[str]], Callable] | None = None


def join(comp: Any) -> None:
    """Wait for a component that is being built elsewhere (``ready()``: a component in a
    process of its own, started in parallel with the others); its describing attributes
    (``kinds``, ``feedthrough``...) are known only after it. Others return at once."""
    ready = _callable(comp, "ready")
    if ready is not None:
        ready()


def _callable(comp: Any, name: str) -> Callable | None:
    f = getattr(comp, name, None)
    return f if callable(f) else None


def capabilities(comp: Any) -> Capabilities:
    """Read every optional attribute of ``comp`` once (see :class:`Capabilities`)."""
    names = (*tuple(getattr(comp, "inputs", ())), *tuple(getattr(comp, "outputs", ())))
    kinds = getattr(comp, "kinds", None) or {}
    return Capabilities(
        sampled=bool(getattr(comp, "sampled", False)),
        kinds={n: kinds.get(n, "real") for n in names},
        feedthrough={k: tuple(v) for k, v in (getattr(comp, "feedthrough", None)
                                              or {}).items()},
        optional_inputs=frozenset(getattr(comp, "optional_inputs", ()) or ()),
        fmi_types=dict(getattr(comp, "fmi_types", None) or {}),
        not_exchanged=dict(getattr(comp, "not_exchanged", None) or {}),
        shared_facts=tuple(getattr(comp, "shared_facts", ()) or ()),
        holds_inputs=bool(getattr(comp, "holds_inputs", False)),
        reread_after_set=bool(getattr(comp, "reread_after_set", True)),
        stateful=_callable(comp, "get_state") is not None
        and _callable(comp, "set_state") is not None,
        parallel=_callable(comp, "start_step") is not None,
        model_exchange=getattr(comp, "model_exchange", None),
        can_save_state=bool(getattr(comp, "can_save_state", False)),
        variable_step=bool(getattr(comp, "variable_step", True)),
        set_values=_callable(comp, "set_values") or _callable(comp, "set_parameters"),
        exit_initialization=_callable(comp, "exit_initialization"),
        native_job=_callable(comp, "native_job"),
        ready=_callable(comp, "ready"),
        output_values=_callable(comp, "get_output_values"),
        input_setter=_callable(comp, "input_setter"),
    )
