"""The fixed-step, multi-rate master algorithm.

Time is kept as an integer tick count ``n``; the time of tick ``n`` is
``start_time + n * base_step``, computed afresh each tick so that it never drifts
(3000 ticks of 0.02 s end at exactly 60.0). A component with step ``H = k * base_step``
steps at the ticks that are multiples of ``k``; between its steps its inputs and
outputs are held (zero-order hold).

Order of exchange at tick ``n`` (time ``t``)
-------------------------------------------
1. *Sampled* components (controllers, references, disturbances) due at ``t`` run in the
   scenario's order. Each reads its inputs, then computes outputs that hold over
   ``[t, t + H)``. With ``gauss-seidel`` (default) it reads the newest values: the plant
   outputs *at* ``t`` and the outputs that earlier sampled components produced at ``t``.
   With ``jacobi`` every component reads the values as they were when the tick began.
2. The row of time ``t`` is recorded: every output as it stands at ``t``.
3. *Continuous* components (FMUs, plants) due at ``t`` read their inputs (the sampled
   outputs of step 1, both algorithms) and integrate from ``t`` to ``t + H``.
4. The clock advances. A continuous component's new outputs (time ``t + H``) are
   published when the clock reaches ``t + H``, so nobody sees a value from the future.

So a controller sampling at ``t = k * 0.1`` sees the plant state at exactly that time,
and the voltage it computes drives the plant over ``[t, t + 0.1)`` with no extra delay.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import ComponentError
from .observers import Observer
from .system import System

__all__ = ["Master"]


class Master:
    """Steps a :class:`~orchestrator.system.System`.

    Parameters
    ----------
    system : System
    observers : sequence of Observer
        What each row goes to (:mod:`orchestrator.observers`): every observer gets the
        whole signal bus once per base step.
    """

    def __init__(self, system: System, observers: list[Observer] | tuple = ()) -> None:
        self.system = system
        sc = system.scenario
        self.scenario = sc
        self.observers = list(observers)
        #: Time (s) of the last recorded row, None before the first.
        self.last_recorded: float | None = None
        self.values: list[float] = [0.0] * len(system.signals)
        self.n = 0
        self.events: list[dict[str, Any]] = []
        self.error: BaseException | None = None
        self.initialized = False
        self.closed = False
        #: Set (to a reason) by a signal handler to stop the run at the next tick
        #: boundary, where the recorded rows are consistent.
        self.stop_requested: str | None = None
        self.finished = False
        self.wall_time = 0.0
        names = list(system.components)
        self._entries = []
        for cname in names:
            comp = system.components[cname]
            spec = sc.components[cname]
            out_idx = [system.index[f"{cname}.{v}"] for v in system.outputs[cname]]
            srcs = system.sources[cname]
            self._entries.append(_Entry(cname, comp, spec.ticks, spec.ticks * sc.base_step,
                                        bool(getattr(comp, "sampled", False)), out_idx,
                                        [n for n, _ in srcs], [i for _, i in srcs]))
        for e in self._entries:
            e.bind()
        self._sampled = [e for e in self._entries if e.sampled]
        self._continuous = [e for e in self._entries if not e.sampled]
        self._pending: dict[int, list[_Entry]] = {}
        self._gauss_seidel = sc.algorithm == "gauss-seidel"
        self._recorded_final = False

    # -- clock -----------------------------------------------------------------------
    def time_of(self, n: int) -> float:
        """Time (s) of tick ``n``.

        Computed as ``start + span * n / N`` rather than ``n * base_step``: with decimal
        steps this rounds once instead of accumulating, and tick ``N`` is the stop time
        exactly (140 ticks of 0.01 s end at 1.4, not 1.4000000000000001).
        """
        sc = self.scenario
        return sc.start_time + (sc.stop_time - sc.start_time) * n / sc.n_ticks

    @property
    def time(self) -> float:
        """Current simulation time (s)."""
        return self.time_of(self.n)

    @property
    def n_ticks(self) -> int:
        """Number of base steps of the whole run."""
        return self.scenario.n_ticks

    # -- lifecycle -------------------------------------------------------------------
    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("the simulation is closed (its components are terminated); "
                               "load the scenario again to run it anew")
        if self.error is not None:
            raise RuntimeError(f"the run stopped at t = {self.time:.6g} s: {self.error}")

    def _failed(self, exc: BaseException) -> None:
        """Remember what stopped the run, once, as ``self.error`` and an event."""
        if self.error is not None:
            return
        self.error = exc
        if isinstance(exc, ComponentError):
            self.events.append({"time": exc.time, "component": exc.component,
                                "kind": "error", "message": exc.message})
        else:
            why = str(exc) or "interrupted by the user"
            self.events.append({"time": self.time, "component": "master",
                                "kind": "interrupted", "message": why})

    def initialize(self) -> None:
        """Initialise every component at the start time and publish initial outputs."""
        if self.initialized:
            return
        self._check_open()
        t0 = self.time_of(0)
        for e in self._entries:
            try:
                e.comp.initialize(t0, e.step)
                self._publish(e, t0)
            except ComponentError:
                raise
            except Exception as exc:
                raise ComponentError(e.name, t0, f"initialisation failed: {exc}") from exc
        for o in self.observers:
            o.start(self.system.signals, self.system.kinds, t0)
        self.initialized = True

    def _publish(self, e: _Entry, t: float) -> None:
        vals = e.read()
        if not all(map(math.isfinite, vals)):
            for var, v in zip(e.comp.outputs, vals):
                if not math.isfinite(v):
                    raise ComponentError(e.name, t, f"output {var!r} is {v!r} (not finite)")
        values = self.values
        for idx, v in zip(e.out_idx, vals):
            values[idx] = v

    def _feed(self, e: _Entry, values: list[float]) -> None:
        if e.in_names:
            e.write([values[i] for i in e.in_idx])

    def step(self) -> None:
        """Advance one base step (see the module docstring for the order of exchange)."""
        if not self.initialized:
            self.initialize()
        self._check_open()
        if self.n >= self.n_ticks:
            raise RuntimeError(f"the run is over: t = {self.time} s is the stop time")
        try:
            self._tick(final=False)
        except (ComponentError, KeyboardInterrupt) as exc:
            self._failed(exc)
            raise

    def _tick(self, final: bool) -> None:
        n = self.n
        t = self.time_of(n)
        snapshot = self.values if self._gauss_seidel else list(self.values)
        current = None
        try:
            for e in self._sampled:
                if n % e.ticks == 0:
                    current = e
                    self._feed(e, snapshot)
                    e.comp.do_step(t, e.step)
                    self._publish(e, t)
            current = None
            values = self.values
            for o in self.observers:
                o.record(n, t, values)
            self.last_recorded = t
            if final:
                return
            for e in self._continuous:
                if n % e.ticks == 0:
                    current = e
                    self._feed(e, self.values)
                    e.comp.do_step(t, e.step)
                    self._pending.setdefault(n + e.ticks, []).append(e)
            current = None
            self.n = n + 1
            t_next = self.time_of(self.n)
            for e in self._pending.pop(self.n, ()):
                current = e
                self._publish(e, t_next)
        except ComponentError:
            raise
        except Exception as exc:
            name = current.name if current is not None else "master"
            raise ComponentError(name, t, f"{type(exc).__name__}: {exc}") from exc

    def run_until(self, t_end: float, progress: Callable[[float], None] | None = None) -> None:
        """Step until the clock reaches ``t_end`` (s), rounded to the nearest tick."""
        n_end = min(self.n_ticks, round((t_end - self.scenario.start_time)
                                        / self.scenario.base_step))
        if not self.initialized:
            self.initialize()
        self._check_open()
        start = _time.perf_counter()
        try:
            while self.n < n_end:
                if self.stop_requested:
                    raise KeyboardInterrupt(self.stop_requested)
                self._tick(final=False)
                if progress is not None and self.n % 50 == 0:
                    progress(self.time)
        except (ComponentError, KeyboardInterrupt) as exc:
            self._failed(exc)
            raise
        finally:
            self.wall_time += _time.perf_counter() - start

    def run(self, progress: Callable[[float], None] | None = None) -> bool:
        """Run to the stop time; return True on success.

        A component failure does not raise: it stops the run, becomes an event
        (``kind = "error"``) and ``self.error``; what was recorded so far is kept.
        """
        try:
            if self.error is None:
                self.run_until(self.scenario.stop_time, progress)
                self.finish()
        except (ComponentError, KeyboardInterrupt) as exc:
            self._failed(exc)
        finally:
            self.close()
        return self.error is None

    def finish(self) -> None:
        """Run the sampled components at the stop time and record the last row."""
        self._check_open()
        if self.n == self.n_ticks and not self._recorded_final:
            try:
                self._tick(final=True)
            except ComponentError as exc:
                self._failed(exc)
                raise
            self._recorded_final = True
        self.finished = True

    def close(self) -> None:
        """Close the observers and terminate every component (once; later calls do
        nothing)."""
        if self.closed:
            return
        self.closed = True
        for o in self.observers:
            try:
                o.close()
            except Exception:  # closing one observer must not keep the others open
                pass
        self.system.terminate()

    # -- reading -------------------------------------------------------------------
    def get(self, signal: str) -> float:
        """Current value of ``component.variable``."""
        try:
            return self.values[self.system.index[signal]]
        except KeyError:
            raise KeyError(f"no signal {signal!r}; expected one of {self.system.signals}") \
                from None

    def all_events(self) -> list[dict[str, Any]]:
        """Events of the master and of every component that keeps an ``events`` list.

        Sorted by time. Each event is tagged with the component's name in the scenario
        (a component cannot know what the scenario calls it). Tolerant of what user
        components keep there (plain strings, dicts without a time), so that an odd
        event can never stop ``metrics.json`` from being written.
        """
        events = []
        for e in self._entries:
            try:
                items = list(getattr(e.comp, "events", None) or ())
            except Exception:
                continue
            for ev in items:
                ev = dict(ev) if isinstance(ev, dict) else {"kind": "message",
                                                             "message": str(ev)}
                ev["component"] = e.name
                events.append(ev)
        events.extend(dict(ev) for ev in self.events)
        return sorted(events, key=_event_time)

    def step_times(self, component: str) -> np.ndarray:
        """Wall seconds of each ``do_step`` of a component that records ``step_times``."""
        comp = self.system.components.get(component)
        return np.asarray(getattr(comp, "step_times", []) or [], dtype=float)


def _event_time(ev: dict[str, Any]) -> float:
    try:
        return float(ev.get("time", 0.0))
    except (TypeError, ValueError):
        return 0.0


class _Entry:
    __slots__ = ("name", "comp", "ticks", "step", "sampled", "out_idx", "in_names", "in_idx",
                 "read", "write")

    def __init__(self, name, comp, ticks, step, sampled, out_idx, in_names, in_idx):
        self.name = name
        self.comp = comp
        self.ticks = ticks
        self.step = step
        self.sampled = sampled
        self.out_idx = out_idx
        self.in_names = in_names
        self.in_idx = in_idx
        self.read = self.write = None

    def bind(self) -> None:
        """Choose how outputs are read and inputs written, once per run.

        A component may offer ``get_output_values()`` (outputs in the order of
        ``outputs``) and ``input_setter(names)`` (a function taking values in the order
        of ``names``); the FMU adapter does, which spares a dict per exchange. Any other
        component goes through ``get_outputs()`` and ``set_inputs(dict)``.
        """
        comp = self.comp
        fast_read = getattr(comp, "get_output_values", None)
        if callable(fast_read):
            self.read = fast_read
        else:
            names = tuple(comp.outputs)
            get = comp.get_outputs

            def read():
                outs = get()
                return [outs[n] for n in names]

            self.read = read
        setter = getattr(comp, "input_setter", None)
        if callable(setter) and self.in_names:
            self.write = setter(tuple(self.in_names))
        else:
            names_in, set_inputs = tuple(self.in_names), comp.set_inputs
            self.write = lambda vals: set_inputs(dict(zip(names_in, vals)))
