"""Model exchange of the plant FMUs ``WMR`` (FMI 2.0) and ``WMR3`` (FMI 3.0): one FMU file
and one library per FMI version with both interfaces, the same model.c.

Checked: both FMUs validate clean and declare both interfaces with one model identifier;
the state vector and its derivatives are those of the variable table (7 states whatever
``L_a``); FMPy's CVODE on the model-exchange interface agrees with the co-simulation
interface; the derivatives equal the independent right-hand side of
``tests/test_fmu_wmr.py``; the declared dependencies are exactly the actual ones (over
both values of ``L_a``); FMU states save and restore the model-exchange mode; and the
state machine refuses model-exchange calls in the wrong mode (or on a co-simulation
instance) with a logged reason, each case in its own child process.
"""

from __future__ import annotations

import ctypes
import json
import re
import textwrap
import zipfile

import numpy as np
import pytest
from child_cases import run_cases
from fmpy_driver import FMUDriver
from wmr_equations import rhs
from wmr_fmus.plant_table import table

T = table()
N = len(T.derivatives)  # 7
STATES = [v.name for v in T.continuous_states]
DERIVATIVES = [v.name for v in T.derivatives]
INPUTS = [v.name for v in T.inputs]
OUTPUTS = [v.name for v in T.outputs]
FIXTURES = {2: "wmr_fmu", 3: "wmr3_fmu"}
IDENT = {2: "WMR", 3: "WMR3"}
FRICTION = dict(F_v_lin=5.0, F_c_lin=4.0, F_v_ang=2.0, F_c_ang=1.5)
L_A = 0.005  # H: a current time constant L_a / R_a of 5 ms


@pytest.fixture
def me_driver(fmu_driver, request):
    """Factory ``me_driver(fmi, params=None, name="me", continuous=True) -> FMUDriver``: a
    model-exchange instance of the FMI ``fmi`` plant, initialised and left in
    continuous-time mode (``continuous=False``: in event mode)."""
    def make(fmi: int, params: dict | None = None, name: str = "me", **kw):
        return fmu_driver(request.getfixturevalue(FIXTURES[fmi]), params, name,
                          interface="ModelExchange", **kw)

    return make


def euler(d, t: float, h: float, n: int) -> list[tuple]:
    """n explicit Euler steps of the model-exchange instance ``d`` through the
    model-exchange calls; the outputs and derivatives after each."""
    rows = []
    for _ in range(n):
        x = d.states() + h * d.derivatives()
        t += h
        d.fmu.setTime(t)
        d.set_states(x)
        d.fmu.completedIntegratorStep()
        rows.append(tuple(d.get(OUTPUTS + DERIVATIVES).values()))
    return rows


# ------------------------------------------------------------------ the files


@pytest.mark.parametrize("fmi", [2, 3])
def test_one_fmu_with_both_interfaces_validates_clean(fmi, request):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    fmu = request.getfixturevalue(FIXTURES[fmi])
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.coSimulation is not None and md.modelExchange is not None
    assert md.coSimulation.modelIdentifier == md.modelExchange.modelIdentifier == IDENT[fmi]
    assert md.numberOfContinuousStates == N == 7 and md.numberOfEventIndicators == 0
    assert md.modelExchange.canGetAndSetFMUstate and md.modelExchange.canSerializeFMUstate
    # One shared library serves both interfaces.
    with zipfile.ZipFile(fmu) as zf:
        binaries = [n for n in zf.namelist() if n.startswith("binaries/")]
    assert len(binaries) == 1 and binaries[0].endswith(f"/{IDENT[fmi]}.so"), binaries
    # The state vector and its derivatives, in this order, are the table's.
    assert [(u.variable.name, u.variable.derivative.name) for u in md.derivatives] == \
        list(zip(DERIVATIVES, STATES, strict=True))


@pytest.mark.parametrize("fmi", [2, 3])
def test_state_vector_layout(fmi, me_driver):
    """getContinuousStates returns the states in the table's order (each equal to its
    variable), the nominals are 1, and 7 states exist whatever L_a."""
    init = dict(x0=1.0, y0=2.0, theta0=3.0, v0=4.0, omega0=5.0)
    for la in (0.0, L_A):
        d = me_driver(fmi, {**init, "L_a": la})
        x = d.states()
        assert list(x) == [1.0, 2.0, 3.0, 4.0, 5.0, 0.0, 0.0]
        assert list(x) == list(d.get(STATES).values())
        assert list(d.nominals()) == [1.0] * N
        if fmi == 3:
            assert d.fmu.getNumberOfContinuousStates() == N
            assert d.fmu.getNumberOfEventIndicators() == 0
        # No events: an empty event-indicator request is all there is.
        d.fmu.getEventIndicators((ctypes.c_double * 1)(), 0)


# ------------------------------------------------------------------ ME against CS

# FMPy's CVODE (BDF) with rtol = 1e-9 and atol = rtol * nominal = 1e-9 keeps each step's
# local error below ~1e-9 of the state; the global error over the ~hundreds of steps of
# 10 s stays within a few hundred times that. The co-simulation reference is RK4 at
# h_max = 1e-4 s, whose error is far smaller (the fastest time constant is L_a/R_a = 5 ms,
# 50 steps). So the two agree to 1e-6 of each signal's range (measured: <= 6e-8 for
# x, y, theta, v, omega, i_r, i_l; <= 1.5e-7 at rtol = 1e-8).
RTOL = 1e-9
BOUND = 1e-6


@pytest.mark.parametrize("la", [0.0, L_A], ids=["L_a=0", "L_a>0"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_model_exchange_agrees_with_co_simulation(fmi, la, request):
    from fmpy import simulate_fmu

    fmu = str(request.getfixturevalue(FIXTURES[fmi]))
    start = dict(u_r=6.0, u_l=4.0, L_a=la, **FRICTION)
    names = ["x", "y", "theta", "v", "omega", "i_r", "i_l"]
    me = simulate_fmu(fmu, fmi_type="ModelExchange", stop_time=10.0, output_interval=0.02,
                      relative_tolerance=RTOL, start_values=start,
                      output=names + ["i_r_state", "i_l_state"])
    cs = simulate_fmu(fmu, fmi_type="CoSimulation", stop_time=10.0, output_interval=0.02,
                      start_values={**start, "h_max": 1e-4}, output=names)
    np.testing.assert_allclose(me["time"], cs["time"], rtol=0, atol=1e-9)
    assert me["time"][-1] == pytest.approx(10.0)
    errors = {n: float(np.max(np.abs(me[n] - cs[n])) / np.max(np.abs(cs[n]))) for n in names}
    assert max(errors.values()) <= BOUND, errors
    assert np.max(np.abs(cs["v"])) > 1.0 and np.max(np.abs(cs["theta"])) > 1.0  # it moved
    if la == 0.0:
        # The current states take no part: they stay 0, the output currents are algebraic.
        assert np.all(me["i_r_state"] == 0.0) and np.all(me["i_l_state"] == 0.0)
        assert np.max(np.abs(me["i_r"])) > 0.5
    else:
        np.testing.assert_array_equal(me["i_r_state"], me["i_r"])


# ------------------------------------------------------------------ derivatives


@pytest.mark.parametrize("la", [0.0, L_A], ids=["L_a=0", "L_a>0"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_derivatives_equal_independent_rhs(fmi, la, me_driver):
    """At random states and inputs the FMU's derivatives are the independent right-hand
    side of tests/support/wmr_equations.py to round-off, and the der(...) variables read the
    same values."""
    params = {**T.defaults("physical"), **FRICTION, "L_a": la, "eps_sgn": 0.05}
    d = me_driver(fmi, params)
    rng = np.random.default_rng(7)
    for _ in range(5):
        s = rng.uniform(-2, 2, size=N)
        u = dict(zip(INPUTS, rng.uniform([-12, -12, -20, -5], [12, 12, 20, 5]), strict=True))
        d.set(u)
        d.fmu.setTime(float(rng.uniform(0, 10)))
        d.set_states(s)
        got = d.derivatives()
        want = np.array(rhs(params, u["u_r"], u["u_l"], u["tau_d_v"], u["tau_d_w"])(0.0, s))
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)
        assert list(d.get(DERIVATIVES).values()) == list(got)
        assert list(d.states()) == list(s)
        if la == 0.0:
            assert got[5] == got[6] == 0.0


def _sensitivity(d: FMUDriver, base_s, base_u) -> dict[str, set[str]]:
    """Which derivatives and outputs change when one state or input is perturbed."""
    names = DERIVATIVES + OUTPUTS

    def values(s, u):
        d.set(u)
        d.set_states(s)
        return np.array(list(d.get(names).values()))

    y0 = values(base_s, base_u)
    found: dict[str, set[str]] = {n: set() for n in names}
    for k, sname in enumerate(STATES):
        s = np.array(base_s, dtype=float)
        s[k] += 1e-3
        for n, changed in zip(names, values(s, base_u) != y0, strict=True):
            if changed:
                found[n].add(sname)
    for uname in INPUTS:
        u = {**base_u, uname: base_u[uname] + 1e-3}
        for n, changed in zip(names, values(base_s, u) != y0, strict=True):
            if changed:
                found[n].add(uname)
    return found


@pytest.mark.parametrize("fmi", [2, 3])
def test_declared_dependencies_are_the_actual_ones(fmi, me_driver, request):
    """The ModelStructure's dependencies (from the table) are exactly those found by
    perturbing each state and input, over both values of L_a (the structure is fixed while
    L_a is a parameter, so it declares the union)."""
    from fmpy import read_model_description

    md = read_model_description(str(request.getfixturevalue(FIXTURES[fmi])))
    declared = {u.variable.name: {v.name for v in u.dependencies}
                for u in list(md.outputs) + list(md.derivatives)}
    base_s = [0.4, -0.3, 0.7, 0.8, 0.5, 1.5, -0.5]
    base_u = dict(u_r=5.0, u_l=3.0, tau_d_v=1.0, tau_d_w=0.5)
    union: dict[str, set[str]] = {n: set() for n in declared}
    for la in (0.0, L_A):
        found = _sensitivity(me_driver(fmi, {**FRICTION, "L_a": la}), base_s, base_u)
        for n, deps in found.items():
            assert deps <= declared[n], (la, n, deps - declared[n])
            union[n] |= deps
    assert union == declared


# ------------------------------------------------------------------ FMU states


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmu_state_round_trip_in_model_exchange(fmi, me_driver):
    params = {**FRICTION, "L_a": L_A}
    d = me_driver(fmi, params)
    d.set({"u_r": 6.0, "u_l": 2.0})
    euler(d, 0.0, 1e-3, 50)
    state = d.get_state()  # in continuous-time mode, at t = 0.05
    first = euler(d, 0.05, 1e-3, 50)
    # Restore: the mode is restored too (setContinuousStates is allowed only there).
    d.set({"u_r": -3.0})
    d.set_state(state)
    assert d.get(["u_r"]) == {"u_r": 6.0}
    assert euler(d, 0.05, 1e-3, 50) == first  # bit-identical
    if fmi == 3:
        assert d.get(["time"])["time"] == pytest.approx(0.1)
    # Serialize, continue in another instance (also in continuous-time mode).
    blob = d.serialize(state)
    d.free_state(state)
    other = me_driver(fmi, params, name="other")
    restored = other.deserialize(blob)
    other.set_state(restored)
    assert other.serialize(restored) == blob
    other.free_state(restored)
    assert euler(other, 0.05, 1e-3, 50) == first


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmu_state_keeps_event_mode(fmi, me_driver):
    """A state taken in event mode restores event mode: continuous-time mode can then be
    entered again (which event mode alone allows)."""
    d = me_driver(fmi, {"v0": 1.0}, continuous=False)
    state = d.get_state()
    d.fmu.enterContinuousTimeMode()
    euler(d, 0.0, 1e-3, 10)
    d.set_state(state)
    d.fmu.enterContinuousTimeMode()
    assert list(d.states())[:5] == [0.0, 0.0, 0.0, 1.0, 0.0]
    d.free_state(state)


@pytest.mark.parametrize("fmi", [2, 3])
def test_reset_keeps_model_exchange(fmi, me_driver):
    """After reset the instance is instantiated again, still for model exchange."""
    d = me_driver(fmi, {"v0": 2.0})
    euler(d, 0.0, 1e-3, 5)
    d.fmu.reset()
    assert list(d.nominals()) == [1.0] * N  # allowed when instantiated
    if fmi == 2:
        d.fmu.setupExperiment(startTime=0.0)
        d.fmu.enterInitializationMode()
        d.fmu.exitInitializationMode()
        d.fmu.newDiscreteStates()
    else:
        d.fmu.enterInitializationMode(startTime=0.0)
        d.fmu.exitInitializationMode()
        d.fmu.updateDiscreteStates()
    d.fmu.enterContinuousTimeMode()
    assert list(d.states()) == [0.0] * N  # the defaults again: v0 = 0


@pytest.mark.parametrize("fmi", [2, 3])
def test_tunable_parameter_in_event_mode_acts_at_once(fmi, me_driver):
    d = me_driver(fmi, {"v0": 1.0, **FRICTION})
    before = d.derivatives()
    d.fmu.enterEventMode()
    d.set({"m_c": 72.0})
    d.fmu.enterContinuousTimeMode()
    after = d.derivatives()
    assert after[3] != before[3] and after[0] == before[0]


# ------------------------------------------------------------------ misuse, in children

# The child: one case on fresh instances of the FMU (FMI 2 or 3 by its description), with
# a logger that records every message; prints {"status": ..., "messages": [...]}: the FMI
# status of the failing call, -1 when an instantiate function returned NULL.
CHILD = textwrap.dedent(r'''
    import atexit, ctypes, json, math, shutil, sys, tempfile, zipfile
    from fmpy import read_model_description
    from fmpy.fmi1 import FMICallException

    fmu_path, case = sys.argv[1], sys.argv[2]
    messages = []
    md = read_model_description(fmu_path)
    fmi3 = md.fmiVersion.startswith("3")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    N = md.numberOfContinuousStates
    unzip = tempfile.mkdtemp(prefix="wmr-me-child-")
    atexit.register(shutil.rmtree, unzip, True)
    zipfile.ZipFile(fmu_path).extractall(unzip)
    kw = dict(guid=md.guid, unzipDirectory=unzip, instanceName="misuse",
              modelIdentifier=md.modelExchange.modelIdentifier)
    c_double_p = ctypes.POINTER(ctypes.c_double)

    if fmi3:
        from fmpy.fmi3 import FMU3Model as Model, FMU3Slave as Slave

        def logger(env, status, category, message):
            messages.append([int(status), (category or b"").decode(),
                             (message or b"").decode("utf-8", "replace")])

        def make(cls):
            f = cls(**kw)
            f.instantiate(logMessage=logger)
            return f
    else:
        from fmpy import calloc, free
        from fmpy.fmi2 import (FMU2Model as Model, FMU2Slave as Slave, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE,
                               fmi2CallbackFreeMemoryTYPE)

        def logger(env, name, status, category, message):
            text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
            messages.append([int(status), (category or b"").decode(), text])

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

        def make(cls):
            f = cls(**kw)
            f.instantiate(callbacks=cb)
            return f

    P = "fmi3" if fmi3 else "fmi2"

    def setf(f, name, value):
        (f.setFloat64 if fmi3 else f.setReal)([vr[name]], [value])

    def init(f):
        if fmi3:
            f.enterInitializationMode(startTime=0.0)
        else:
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
        f.exitInitializationMode()
        return f

    def update(f):
        return f.updateDiscreteStates() if fmi3 else f.newDiscreteStates()

    def cont(f):
        init(f)
        update(f)
        f.enterContinuousTimeMode()
        return f

    def arr(n, value=0.0):
        return (ctypes.c_double * n)(*([value] * n))

    def deriv(f, n=N):
        (f.getContinuousStateDerivatives if fmi3 else f.getDerivatives)(arr(n), n)

    def raw(f, fn, argtypes, *args):
        """A C function of the library by name, whatever FMPy's class wraps."""
        cfun = getattr(f.dll, fn)
        cfun.argtypes, cfun.restype = [ctypes.c_void_p, *argtypes], ctypes.c_int
        status = cfun(f.component, *args)
        if status > 1:
            raise FMICallException(function=fn, status=status)

    def get_state(f):
        return f.getFMUState() if fmi3 else f.getFMUstate()

    def serialize(f, s):
        return f.serializeFMUState(s) if fmi3 else f.serializeFMUstate(s)

    def deserialize(f, blob):
        return f.deserializeFMUState(blob) if fmi3 else f.deSerializeFMUstate(blob)

    def nan_state(f):
        x = arr(N)
        x[3] = math.nan
        cont(f).setContinuousStates(x, N)

    def cs_state_into_me(f):
        cs = init(make(Slave))
        blob = serialize(cs, get_state(cs))
        deserialize(f, blob)

    def dostep_on_me(f):
        cont(f)
        if fmi3:
            b = ctypes.c_bool()
            d = ctypes.c_double()
            raw(f, "fmi3DoStep", [ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                                  ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                  ctypes.c_void_p], 0.0, 0.02, False, ctypes.byref(b),
                ctypes.byref(b), ctypes.byref(b), ctypes.byref(d))
        else:
            raw(f, "fmi2DoStep", [ctypes.c_double, ctypes.c_double, ctypes.c_int], 0.0,
                0.02, 0)

    def me_call_on_cs(f):
        cs = init(make(Slave))
        fn = "fmi3GetContinuousStateDerivatives" if fmi3 else "fmi2GetDerivatives"
        raw(cs, fn, [c_double_p, ctypes.c_size_t], arr(N), N)

    CASES = {
        "derivatives_before_init": lambda f: deriv(f),
        "set_states_in_event_mode": lambda f: init(f).setContinuousStates(arr(N), N),
        "completed_step_in_event_mode": lambda f: init(f).completedIntegratorStep(),
        "enter_event_mode_in_event_mode": lambda f: init(f).enterEventMode(),
        "enter_cont_twice": lambda f: cont(f).enterContinuousTimeMode(),
        "update_in_cont": lambda f: update(cont(f)),
        "set_time_after_terminate": lambda f: (cont(f).terminate(), f.setTime(1.0)),
        "set_time_in_event_mode": lambda f: init(f).setTime(1.0),
        "terminate_before_init": lambda f: f.terminate(),
        "wrong_state_count": lambda f: cont(f).getContinuousStates(arr(5), 5),
        "event_indicators_wrong_count": lambda f: cont(f).getEventIndicators(arr(1), 1),
        "nan_state": nan_state,
        "nan_time": lambda f: cont(f).setTime(math.nan),
        "tunable_parameter_in_cont": lambda f: setf(cont(f), "m_c", 40.0),
        "set_local_state": lambda f: setf(cont(f), "i_r_state", 1.0),
        "set_derivative": lambda f: setf(init(f), "der(v)", 1.0),
        "cs_state_into_me": cs_state_into_me,
        "dostep_on_me": dostep_on_me,
        "me_call_on_cs": me_call_on_cs,
    }

    status = None
    f = None
    try:
        if case == "bad_fmu_type":
            f = Model(**kw)
            fun = getattr(f.dll, "fmi2Instantiate")
            fun.restype = ctypes.c_void_p
            ptr = fun(b"misuse", 7, md.guid.encode(), b"", ctypes.byref(cb), 0, 0)
            if not ptr:
                raise Exception("fmi2Instantiate returned NULL")
        else:
            f = make(Model)
            CASES[case](f)
    except FMICallException as exc:
        status = exc.status
    except Exception as exc:
        status = -1
        messages.append([-1, "python", str(exc)])
    print(json.dumps({"status": status, "messages": messages}))
    sys.stdout.flush()
''')

# case -> (regular expression for FMI 2, for FMI 3); None: the case is not misuse there.
EXPECTED = {
    "derivatives_before_init": (r"fmi2GetDerivatives: illegal call sequence.*instantiated",
                                r"fmi3GetContinuousStateDerivatives: illegal call sequence"
                                r".*Instantiated"),
    "set_states_in_event_mode": (r"fmi2SetContinuousStates: illegal call sequence.*eventMode",
                                 r"fmi3SetContinuousStates: illegal call sequence.*EventMode"),
    "completed_step_in_event_mode": (
        r"fmi2CompletedIntegratorStep: illegal call sequence.*eventMode",
        r"fmi3CompletedIntegratorStep: illegal call sequence.*EventMode"),
    "enter_event_mode_in_event_mode": (r"fmi2EnterEventMode: illegal call sequence.*eventMode",
                                       r"fmi3EnterEventMode: illegal call sequence.*EventMode"),
    "enter_cont_twice": (
        r"fmi2EnterContinuousTimeMode: illegal call sequence.*continuousTimeMode",
        r"fmi3EnterContinuousTimeMode: illegal call sequence.*ContinuousTimeMode"),
    "update_in_cont": (r"fmi2NewDiscreteStates: illegal call sequence.*continuousTimeMode",
                       r"fmi3UpdateDiscreteStates: illegal call sequence.*ContinuousTimeMode"),
    "set_time_after_terminate": (r"fmi2SetTime: illegal call sequence.*terminated",
                                 r"fmi3SetTime: illegal call sequence.*Terminated"),
    # FMI 2 allows fmi2SetTime in event mode; FMI 3 only in continuous-time mode.
    "set_time_in_event_mode": (None, r"fmi3SetTime: illegal call sequence.*EventMode"),
    "terminate_before_init": (r"fmi2Terminate: illegal call sequence.*instantiated",
                              r"fmi3Terminate: illegal call sequence.*Instantiated"),
    "wrong_state_count": (r"fmi2GetContinuousStates: WMR has 7 continuous states, got n = 5",
                          r"fmi3GetContinuousStates: WMR3 has 7 continuous states, got n = 5"),
    "event_indicators_wrong_count": (
        r"fmi2GetEventIndicators: WMR has 0 event indicators, got n = 1",
        r"fmi3GetEventIndicators: WMR3 has 0 event indicators, got n = 1"),
    "nan_state": (r"fmi2SetContinuousStates: state v = nan is not finite",
                  r"fmi3SetContinuousStates: state v = nan is not finite"),
    "nan_time": (r"fmi2SetTime: time = nan is not finite",
                 r"fmi3SetTime: time = nan is not finite"),
    "tunable_parameter_in_cont": (
        r"fmi2SetReal: parameter m_c cannot be set in continuous-time mode.*fmi2EnterEventMode",
        r"fmi3SetFloat64: parameter m_c cannot be set in continuous-time mode"
        r".*fmi3EnterEventMode"),
    "set_local_state": (r"fmi2SetReal: i_r_state is a continuous state.*fmi2SetContinuousStates",
                        r"fmi3SetFloat64: i_r_state is a continuous state"
                        r".*fmi3SetContinuousStates"),
    "set_derivative": (r"fmi2SetReal: der\(v\) is a state derivative",
                       r"fmi3SetFloat64: der\(v\) is a state derivative"),
    "cs_state_into_me": (
        r"fmi2DeSerializeFMUstate: the serialized state is a state of a co-simulation "
        r"instance; this instance is model exchange",
        r"fmi3DeserializeFMUState: the serialized state is a state of a co-simulation "
        r"instance; this instance is model exchange"),
    "dostep_on_me": (r"fmi2DoStep: not supported for this instance: a co-simulation "
                     r"function.*fmi2ModelExchange",
                     r"fmi3DoStep: not supported for this instance: it is a co-simulation "
                     r"function.*fmi3InstantiateModelExchange"),
    "me_call_on_cs": (r"fmi2GetDerivatives: not supported for this instance: a "
                      r"model-exchange function.*fmi2CoSimulation",
                      r"fmi3GetContinuousStateDerivatives: not supported for this instance: "
                      r"it is a model-exchange function.*fmi3InstantiateCoSimulation"),
    "bad_fmu_type": (r"fmi2Instantiate: fmuType = 7 must be fmi2ModelExchange \(0\) or "
                     r"fmi2CoSimulation \(1\)", None),
}
NULL_INSTANCE = {"bad_fmu_type"}
CASES = [(fmi, case) for case, regex in sorted(EXPECTED.items())
         for fmi in (2, 3) if regex[fmi - 2] is not None]


@pytest.fixture(scope="module")
def misuse(request):
    """Every case in its own child process, all of one FMI version started at once."""
    out = {}
    for fmi in (2, 3):
        cases = [c for f, c in CASES if f == fmi]
        out[fmi] = run_cases(CHILD, request.getfixturevalue(FIXTURES[fmi]), cases)
    return out


@pytest.mark.parametrize("fmi, case", CASES, ids=[f"fmi{f}-{c}" for f, c in CASES])
def test_misuse_in_model_exchange_is_refused_with_a_reason(misuse, fmi, case):
    code, stdout, stderr = misuse[fmi][case]
    assert code == 0, f"child crashed or failed (exit {code}):\n{stderr[-2000:]}"
    report = json.loads(stdout.strip().splitlines()[-1])
    expected_status = -1 if case in NULL_INSTANCE else 3
    assert report["status"] == expected_status, report
    errors = [m for m in report["messages"] if m[0] in (3, -1)]
    assert any(re.search(EXPECTED[case][fmi - 2], m[2]) for m in errors), report["messages"]
    assert all(m[1] == "logStatusError" for m in errors if m[0] == 3)

