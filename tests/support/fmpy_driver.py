"""Drive one FMU instance through FMPy's low-level classes, for the tests.

One driver for FMI 2.0 and 3.0, co-simulation and model exchange: the tests of the plant
FMUs (``WMR``, ``WMR3``) and of their model-exchange interface call the FMU the same way
through it. The conftest fixtures ``fmu_driver``, ``wmr_driver`` and ``wmr3_driver`` make
drivers and free them at teardown.
"""

from __future__ import annotations

import ctypes
import zipfile
from pathlib import Path

__all__ = ["FMUDriver", "extract"]


def extract(fmu: Path, folder: Path) -> Path:
    """Extract the archive ``fmu`` into ``folder`` (created) and return ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    return folder


class FMUDriver:
    """One instance of an FMU, instantiated and initialised through FMPy.

    Parameters
    ----------
    fmu_path : Path
        The ``.fmu`` file (its model description is read from it).
    unzip_dir : Path
        Folder the FMU was extracted to (shared by instances of one FMU).
    params : dict, optional
        Real (``Float64``) values to set before initialisation ends: in initialization
        mode, or, for an FMI 3.0 co-simulation FMU, in Instantiated (where its fixed
        parameters may be set).
    name : str
        Instance name.
    interface : {"CoSimulation", "ModelExchange"}
        Which interface to instantiate.
    start_time : float
        Start of the experiment (s).
    continuous : bool
        Model exchange only: enter continuous-time mode after initialisation (``False``:
        stay in event mode).

    Attributes
    ----------
    fmu : fmpy FMU object
        ``FMU2Slave``, ``FMU2Model``, ``FMU3Slave`` or ``FMU3Model`` (``None`` once closed).
    fmi : int
        2 or 3.
    vr : dict
        Value reference of each variable, by name.
    outputs : list of str
        Names of the outputs.
    n_states : int
        Number of continuous states (model exchange).
    messages : list of str
        Messages an FMI 3.0 instance logged.
    t : float
        Current time (s) of a co-simulation instance stepped by :meth:`step`.
    """

    def __init__(self, fmu_path: Path, unzip_dir: Path, params: dict | None = None,
                 name: str = "plant", *, interface: str = "CoSimulation",
                 start_time: float = 0.0, continuous: bool = True) -> None:
        from fmpy import read_model_description

        if interface not in ("CoSimulation", "ModelExchange"):
            raise ValueError(f"interface must be CoSimulation or ModelExchange, "
                             f"got {interface!r}")
        md = read_model_description(str(fmu_path))
        self.fmi = 2 if md.fmiVersion.startswith("2") else 3
        self.me = interface == "ModelExchange"
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        self.n_states = len(md.derivatives)
        self.messages: list[str] = []
        self.t = start_time
        kind = md.modelExchange if self.me else md.coSimulation
        kw = dict(guid=md.guid, unzipDirectory=str(unzip_dir),
                  modelIdentifier=kind.modelIdentifier, instanceName=name)
        if self.fmi == 2:
            from fmpy.fmi2 import FMU2Model, FMU2Slave

            self.fmu = (FMU2Model if self.me else FMU2Slave)(**kw)
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=start_time)
            self.fmu.enterInitializationMode()
            self.set(params or {})
            self.fmu.exitInitializationMode()
            if self.me:
                assert self.fmu.newDiscreteStates() == (False,) * 5 + (0.0,)
        else:
            from fmpy.fmi3 import FMU3Model, FMU3Slave

            self.fmu = (FMU3Model if self.me else FMU3Slave)(**kw)
            self.fmu.instantiate(logMessage=self._log)
            if not self.me:
                self.set(params or {})
            self.fmu.enterInitializationMode(startTime=start_time)
            if self.me:
                self.set(params or {})
            self.fmu.exitInitializationMode()
            if self.me:
                assert self.fmu.updateDiscreteStates() == (False,) * 5 + (0.0,)
        if self.me and continuous:
            self.fmu.enterContinuousTimeMode()

    def _log(self, env, status, category, message) -> None:
        self.messages.append(message.decode())

    # -- values ---------------------------------------------------------------------------
    def set(self, values: dict) -> None:
        """Set real variables by name."""
        names = list(values)
        if names:
            setter = self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64
            setter([self.vr[n] for n in names], [float(values[n]) for n in names])

    def get(self, names=None) -> dict:
        """Read real variables by name (default: every output)."""
        names = list(names or self.outputs)
        getter = self.fmu.getReal if self.fmi == 2 else self.fmu.getFloat64
        return dict(zip(names, getter([self.vr[n] for n in names]), strict=True))

    # -- co-simulation --------------------------------------------------------------------
    def step(self, h: float) -> None:
        """One communication step of ``h`` seconds from the current time; an FMI 3.0
        step must end where it was asked to, with no event, early return or stop."""
        if self.fmi == 2:
            self.fmu.doStep(self.t, h)
        else:
            event, terminate, early, last = self.fmu.doStep(self.t, h)
            assert not (event or terminate or early)
            assert abs(last - (self.t + h)) <= 1e-12
        self.t += h

    # -- model exchange -------------------------------------------------------------------
    def states(self):
        """The continuous states, as a numpy array."""
        import numpy as np

        x = (ctypes.c_double * self.n_states)()
        self.fmu.getContinuousStates(x, self.n_states)
        return np.array(x)

    def set_states(self, x) -> None:
        """Set the continuous states."""
        self.fmu.setContinuousStates((ctypes.c_double * self.n_states)(*map(float, x)),
                                     self.n_states)

    def derivatives(self):
        """The derivatives of the continuous states, as a numpy array."""
        import numpy as np

        dx = (ctypes.c_double * self.n_states)()
        if self.fmi == 2:
            self.fmu.getDerivatives(dx, self.n_states)
        else:
            self.fmu.getContinuousStateDerivatives(dx, self.n_states)
        return np.array(dx)

    def nominals(self):
        """The nominal values of the continuous states, as a numpy array."""
        import numpy as np

        x = (ctypes.c_double * self.n_states)()
        self.fmu.getNominalsOfContinuousStates(x, self.n_states)
        return np.array(x)

    # -- FMU state ------------------------------------------------------------------------
    def get_state(self):
        """A copy of the FMU's state (free it with :meth:`free_state`)."""
        return self.fmu.getFMUstate() if self.fmi == 2 else self.fmu.getFMUState()

    def set_state(self, state) -> None:
        """Restore a state of :meth:`get_state`."""
        (self.fmu.setFMUstate if self.fmi == 2 else self.fmu.setFMUState)(state)

    def free_state(self, state) -> None:
        """Free a state of :meth:`get_state`."""
        (self.fmu.freeFMUstate if self.fmi == 2 else self.fmu.freeFMUState)(state)

    def serialize(self, state) -> bytes:
        """The bytes of a state."""
        if self.fmi == 2:
            return self.fmu.serializeFMUstate(state)
        return self.fmu.serializeFMUState(state)

    def deserialize(self, blob: bytes):
        """A state from the bytes of :meth:`serialize`."""
        if self.fmi == 2:
            return self.fmu.deSerializeFMUstate(blob)
        return self.fmu.deserializeFMUState(blob)

    def close(self) -> None:
        """Terminate (if still possible) and free the instance; safe to call twice."""
        if self.fmu is None:
            return
        from fmpy.fmi1 import FMICallException

        try:
            self.fmu.terminate()
        except FMICallException:
            pass  # already terminated or in the error state: freeing is still allowed
        self.fmu.freeInstance()
        self.fmu = None
