"""The fixed-step, multi-rate master algorithm.

Time is kept as an integer tick count ``n``; the time of tick ``n`` is
``start_time + (stop_time - start_time) * n / N``, computed afresh each tick so that it
never drifts (3000 ticks of 0.02 s end at exactly 60.0). A component with step
``H = k * base_step`` steps at the ticks that are multiples of ``k``; between its steps
its inputs and outputs are held (zero-order hold).

Initialisation
--------------
Every component is initialised (FMUs: instantiated, parameters set, in initialisation
mode). Then the connected inputs of the continuous components are set from their
sources' initial outputs in the order of the direct-feedthrough dependencies, their
outputs read again (so an output that depends on an input, such as a motor current on
its voltage, shows the connected value), algebraic loops iterated as below, and the
FMUs leave initialisation mode.

Order of exchange at tick ``n`` (time ``t``)
-------------------------------------------
1. *Sampled* components (controllers, references, disturbances) due at ``t`` run in the
   scenario's order. Each reads its inputs, then computes outputs that hold over
   ``[t, t + H)``. With ``gauss-seidel`` (default) it reads the newest values: the plant
   outputs *at* ``t`` and the outputs that earlier sampled components produced at ``t``.
   With ``jacobi`` every component reads the values as they were when the tick began.
2. *Continuous* components (FMUs, plants) due at ``t`` get their inputs (the values of
   step 1, both algorithms; among themselves in order under Gauss-Seidel, as they stood
   after step 1 under Jacobi); an output that depends directly on a changed input is
   read again, so the row of ``t`` is consistent.
3. Algebraic loops (cycles of direct-feedthrough paths, see :mod:`wmr_cosim.master.system`)
   are solved at ``t`` by fixed-point iteration over the loop's components: each
   re-evaluates with the newest values (a sampled one from its state before its step
   at ``t``, which it must be able to save and restore) until no loop signal changes by
   more than ``loop_tolerance * (1 + |value|)``, with relaxation ``loop_relaxation``, or
   ``loop_max_iterations`` is reached (an event says so; the last iterate is used).
   With ``loops = "delay"`` no iteration happens: a value read before it is updated
   carries a one-step delay, on purpose.
4. The row of time ``t`` is recorded: every output as it stands at ``t``.
5. Continuous components due at ``t`` integrate from ``t`` to ``t + H``.
6. The clock advances. A continuous component's new outputs (time ``t + H``) are
   published when the clock reaches ``t + H``, so nobody sees a value from the future.

So a controller sampling at ``t = k * 0.1`` sees the plant state at exactly that time,
and the voltage it computes drives the plant over ``[t, t + 0.1)`` with no extra delay.

Parallel work within a tick
---------------------------
Neither changes a value (tests check bit-identity with one-after-the-other):

- In step 1, a Python component in a process of its own
  (:mod:`wmr_cosim.hosting.python_host`) is sent its step and the master goes on; its reply
  is collected before anything that reads its outputs at ``t`` runs (under Gauss-Seidel;
  nothing does under Jacobi) and before step 2, so up to ``workers`` such steps run at
  once.
- In step 5, the co-simulation FMUs in this process whose outputs are all reals are
  stepped by the C batch stepper (:mod:`wmr_cosim.hosting.fmi.native`), one call per thread
  for each rate; their inputs were all set in step 2 and no step reads another's
  outputs, so they may run at the same time. Instances of an FMU file not known to be
  reentrant stay on one thread.

Error-controlled communication steps
-----------------------------------
With ``simulation.step_control``, the co-simulation FMUs that can save their state and
take any step size, and that feed each other, step as one coupled set: after a step the
values they exchange are compared with their linear extrapolation from the previous
step, and a step whose difference exceeds ``atol + rtol * |value|`` is redone from the
saved FMU states as two half steps with an exchange in between (recursively, at most
``max_depth`` halvings). Inputs from other components stay held; sampled components
(controllers) keep their fixed grid, and so do the recorded rows. Rejected steps are
counted (``rejected_steps`` in ``metrics.json``). PyFMI's error-controlled master and
OMSimulator's ``wc_mav`` are the models.

A component that asks to end the simulation (an FMU's terminate request,
:class:`~wmr_cosim.errors.StopRequested`) ends the run normally: a last row is
recorded at the time it reached (its outputs then, the others as they stood), an event
names it, and the run counts as completed.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
from wmr_cosim.errors import ComponentError, ScenarioError, StopRequested
from wmr_cosim.hosting.cores import usable_cores
from wmr_cosim.master.manipulators import ScenarioEvents
from wmr_cosim.master.system import System
from wmr_cosim.output.observers import Observer, picker

__all__ = ["Master"]


def _what(exc: BaseException) -> str:
    """What a component raised, as the run's error gives it."""
    if isinstance(exc, SystemExit):
        return (f"SystemExit({exc.code!r}) raised inside the component: a component cannot "
                "end the program; the run ends here")
    return f"{type(exc).__name__}: {exc}"


class Master:
    """Steps a :class:`~wmr_cosim.master.system.System`.

    Parameters
    ----------
    system : System
    observers : sequence of Observer
        What each row goes to (:mod:`wmr_cosim.output.observers`): every observer gets the
        whole signal bus once per base step.

    Raises
    ------
    ScenarioError
        When a sampled component sits on an algebraic loop that is to be iterated but
        cannot save and restore its state.
    """

    def __init__(self, system: System, observers: list[Observer] | tuple = ()) -> None:
        self.system = system
        sc = system.scenario
        self.scenario = sc
        #: (start_time, stop_time - start_time, n_ticks) of :meth:`time_of`, looked up
        #: twice a tick.
        self._clock = (sc.start_time, sc.stop_time - sc.start_time, sc.n_ticks)
        self.observers = list(observers)
        #: Time (s) of the last recorded row, None before the first.
        self.last_recorded: float | None = None
        self.values: list[Any] = [0.0] * len(system.signals)
        self.n = 0
        self.events: list[dict[str, Any]] = []
        self.error: BaseException | None = None
        self.stop_request: StopRequested | None = None
        self.initialized = False
        self.closed = False
        #: Set (to a reason) by a signal handler to stop the run at the next tick
        #: boundary, where the recorded rows are consistent.
        self.stop_requested: str | None = None
        self.finished = False
        self.wall_time = 0.0
        #: Set by a supervisor: told which component is being called (see
        #: :class:`wmr_cosim.cli.supervise.Beacon`).
        self.beacon = None
        self._entries = []
        for cname, comp in system.components.items():
            spec = sc.components[cname]
            out_idx = [system.index[f"{cname}.{v}"] for v in system.outputs[cname]]
            srcs = system.sources[cname]
            self._entries.append(_Entry(cname, comp, system.caps[cname], spec.ticks,
                                        spec.ticks * sc.base_step, out_idx,
                                        [n for n, _ in srcs], [i for _, i in srcs],
                                        [system.kinds[i] for i in out_idx],
                                        system.feedthrough[cname]))
        for i, e in enumerate(self._entries):
            e.index = i
            e.bind()
        self._sampled = [e for e in self._entries if e.sampled]
        self._continuous = [e for e in self._entries if not e.sampled]
        # Under Jacobi the values as they were when the tick began are copied for the
        # components that read them; a side where nobody reads inputs needs no copy.
        self._sampled_read = any(e.in_idx for e in self._sampled)
        self._continuous_read = any(e.in_idx for e in self._continuous)
        self._pending: dict[int, list[_Entry]] = {}
        self._plans: list = []
        #: components in processes of their own whose steps may run at once
        self._max_parallel = sc.workers or usable_cores()
        self._pending_batches: dict[int, list] = {}
        self._stepped: list[_Entry] = []
        self._gauss_seidel = sc.algorithm == "gauss-seidel"
        self._recorded_final = False
        self._loops = self._prepare_loops()
        #: Steps redone from saved states by the step control.
        self.rejected_steps = 0
        self._controlled: list[_Entry] = []
        self._coupled: list[int] = []
        self._slope: dict[int, float] = {}
        if sc.step_control is not None:
            self._prepare_step_control()
        #: The scenario's [[events]]: a manipulator applied at the start of each tick.
        self._scenario_events = ScenarioEvents(
            sc.events, {e.name: e.cap.set_values for e in self._entries})
        self._current: _Entry | None = None

    def _prepare_loops(self) -> list[_LoopPlan]:
        settings = self.scenario.loops
        if settings.mode != "iterate":
            return []
        by_name = {e.name: e for e in self._entries}
        plans = []
        for lp in self.system.loops:
            members = [by_name[c] for c in lp.components]
            for e in members:
                if not e.cap.reread_after_set:
                    raise ScenarioError(self.scenario.source, f"components.{e.name}",
                                        f"{e.name} is on the algebraic loop {lp.describe()}, "
                                        "and as an FMI 3.0 co-simulation FMU in Step Mode it "
                                        "cannot give new outputs for new inputs within one "
                                        "communication point; set simulation.loops = "
                                        '"delay" to break the loop with a one-step delay')
                if e.sampled and not e.cap.stateful:
                    raise ScenarioError(self.scenario.source, f"components.{e.name}",
                                        f"{e.name} is on the algebraic loop {lp.describe()} "
                                        "and is sampled, so iterating the loop repeats its "
                                        "step at one instant; that needs get_state() and "
                                        "set_state(state) on the component. Implement them, "
                                        "or set simulation.loops = \"delay\"")
                e.in_loop = True
            idx = [self.system.index[s] for s in lp.signals]
            real = [self.system.kinds[i] == "real" for i in idx]
            plans.append(_LoopPlan(lp.describe(), members, idx, real))
        return plans

    def _prepare_step_control(self) -> None:
        sc = self.scenario
        # Co-simulation FMUs that can save their state (model-exchange FMUs control their
        # own integration error; Python components are not rolled back).
        ctl = [e for e in self._continuous
               if e.cap.model_exchange is False and e.cap.can_save_state]
        refused = [e.name for e in ctl if not e.cap.variable_step]
        if refused:
            raise ScenarioError(sc.source, "simulation.step_control", f"{refused[0]} cannot "
                                "take steps of other sizes (canHandleVariableCommunicationStep"
                                "Size = false), which step control needs")
        names = {e.name for e in ctl}
        coupled = sorted({i for e in ctl for _, i in self.system.sources[e.name]
                          if self.system.signals[i].split(".")[0] in names
                          and self.system.kinds[i] == "real"})
        if ticks := {e.ticks for e in ctl}:
            if len(ticks) > 1:
                raise ScenarioError(sc.source, "simulation.step_control", "the co-simulation "
                                    "FMUs under step control need one communication step; "
                                    f"found {sorted(t * sc.base_step for t in ticks)} s")
        self._controlled = ctl if coupled else []
        self._coupled = coupled

    # -- clock -----------------------------------------------------------------------
    def time_of(self, n: int) -> float:
        """Time (s) of tick ``n``.

        Computed as ``start + span * n / N`` rather than ``n * base_step``: with decimal
        steps this rounds once instead of accumulating, and tick ``N`` is the stop time
        exactly (140 ticks of 0.01 s end at 1.4, not 1.4000000000000001).
        """
        start, span, n_ticks = self._clock
        return start + span * n / n_ticks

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

    def record_failure(self, exc: BaseException) -> None:
        """Record ``exc`` as what stopped the run (a crash during initialisation: the
        run has failed, and its results say so)."""
        self._failed(exc)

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
        """Initialise every component, exchange the initial values and publish them."""
        if self.initialized:
            return
        self._check_open()
        t0 = self.time_of(0)
        current = None
        beacon = self.beacon  # a supervisor names the component a crash happened in
        try:
            for e in self._entries:
                current = e
                if beacon is not None:
                    beacon.mark(0, e.index)
                e.comp.initialize(t0, e.step)
                self._publish(e, t0)
            # Continuous components get their connected inputs while still initialising,
            # in dependency order: a source's initial outputs first, then its consumers.
            for e in self._init_order():
                current = e
                self._feed(e, self.values, force=True)
                self._publish(e, t0)
            for plan in self._loops:
                self._iterate(plan, 0, t0, initial=True)
            for e in self._entries:
                current = e
                exit_init = e.cap.exit_initialization
                if exit_init is not None:
                    if beacon is not None:
                        beacon.mark(0, e.index)
                    exit_init()
            # Read only once everyone has left initialisation (a model-exchange group
            # starts, with its initial event iteration, when its last member leaves).
            for e in self._entries:
                current = e
                self._publish(e, t0)
            current = None
        except (ComponentError, ScenarioError):
            raise
        except (Exception, SystemExit) as exc:  # a component's sys.exit() ends its run only
            name = current.name if current is not None else "master"
            raise ComponentError(name, t0, f"initialisation failed: {_what(exc)}") from exc
        if beacon is not None:
            beacon.clear()
        self._prepare_batches()
        for o in self.observers:
            o.start(self.system.signals, self.system.kinds, t0)
        self.initialized = True

    def _prepare_batches(self) -> None:
        """Co-simulation FMUs the C batch stepper can step (:mod:`wmr_cosim.hosting.fmi.native`),
        grouped by rate; each group is stepped by one call per thread per tick."""
        from wmr_cosim.hosting.fmi.native import BatchPlan, stepper

        self._plans = []
        self._stepped = list(self._continuous)
        candidates: dict[int, list[tuple[_Entry, dict]]] = {}
        for e in self._continuous:
            if e in self._controlled:
                continue
            job = e.cap.native_job
            part = job() if job is not None else None
            if part is not None:
                candidates.setdefault(e.ticks, []).append((e, part))
        if not candidates or stepper() is None:
            return
        cores = usable_cores()
        for ticks, pairs in candidates.items():
            n = len(pairs)
            workers = self.scenario.workers or (min(cores, n // 4) if n >= 8 else 1)
            plan = BatchPlan([p for _, p in pairs], min(max(1, workers), n))
            entries = [e for e, _ in pairs]
            for i, e in enumerate(entries):
                e.batched = (lambda plan=plan, i=i: plan.values(i))
            plan.route([list(e.out_idx) for e in entries])
            self._plans.append((ticks, entries[0].step, plan, entries))
        self._stepped = [e for e in self._continuous if e.batched is None]

    @property
    def batches(self) -> list[dict]:
        """The FMUs stepped together by the C batch stepper: per group, the component
        names, their communication step (s) and the threads that share them."""
        return [{"components": [e.name for e in entries], "step": h,
                 "threads": len(plan.slices)} for _, h, plan, entries in self._plans]

    def _init_order(self) -> list[_Entry]:
        """Continuous components, each after the continuous sources of its
        direct-feedthrough inputs where no loop prevents it (scenario order otherwise)."""
        cont = self._continuous
        owner = {}
        for e in cont:
            for i in e.out_idx:
                owner[i] = e
        deps = {e.name: {owner[i].name for i in e.in_idx if i in owner and owner[i] is not e}
                for e in cont}
        done: list[_Entry] = []
        left = list(cont)
        while left:
            ready = [e for e in left if deps[e.name] <= {d.name for d in done}]
            pick = ready[0] if ready else left[0]  # a loop: iterated afterwards
            done.append(pick)
            left.remove(pick)
        return done

    def _publish(self, e: _Entry, t: float, read: Callable | None = None) -> None:
        vals = (read or e.read)()
        if e.all_real:
            # One finite sum says every value is finite (an infinite or NaN value makes
            # the sum infinite or NaN); when it is not (or finite values overflow the
            # sum, or cannot be added), the values are checked one by one as always.
            try:
                fine = math.isfinite(sum(vals))
            except (TypeError, ValueError, ArithmeticError):
                fine = False
            if not fine and not all(map(math.isfinite, vals)):
                for var, v in zip(e.comp.outputs, vals):
                    if not math.isfinite(v):
                        raise ComponentError(e.name, t, f"output {var!r} is {v!r} (not finite)")
        else:
            vals = e.convert(vals, t)
        values = self.values
        out = e.out_slice
        if out is not None and len(vals) == e.n_out:
            values[out] = vals  # contiguous bus positions: one slice assignment
        else:
            for idx, v in zip(e.out_idx, vals):
                values[idx] = v

    def _feed(self, e: _Entry, values: list[Any], force: bool = False) -> bool:
        """Set ``e``'s connected inputs from ``values``; True when they changed (or when
        ``force``), i.e. when outputs with direct feedthrough must be read again."""
        if not e.in_names:
            return False
        new = list(e.take_in(values))
        if e.holds_inputs and not force and new == e.last_in:
            return False
        e.write(new)
        e.last_in = new
        return True

    def step(self) -> None:
        """Advance one base step (see the module docstring for the order of exchange)."""
        if not self.initialized:
            self.initialize()
        self._check_open()
        if self.n >= self.n_ticks:
            raise RuntimeError(f"the run is over: t = {self.time} s is the stop time")
        try:
            self._tick(final=False)
        except StopRequested as exc:
            self._stopped(exc)
        except (ComponentError, KeyboardInterrupt) as exc:
            self._failed(exc)
            raise

    def _tick(self, final: bool) -> None:
        """One base step in the order of the module docstring, phase by phase; ``final``:
        the stop time's row only (nothing integrates past it)."""
        n = self.n
        t = self.time_of(n)
        self._current = None  # the component being called, which a failure is blamed on
        try:
            self._scenario_events.apply(n, t, self.events)
            self._sample(n, t)
            self._feed_continuous(n, t)
            for plan in self._loops:
                self._iterate(plan, n, t)
            self._record(n, t)
            if final:
                return
            self._integrate(n, t)
            self._advance(n)
        except StopRequested as exc:
            exc.entry = self._current
            raise
        except ComponentError:
            raise
        except (Exception, SystemExit) as exc:  # a component's sys.exit() ends its run only
            e = self._current
            raise ComponentError(e.name if e is not None else "master", t, _what(exc)) from exc

    def _call(self, e: _Entry, n: int) -> None:
        """``e`` is about to be called at tick ``n`` (a failure is blamed on it)."""
        self._current = e
        if self.beacon is not None:
            self.beacon.mark(n, e.index)

    def _sample(self, n: int, t: float) -> None:
        """Phase 1: the sampled components due at ``t``, in scenario order; those in
        processes of their own step in parallel until someone reads their outputs."""
        gs = self._gauss_seidel
        values = self.values
        snapshot = values if gs or not self._sampled_read else list(values)
        started: list[_Entry] = []  # steps running in the components' own processes
        waiting: set[int] = set()  # the outputs they will publish
        for e in self._sampled:
            if n % e.ticks:
                continue
            if started and gs and not waiting.isdisjoint(e.in_idx):
                for s in started:  # e reads what they are computing
                    self._finish(s, t)
                started, waiting = [], set()
            self._call(e, n)
            if e.in_loop:
                e.saved = e.comp.get_state()
            if e.in_idx:  # a source (a reference, a schedule) has nothing to read
                self._feed(e, snapshot)
            if e.parallel:
                if len(started) >= self._max_parallel:
                    s = started.pop(0)  # as many in flight as workers allow
                    self._finish(s, t)
                    waiting.difference_update(s.out_idx)
                    self._current = e
                e.comp.start_step(t, e.step)
                started.append(e)
                waiting.update(e.out_idx)
            else:
                e.comp.do_step(t, e.step)
                self._publish(e, t)
        for s in started:
            self._finish(s, t)

    def _finish(self, e: _Entry, t: float) -> None:
        """Collect the step ``e`` runs in its own process and publish its outputs."""
        self._current = e
        e.comp.finish_step()
        self._publish(e, t)

    def _feed_continuous(self, n: int, t: float) -> None:
        """Phase 2: the continuous components due at ``t`` get their inputs; outputs with
        direct feedthrough of a changed input are read again."""
        values = self.values
        source = values if self._gauss_seidel or not self._continuous_read else list(values)
        for e in self._continuous:
            if n % e.ticks == 0:
                self._call(e, n)
                if self._feed(e, source) and e.reread:
                    self._publish(e, t)
        self._current = None

    def _record(self, n: int, t: float) -> None:
        """Phase 4: the row of ``t`` to every observer."""
        values = self.values
        for o in self.observers:
            o.record(n, t, values)
        self.last_recorded = t

    def _integrate(self, n: int, t: float) -> None:
        """Phase 5: the continuous components due at ``t`` integrate to ``t + H``: one by
        one, in the C batch stepper's groups, or as the step-controlled set."""
        controlled = self._controlled
        for e in self._stepped:
            if n % e.ticks == 0:
                self._call(e, n)
                if e not in controlled:
                    e.comp.do_step(t, e.step)
                self._pending.setdefault(n + e.ticks, []).append(e)
        for batch in self._plans:
            ticks, h, plan, entries = batch
            if n % ticks == 0:
                self._call(entries[0], n)
                odd = plan.step(t, h)
                t_end = t + h
                for e in entries:
                    e.comp.time = t_end
                if odd:
                    for i, e in enumerate(entries):
                        job = plan.job(i)
                        if job.stage != 2:
                            self._current = e
                            e.comp.native_outcome(job, t, h)
                self._pending_batches.setdefault(n + ticks, []).append((batch, odd))
        if controlled and n % controlled[0].ticks == 0:
            self._current = controlled[0]
            self._controlled_step(controlled, t, controlled[0].step, 0, first=True)
        self._current = None

    def _advance(self, n: int) -> None:
        """Phase 6: the clock moves to tick ``n + 1``; outputs computed for that time are
        published."""
        self.n = n + 1
        t_next = self.time_of(self.n)
        for e in self._pending.pop(self.n, ()):
            self._current = e
            self._publish(e, t_next)
        for (_, _, plan, entries), odd in self._pending_batches.pop(self.n, ()):
            if odd:  # a non-finite output among them: the usual check names it
                for e in entries:
                    self._current = e
                    self._publish(e, t_next, e.batched)
            plan.publish(self.values)
        if self.beacon is not None:
            self.beacon.clear()

    def _controlled_step(self, entries: list[_Entry], t0: float, h: float, depth: int,
                         first: bool = False) -> None:
        """One communication step of the coupled set, halved while its error estimate
        is too large (see the module docstring)."""
        ctl = self.scenario.step_control
        values, coupled = self.values, self._coupled
        states = [e.comp.get_state() for e in entries]
        try:
            y0 = [values[i] for i in coupled]
            if not first:
                for e in entries:
                    self._feed(e, values, force=True)
            for e in entries:
                e.comp.do_step(t0, h)
            for e in entries:
                self._publish(e, t0 + h)
            worst = 0.0
            for i, a in zip(coupled, y0):
                pred = a + h * self._slope.get(i, 0.0)
                b = values[i]
                worst = max(worst, abs(b - pred) / (ctl.atol + ctl.rtol * abs(b)))
            if worst > 1.0 and depth < ctl.max_depth:
                self.rejected_steps += 1
                for e, s in zip(entries, states):
                    e.comp.set_state(s, t0)
                for i, a in zip(coupled, y0):
                    values[i] = a
                for e in entries:  # their outputs as they stood at t0
                    self._publish(e, t0)
                half = h / 2
                self._controlled_step(entries, t0, half, depth + 1)
                self._controlled_step(entries, t0 + half, h - half, depth + 1)
                return
            for i, a in zip(coupled, y0):
                self._slope[i] = (values[i] - a) / h
        finally:
            for e, s in zip(entries, states):
                if s is not None:
                    try:
                        e.comp.free_state(s)
                    except Exception:  # a state that cannot be freed costs memory only
                        pass

    def _iterate(self, plan: _LoopPlan, n: int, t: float, initial: bool = False) -> None:
        """Fixed-point iteration of one algebraic loop at tick ``n`` (module docstring)."""
        members = [e for e in plan.members if n % e.ticks == 0 and not (initial and e.sampled)]
        if not members:
            return
        values = self.values
        settings = self.scenario.loops
        w, tol = settings.relaxation, settings.tolerance
        idx, real = plan.idx, plan.real
        for _ in range(settings.max_iterations):
            old = [values[i] for i in idx]
            source = values if self._gauss_seidel else list(values)
            for e in members:
                if e.sampled:
                    e.comp.set_state(e.saved)
                    self._feed(e, source, force=True)
                    e.comp.do_step(t, e.step)
                else:
                    self._feed(e, source, force=True)
                self._publish(e, t)
            converged = True
            for i, o, r in zip(idx, old, real):
                v = values[i]
                if r:
                    if w != 1.0:
                        v = values[i] = o + w * (v - o)
                    if abs(v - o) > tol * (1.0 + abs(v)):
                        converged = False
                elif v != o:
                    converged = False
            if converged:
                return
        self.events.append({"time": t, "component": "master", "kind": "loop_not_converged",
                            "message": f"the algebraic loop {plan.description} did not "
                            f"converge in {settings.max_iterations} iterations at t = "
                            f"{t:.6g} s; the last iterate is used"})

    def _stopped(self, exc: StopRequested) -> None:
        """A component asked to end the run: record the last row and finish normally."""
        self.stop_request = exc
        self.events.append({"time": exc.time, "component": exc.component,
                            "kind": "stop_requested", "message": exc.message})
        e = getattr(exc, "entry", None)
        if e is not None:
            try:
                self._publish(e, exc.time)
            except ComponentError:
                pass  # its outputs at the stop are not readable: keep the last ones
        for o in self.observers:
            o.record(self.n, exc.time, self.values)
        self.last_recorded = exc.time
        self._recorded_final = True
        self.finished = True

    def run_until(self, t_end: float, progress: Callable[[float], None] | None = None) -> None:
        """Step until the clock reaches ``t_end`` (s), rounded to the nearest tick."""
        n_end = min(self.n_ticks, round((t_end - self.scenario.start_time)
                                        / self.scenario.base_step))
        if not self.initialized:
            self.initialize()
        self._check_open()
        start = _time.perf_counter()
        try:
            while self.n < n_end and not self.finished:
                if self.stop_requested:
                    raise KeyboardInterrupt(self.stop_requested)
                self._tick(final=False)
                if progress is not None and self.n % 50 == 0:
                    progress(self.time)
        except StopRequested as exc:
            self._stopped(exc)
        except (ComponentError, KeyboardInterrupt) as exc:
            self._failed(exc)
            raise
        finally:
            self.wall_time += _time.perf_counter() - start

    def run(self, progress: Callable[[float], None] | None = None) -> bool:
        """Run to the stop time; return True on success (a stop request included).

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
            except StopRequested as exc:
                self._stopped(exc)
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
        for _, _, plan, _ in getattr(self, "_plans", ()):
            plan.close()
        for o in self.observers:
            try:
                o.close()
            except Exception:  # closing one observer must not keep the others open
                pass
        t = self.last_recorded if self.last_recorded is not None else self.time
        for name, error in self.system.terminate():
            if self.error is None:  # after a failure, terminating may fail as well
                self.events.append({"time": t, "component": name,
                                    "kind": "terminate_failed", "message": error})

    # -- reading -------------------------------------------------------------------
    def get(self, signal: str) -> Any:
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


class _LoopPlan:
    __slots__ = ("description", "members", "idx", "real")

    def __init__(self, description, members, idx, real):
        self.description = description
        self.members = members
        self.idx = idx
        self.real = real


class _Entry:
    """One component as the master drives it: its timing, bus positions and bound
    exchange functions."""

    __slots__ = ("name", "comp", "cap", "ticks", "step", "sampled", "out_idx", "in_names",
                 "in_idx",
                 "read", "write", "kinds", "all_real", "holds_inputs", "last_in", "reread",
                 "in_loop", "saved", "feedthrough", "index", "batched", "parallel",
                 "out_slice", "n_out", "take_in")

    def __init__(self, name, comp, cap, ticks, step, out_idx, in_names, in_idx, kinds,
                 feedthrough):
        self.name = name
        self.comp = comp
        self.cap = cap
        self.ticks = ticks
        self.step = step
        self.sampled = cap.sampled
        self.out_idx = out_idx
        self.n_out = len(out_idx)
        #: The outputs' bus positions as a slice when they are contiguous (a component's
        #: outputs are, as the bus lists them component by component), else None.
        self.out_slice = slice(out_idx[0], out_idx[0] + len(out_idx)) \
            if out_idx and out_idx == list(range(out_idx[0], out_idx[0] + len(out_idx))) \
            else None
        self.in_names = in_names
        self.in_idx = in_idx
        #: values -> the connected inputs' values, as a tuple (picked in C)
        self.take_in = picker(in_idx)
        self.kinds = kinds
        self.all_real = all(k == "real" for k in kinds)
        self.feedthrough = feedthrough
        # FMUs keep their inputs between calls, so unchanged inputs need no call.
        self.holds_inputs = cap.holds_inputs
        self.last_in = None
        connected = set(in_names)
        # Outputs that depend directly on a connected input are read again when it changes
        # (where the component allows reading after setting within one instant).
        self.reread = any(connected & set(deps) for deps in feedthrough.values()) and \
            cap.reread_after_set
        self.in_loop = False
        self.saved = None
        #: the component steps in a process of its own: started, then collected
        self.parallel = cap.parallel
        #: None, or how to read the outputs the C batch stepper fetched after its step
        #: (the outputs after a later set of inputs are read from the FMU as usual)
        self.batched = None
        self.read = self.write = None

    def bind(self) -> None:
        """Choose how outputs are read and inputs written, once per run.

        A component may offer ``get_output_values()`` (outputs in the order of
        ``outputs``) and ``input_setter(names)`` (a function taking values in the order
        of ``names``); the FMU adapter does, which spares a dict per exchange. Any other
        component goes through ``get_outputs()`` and ``set_inputs(dict)``.
        """
        comp = self.comp
        fast_read = self.cap.output_values
        if fast_read is not None:
            self.read = fast_read
        else:
            names = tuple(comp.outputs)
            get, pick = comp.get_outputs, picker(names)
            self.read = lambda: pick(get())
        setter = self.cap.input_setter
        if setter is not None and self.in_names:
            self.write = setter(tuple(self.in_names))
        else:
            names_in, set_inputs = tuple(self.in_names), comp.set_inputs
            self.write = lambda vals: set_inputs(dict(zip(names_in, vals)))

    def convert(self, vals, t: float) -> list[Any]:
        """Outputs checked against their kinds: reals finite, integers whole, booleans
        and strings as such."""
        out = list(vals)
        for j, (k, v) in enumerate(zip(self.kinds, out)):
            if k == "real":
                if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                        not math.isfinite(v):
                    raise ComponentError(self.name, t, f"output {self.comp.outputs[j]!r} is "
                                         f"{v!r} (expected a finite number)")
            elif k == "integer":
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                    if isinstance(v, float) and v.is_integer():
                        v = int(v)
                    else:
                        raise ComponentError(self.name, t, f"output {self.comp.outputs[j]!r} "
                                             f"is {v!r} (expected an integer)")
                out[j] = int(v)
            elif k == "boolean":
                out[j] = bool(v)
            elif k == "string":
                out[j] = str(v)
        return out
