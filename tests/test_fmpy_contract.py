"""The parts of FMPy the engine relies on beyond its documented API, pinned.

The FMI backends call the loaded library's functions directly (through the argument
types FMPy declares), share one FMPy loader among the instances of an extraction, route
log messages through FMPy's callback types, and integrate Model Exchange FMUs with
FMPy's SUNDIALS bindings. A new FMPy that changes any of these fails here first, with
the name of what changed, instead of deep inside a run.
"""

from __future__ import annotations

import copy
import ctypes
import importlib
import zipfile

import pytest

NAMES = {
    "fmpy": ["read_model_description", "calloc", "free", "simulate_fmu"],
    "fmpy.fmi2": ["FMU2Slave", "FMU2Model", "fmi2CallbackFunctions", "fmi2CallbackLoggerTYPE",
                  "fmi2CallbackAllocateMemoryTYPE", "fmi2CallbackFreeMemoryTYPE",
                  "fmi2EventInfo", "printLogMessage"],
    "fmpy.fmi3": ["FMU3Slave", "FMU3Model"],
    "fmpy.logging": ["addLoggerProxy"],
    "fmpy.validation": ["validate_fmu"],
    "fmpy.sundials": ["CV_BDF", "NV_DATA_S", "SUN_COMM_NULL", "CVodeCreate", "CVodeInit",
                      "CVodeRootInit", "CVodeSetLinearSolver", "CVodeSetMaxNumSteps",
                      "CVodeSetNoInactiveRootWarn", "CVodeSVtolerances", "CVRhsFn", "CVRootFn",
                      "N_VNew_Serial", "SUNContext", "SUNContext_Create", "SUNDenseMatrix",
                      "SUNLinSol_Dense", "CV_NORMAL", "CV_ROOT_RETURN", "CVode", "CVodeFree",
                      "CVodeReInit"],
    "fmpy.sundials.cvode": ["sundials_cvode"],
}


@pytest.mark.parametrize("module", sorted(NAMES))
def test_the_names_we_import_exist(module):
    mod = importlib.import_module(module)
    missing = [n for n in NAMES[module] if not hasattr(mod, n)]
    assert not missing, f"{module} no longer has {missing}"


def test_cvode_stop_time_is_exposed():
    from fmpy.sundials.cvode import sundials_cvode

    assert callable(sundials_cvode.CVodeSetStopTime)


def _loader_class(fmu, cls_name: str, prefix: str, folder) -> tuple[type, dict]:
    """FMPy's loader class ``cls_name`` and the keywords that load ``fmu`` extracted to
    ``folder`` as instance "a"."""
    import fmpy.fmi2
    import fmpy.fmi3
    from fmpy import read_model_description

    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    md = read_model_description(str(folder))
    itf = md.coSimulation if cls_name.endswith("Slave") else md.modelExchange
    cls = getattr(fmpy.fmi2 if prefix == "fmi2" else fmpy.fmi3, cls_name)
    return cls, dict(guid=md.guid, unzipDirectory=str(folder),
                     modelIdentifier=itf.modelIdentifier, instanceName="a")


@pytest.mark.parametrize("fixture, cls_name, prefix", [
    ("wmr_fmu", "FMU2Slave", "fmi2"), ("wmr_fmu", "FMU2Model", "fmi2"),
    ("wmr3_fmu", "FMU3Slave", "fmi3"), ("wmr3_fmu", "FMU3Model", "fmi3")])
def test_loader_declares_the_functions_we_call(fixture, cls_name, prefix, request, tmp_path):
    """A loader exposes ``dll`` (a ctypes library whose FMI functions carry FMPy's
    argument types), ``component`` and ``freeLibrary``; a shallow copy of it is a working
    second loader (how instances of one extraction share the library)."""
    cls, kw = _loader_class(request.getfixturevalue(fixture), cls_name, prefix, tmp_path)
    loader = cls(**kw)
    try:
        assert isinstance(loader.dll, ctypes.CDLL)
        assert loader.component is None
        if prefix == "fmi2":
            names = ["GetFMUstate", "SetFMUstate", "FreeFMUstate", "GetReal", "SetReal",
                     "GetDerivatives"]
        else:
            names = ["GetFMUState", "SetFMUState", "FreeFMUState", "GetFloat64",
                     "SetFloat64", "GetContinuousStateDerivatives"]
        names += ["Terminate", "FreeInstance"]
        names += ["DoStep"] if cls_name.endswith("Slave") else ["SetTime",
                                                                "GetEventIndicators"]
        if cls_name.endswith("Slave"):
            names.remove("GetDerivatives" if prefix == "fmi2" else
                         "GetContinuousStateDerivatives")
        for n in names:
            fn = getattr(loader.dll, prefix + n)
            assert fn.argtypes, f"{prefix}{n} has no declared argument types"
        twin = copy.copy(loader)
        assert twin.dll is loader.dll
        twin.instanceName, twin.component = "b", None
        assert callable(twin.instantiate) and callable(loader.freeLibrary)
    finally:
        loader.freeLibrary()


def test_two_instances_share_one_library_and_free_independently(wmr_fmu, tmp_path):
    """The backends' shared loader: freeing the first instance leaves the second one's
    library loaded and working."""
    from wmr_cosim.hosting.fmi import archive
    from wmr_cosim.hosting.fmi.description import read_fmu
    from wmr_cosim.hosting.fmi.fmi2 import Fmi2Backend

    info = read_fmu(wmr_fmu)
    ext = archive.extract(wmr_fmu)
    try:
        a = Fmi2Backend(info, "co-simulation", ext.folder, "a")
        b = Fmi2Backend(info, "co-simulation", ext.folder, "b")
        assert a.dll is b.dll
        for backend in (a, b):
            backend.instantiate()
            backend.setup(0.0, None, None)
            backend.enter_initialization()
            backend.exit_initialization()
        a.terminate()
        a.free()
        vr = info.variables["x"].vr
        before = b.get("Real", [vr])[0]
        b.set("Real", [info.variables["u_r"].vr], [6.0])
        for k in range(10):
            b.do_step(0.02 * k, 0.02)
        assert b.get("Real", [vr])[0] != before
        b.terminate()
        b.free()
    finally:
        archive.release(ext)


@pytest.mark.parametrize("fixture, cls_name, prefix", [
    ("wmr_fmu", "FMU2Slave", "fmi2"), ("wmr_fmu", "FMU2Model", "fmi2"),
    ("wmr3_fmu", "FMU3Slave", "fmi3"), ("wmr3_fmu", "FMU3Model", "fmi3")])
def test_the_declaration_table_declares_what_fmpy_declares(fixture, cls_name, prefix,
                                                           request, tmp_path):
    """The loader the backends create (:func:`wmr_cosim.hosting.fmi.declare.fast_loader`)
    declares the same functions as FMPy's own, each with the same argument names,
    argument types and result type; so a new FMPy that declares them otherwise fails
    here, not in a run."""
    from wmr_cosim.hosting.fmi.declare import api_table, fast_loader

    cls, kw = _loader_class(request.getfixturevalue(fixture), cls_name, prefix, tmp_path)
    fast = fast_loader(cls)
    assert fast is not cls and issubclass(fast, cls) and fast.__name__ == cls.__name__
    assert api_table(cls) is not None
    theirs, ours = cls(**kw), fast(**kw)
    try:
        assert sorted(ours._functions) == sorted(theirs._functions)
        assert len(ours._functions) > 20
        for name, f in theirs._functions.items():
            g = ours._functions[name]
            assert list(g.argnames) == list(f.argnames), name
            assert tuple(g.argtypes) == tuple(f.argtypes), name
            assert g.restype == f.restype, name
            assert getattr(ours.dll, name) is g  # declared on the library, as FMPy does
    finally:
        ours.freeLibrary()
        theirs.freeLibrary()


def test_a_wrapper_the_table_cannot_read_leaves_the_class_to_fmpy():
    """A string or missing annotation, ``*args`` or a decorated wrapper: the class keeps
    FMPy's own declaration."""
    import functools

    from fmpy.fmi2 import FMU2Slave
    from wmr_cosim.hosting.fmi.declare import api_table, fast_loader

    def plain(self, component):
        return 0

    def star(self, *args):
        return 0

    def odd_class(name, fn, annotations):
        fn.__annotations__ = annotations
        return type(name, (FMU2Slave,), {"fmi2Extra": fn})

    good = {"component": ctypes.c_void_p, "return": ctypes.c_int}
    odd = [odd_class("FMU2Text", plain, {"component": "c_void_p", "return": ctypes.c_int}),
           odd_class("FMU2Bare", plain, {"return": ctypes.c_int}),
           odd_class("FMU2NoResult", plain, {"component": ctypes.c_void_p}),
           odd_class("FMU2Star", star, {"args": ctypes.c_void_p, "return": ctypes.c_int}),
           odd_class("FMU2Wrapped", functools.wraps(plain)(lambda self, component: 0), good)]
    for cls in odd:
        assert api_table(cls) is None, cls.__name__
        assert fast_loader(cls) is cls, cls.__name__
    assert api_table(object) is None
    fine = odd_class("FMU2Fine", plain, dict(good))
    rows = {r[0]: r for r in api_table(fine)}
    assert rows["fmi2Extra"][1:] == (["component"], [ctypes.c_void_p], ctypes.c_int)
    assert rows["fmi2GetVersion"][3] is ctypes.c_char_p  # bytes
    assert rows["fmi2DoStep"][1] == ["c", "currentCommunicationPoint",
                                     "communicationStepSize",
                                     "noSetFMUStatePriorToCurrentPoint"]
