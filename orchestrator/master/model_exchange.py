"""Model Exchange FMUs in the master: integrated together, between communication points.

A model-exchange FMU has no solver of its own: the importer integrates its continuous
states. The master groups the ME FMUs that are connected to each other (an
:class:`MEGroup`) and integrates each group with one CVODE instance over the whole
group's state vector, so that outputs feed connected inputs *continuously* inside the
group (at every right-hand-side evaluation), not only at communication points; inputs
from outside the group (co-simulation FMUs, Python components) are held over the
communication step (zero-order hold), like every other exchange of the master.

Solver: CVODE (variable-order, variable-step BDF with a dense Newton solver, and root
finding), called through FMPy's bundled SUNDIALS bindings (:mod:`fmpy.sundials`). It is
the solver FMPy's own model-exchange simulation uses, so results compare with
``fmpy.simulate_fmu(fmi_type="ModelExchange")`` at the same tolerances; it handles stiff
models, which explicit methods do not, and locates state events itself. (scipy's
``solve_ivp`` would call back into Python for every evaluation too, and its event
location is coarser.) Tolerances: the component's ``rtol`` (default 1e-6, or the FMU's
``DefaultExperiment`` tolerance) and ``atol`` (default: ``rtol`` times each state's
nominal value, as FMPy does); a group uses its members' tightest ``rtol``.

Events, as the FMI standard prescribes:

- *state events*: event indicators change sign (CVODE's root finding);
- *time events*: the next event time a member announces (the integration stops there);
- *step events*: ``completedIntegratorStep`` asks for event mode;
- *input events*: an input that is not a continuous real changed at a communication
  point.

Between communication points CVODE keeps its own step size: it may step past a
communication point and interpolate back (as FMPy's loop does between output points),
and it stops exactly only at time events, at the end of the run and where an input
jumped (it then restarts from the state at that time).

At an event every member of the group enters event mode, the discrete states are
updated (connected values propagated) until no member needs another iteration, and the
integration restarts from the new states. A member's terminate request ends the run
normally (:class:`~wmr_cosim.errors.StopRequested`).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any

import numpy as np
from wmr_cosim.errors import ComponentError, StopRequested
from wmr_cosim.hosting.fmi.backend import FmiError

__all__ = ["Cvode", "MEGroup", "DEFAULT_RTOL"]

DEFAULT_RTOL = 1e-6
#: Largest number of event iterations at one instant before the run is stopped.
MAX_EVENT_ITERATIONS = 1000


class Cvode:
    """CVODE over ``n`` states through FMPy's SUNDIALS bindings.

    Parameters
    ----------
    n : int
        Number of states (>= 1).
    rhs : callable
        ``rhs(t, x_ptr, dx_ptr)``: write the derivatives at ``(t, x)`` into ``dx_ptr``
        (ctypes pointers to ``n`` doubles).
    n_roots : int
        Number of root functions (event indicators).
    roots : callable
        ``roots(t, x_ptr, z_ptr)``: write the event indicators into ``z_ptr``.
    t0 : float
        Start time (s).
    x0 : ndarray, shape (n,)
    rtol : float
    atol : ndarray, shape (n,)
    """

    def __init__(self, n: int, rhs, n_roots: int, roots, t0: float, x0: np.ndarray,
                 rtol: float, atol: np.ndarray, max_steps: int = 100_000) -> None:
        from fmpy.sundials import (
            CV_BDF,
            NV_DATA_S,
            SUN_COMM_NULL,
            CVodeCreate,
            CVodeInit,
            CVodeRootInit,
            CVodeSetLinearSolver,
            CVodeSetMaxNumSteps,
            CVodeSetNoInactiveRootWarn,
            CVodeSVtolerances,
            CVRhsFn,
            CVRootFn,
            N_VNew_Serial,
            SUNContext,
            SUNContext_Create,
            SUNDenseMatrix,
            SUNLinSol_Dense,
        )
        from fmpy.sundials.cvode import sundials_cvode

        self.n = n
        self.ctx = SUNContext()
        _ok(SUNContext_Create(SUN_COMM_NULL, ctypes.byref(self.ctx)), "SUNContext_Create")
        self.x = N_VNew_Serial(n, self.ctx)
        self.abstol = N_VNew_Serial(n, self.ctx)
        self.px = NV_DATA_S(self.x)
        self.xv = np.ctypeslib.as_array(self.px, (n,))
        self.xv[:] = x0
        np.ctypeslib.as_array(NV_DATA_S(self.abstol), (n,))[:] = atol
        self._rhs, self._roots = rhs, roots
        self._nv_data = NV_DATA_S
        self.error: BaseException | None = None

        def f(t, y, ydot, user):
            try:
                rhs(t, NV_DATA_S(y), NV_DATA_S(ydot))
                return 0
            except BaseException as exc:  # CVODE cannot carry a Python exception
                self.error = exc
                return -1

        def g(t, y, gout, user):
            try:
                roots(t, NV_DATA_S(y), gout)
                return 0
            except BaseException as exc:
                self.error = exc
                return -1

        self._f, self._g = CVRhsFn(f), CVRootFn(g)
        self.mem = CVodeCreate(CV_BDF, self.ctx)
        _ok(CVodeInit(self.mem, self._f, t0, self.x), "CVodeInit")
        _ok(CVodeSVtolerances(self.mem, rtol, self.abstol), "CVodeSVtolerances")
        _ok(CVodeRootInit(self.mem, n_roots, self._g), "CVodeRootInit")
        self.A = SUNDenseMatrix(n, n, self.ctx)
        self.LS = SUNLinSol_Dense(self.x, self.A, self.ctx)
        _ok(CVodeSetLinearSolver(self.mem, self.LS, self.A), "CVodeSetLinearSolver")
        _ok(CVodeSetMaxNumSteps(self.mem, max_steps), "CVodeSetMaxNumSteps")
        _ok(CVodeSetNoInactiveRootWarn(self.mem), "CVodeSetNoInactiveRootWarn")
        self._stop = sundials_cvode.CVodeSetStopTime
        self._stop.argtypes = [ctypes.c_void_p, ctypes.c_double]
        self._stop.restype = ctypes.c_int
        self.n_roots = n_roots

    def solve(self, t_out: float, t_stop: float | None = None) -> tuple[float, bool]:
        """Integrate to ``t_out`` (s) and return the state there (in ``xv``), the time
        reached and whether a root (state event) stopped the integration first.

        CVODE may step past ``t_out`` and interpolate back (its dense output, error
        controlled like its steps), but never past ``t_stop`` (a time event, an input
        that may jump, the end of the run); None leaves the stop time as it was.
        """
        from fmpy.sundials import CV_NORMAL, CV_ROOT_RETURN, CVode

        if t_stop is not None:
            _ok(self._stop(self.mem, t_stop), "CVodeSetStopTime")
        tret = ctypes.c_double(0.0)
        flag = CVode(self.mem, t_out, self.x, ctypes.byref(tret), CV_NORMAL)
        if flag < 0:
            if self.error is not None:
                err, self.error = self.error, None
                raise err
            raise RuntimeError(f"CVODE failed with flag {flag} before t = {t_stop:.9g} s "
                               "(too stiff for the tolerances, or a discontinuity the model "
                               "does not announce as an event)")
        return float(tret.value), flag == CV_ROOT_RETURN

    def reset(self, t: float) -> None:
        """Restart the integration at ``t`` from the current ``xv`` (after an event)."""
        from fmpy.sundials import CVodeReInit

        _ok(CVodeReInit(self.mem, t, self.x), "CVodeReInit")

    def free(self) -> None:
        """Release CVODE's memory (once)."""
        if self.mem is not None:
            from fmpy.sundials import CVodeFree

            CVodeFree(ctypes.byref(ctypes.c_void_p(self.mem)))
            self.mem = None


def _ok(flag: int, what: str) -> None:
    if flag != 0:
        raise RuntimeError(f"{what} failed with flag {flag}")


class MEGroup:
    """Model-exchange FMUs integrated together (see the module docstring).

    Parameters
    ----------
    members : sequence of FMUComponent
        Model-exchange FMU components, in exchange order, all with the same step.
    links : sequence of (int, str, int, str)
        ``(source member, output, target member, input)`` connections inside the group.
    """

    def __init__(self, members: Sequence[Any], links: Sequence[tuple[int, str, int, str]]
                 ) -> None:
        self.members = list(members)
        self.links = list(links)
        self.names = [m.name for m in self.members]
        self.solver: Cvode | None = None
        self.started = False
        self.time = None
        self.done_until: float | None = None
        self.next_event: float | None = None
        self.horizon: float | None = None
        self.dirty = False
        self.events = 0
        self._exited: set[int] = set()

    def describe(self) -> str:
        return ", ".join(self.names)

    # -- set-up ------------------------------------------------------------------------
    def exited(self, member) -> None:
        """A member left initialisation mode; once all have, the group starts."""
        self._exited.add(id(member))
        if len(self._exited) == len(self.members):
            self.start(member.time)

    def start(self, t0: float) -> None:
        """Initial event iteration, continuous-time mode, and the solver."""
        self._layout()
        self.time = t0
        self._event_iteration(t0, first=True)
        x0 = np.zeros(self.nx)
        nominal = np.ones(self.nx)
        for m, (a, b) in zip(self.members, self.x_slices):
            if b > a:
                buf = (ctypes.c_double * (b - a))()
                m.backend.get_continuous_states(buf, b - a)
                x0[a:b] = buf[:]
                m.backend.get_nominals(buf, b - a)
                nominal[a:b] = [abs(v) if v else 1.0 for v in buf[:]]
        rtol = min((m.rtol for m in self.members if m.rtol), default=DEFAULT_RTOL)
        atol = np.empty(self.nx)
        for m, (a, b) in zip(self.members, self.x_slices):
            atol[a:b] = m.atol if m.atol else nominal[a:b] * rtol
        if self.nx_real == 0:  # a model without states: a dummy one keeps CVODE happy
            atol[:] = 1.0
        self.solver = Cvode(self.nx, self._rhs, max(self.nz, 0), self._roots, t0, x0, rtol,
                            atol)
        stops = [m.stop_time for m in self.members if m.stop_time is not None]
        #: the end of the run (s): CVODE never integrates past it
        self.horizon = min(stops) if stops else None
        self.started = True
        self.done_until = t0

    def _layout(self) -> None:
        self.x_slices, self.z_slices = [], []
        nx = nz = 0
        for m in self.members:
            n_states, n_ind = m.backend.number_of_states()
            self.x_slices.append((nx, nx + n_states))
            self.z_slices.append((nz, nz + n_ind))
            nx += n_states
            nz += n_ind
        self.nx_real = nx
        self.nx = max(nx, 1)
        self.nz = nz
        self._link_writers = []
        for j, m in enumerate(self.members):
            names = [inp for (_, _, tj, inp) in self.links if tj == j]
            if names:
                self._link_writers.append((j, m._make_setter(names), [
                    (si, self.members[si].outputs.index(out))
                    for (si, out, tj, _) in self.links if tj == j]))

    # -- the right-hand side -------------------------------------------------------------
    def _set_point(self, t: float, x_ptr) -> None:
        addr = ctypes.cast(x_ptr, ctypes.c_void_p).value
        for m, (a, b) in zip(self.members, self.x_slices):
            m.backend.set_time(t)
            if b > a:
                m.backend.set_continuous_states(
                    ctypes.cast(addr + 8 * a, ctypes.POINTER(ctypes.c_double)), b - a)
        self._propagate()

    def _propagate(self) -> None:
        """Outputs to connected inputs inside the group (twice when links chain, so a
        value that passes through two members arrives)."""
        if not self._link_writers:
            return
        for _ in range(2 if len(self._link_writers) > 1 else 1):
            outs = {}
            for _j, write, sources in self._link_writers:
                vals = []
                for si, pos in sources:
                    if si not in outs:
                        outs[si] = self.members[si].get_output_values()
                    vals.append(outs[si][pos])
                write(vals)

    def _rhs(self, t: float, x_ptr, dx_ptr) -> None:
        self._set_point(t, x_ptr)
        addr = ctypes.cast(dx_ptr, ctypes.c_void_p).value
        for m, (a, b) in zip(self.members, self.x_slices):
            if b > a:
                m.backend.get_derivatives(
                    ctypes.cast(addr + 8 * a, ctypes.POINTER(ctypes.c_double)), b - a)
        if self.nx_real == 0:
            ctypes.cast(dx_ptr, ctypes.POINTER(ctypes.c_double))[0] = 0.0

    def _roots(self, t: float, x_ptr, z_ptr) -> None:
        self._set_point(t, x_ptr)
        addr = ctypes.cast(z_ptr, ctypes.c_void_p).value
        for m, (a, b) in zip(self.members, self.z_slices):
            if b > a:
                m.backend.get_event_indicators(
                    ctypes.cast(addr + 8 * a, ctypes.POINTER(ctypes.c_double)), b - a)

    # -- events --------------------------------------------------------------------------
    def _event_iteration(self, t: float, first: bool = False) -> None:
        """Every member in event mode, discrete states updated until none needs more,
        back to continuous-time mode; the next time event is noted."""
        if not first:
            for m in self.members:
                m.backend.enter_event_mode()
        for m in self.members:
            for name, value in m.take_deferred():
                m.write_now(name, value)
        next_times = []
        for _ in range(MAX_EVENT_ITERATIONS):
            again = False
            next_times = []
            for m in self.members:
                need, terminate, _, _, defined, nxt = m.backend.update_discrete_states()
                if terminate:
                    raise StopRequested(m.name, t, "the FMU asked to end the simulation in "
                                        f"event mode at t = {t:.9g} s")
                again = again or need
                if defined:
                    next_times.append(nxt)
            self._propagate()
            if not again:
                break
        else:
            raise ComponentError(self.names[0], t, f"the event iteration at t = {t:.9g} s "
                                 f"did not settle in {MAX_EVENT_ITERATIONS} iterations")
        for m in self.members:
            m.backend.enter_continuous_time_mode()
        self.next_event = min(next_times) if next_times else None
        self.events += 0 if first else 1

    def _reload(self, t: float) -> None:
        """States into the solver from the members (after an event) and restart it."""
        xv = self.solver.xv
        for m, (a, b) in zip(self.members, self.x_slices):
            if b > a:
                buf = (ctypes.c_double * (b - a))()
                m.backend.get_continuous_states(buf, b - a)
                xv[a:b] = buf[:]
        self.solver.reset(t)

    # -- one communication step ----------------------------------------------------------
    def advance(self, t: float, h: float) -> None:
        """Integrate the group from ``t`` to ``t + h`` (s); once per communication step
        however many members ask."""
        t_end = t + h
        if self.done_until is not None and abs(self.done_until - t_end) <= 1e-12 * max(
                1.0, abs(t_end)):
            return
        try:
            self._advance(t, t_end)
        except FmiError as exc:
            raise ComponentError(self.names[0], t, f"model exchange integration failed "
                                 f"({exc})") from None
        self.done_until = t_end

    def _advance(self, t: float, t_end: float) -> None:
        solver = self.solver
        if any(m.has_deferred() for m in self.members):
            self._event_iteration(t)  # an input event
            self._reload(t)
            self.dirty = False
        elif self.dirty:
            self.solver.reset(t)  # a continuous input jumped: restart from here
            self.dirty = False
        time = t
        tiny = 1e-12 * max(1.0, abs(t_end))
        while time < t_end - tiny:
            # Inputs held over the step and no event before the next one: CVODE keeps
            # its step size across communication points (stopping at each would cut
            # every step to the communication grid); a jump of an input restarts it
            # from the state at that time (dirty, above).
            out = t_end
            stop = self.next_event if self.next_event is not None else self.horizon
            if self.next_event is not None and self.next_event < t_end - tiny:
                out = stop = max(self.next_event, time)
            time, state_event = solver.solve(out, stop)
            self._set_point(time, solver.px)
            step_event = False
            for m in self.members:
                if m.needs_completed_step:
                    enter, terminate = m.backend.completed_integrator_step()
                    if terminate:
                        raise StopRequested(m.name, time, "the FMU asked to end the "
                                            f"simulation at t = {time:.9g} s")
                    step_event = step_event or enter
            time_event = self.next_event is not None and abs(time - self.next_event) <= \
                1e-9 * max(1.0, abs(time))
            if state_event or time_event or step_event:
                self._event_iteration(time)
                self._reload(time)
        self.time = t_end

    def free(self) -> None:
        """Release the solver."""
        if self.solver is not None:
            self.solver.free()
            self.solver = None
