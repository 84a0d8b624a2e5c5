"""Shared fixtures: the built plant FMU and a thin FMPy driver for it."""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def wmr_fmu(tmp_path_factory) -> Path:
    """Path of ``WMR.fmu``, built once per session into a temporary folder."""
    from fmus.build import ensure_fmu

    return ensure_fmu("wmr", tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def wmr3_fmu(tmp_path_factory) -> Path:
    """Path of ``WMR3.fmu`` (the FMI 3.0 build), built once per session."""
    from fmus.build import ensure_fmu

    return ensure_fmu("wmr3", tmp_path_factory.mktemp("fmus3"))


class WMRDriver:
    """Drive one ``WMR`` instance through FMPy's low-level ``FMU2Slave`` API.

    Parameters
    ----------
    fmu_path : Path
        The ``.fmu`` file.
    unzip_dir : Path
        Folder the FMU was extracted to (shared by instances of one test).
    params : dict, optional
        Parameter values set in initialization mode.
    name : str
        Instance name.
    """

    def __init__(self, fmu_path: Path, unzip_dir: Path, params: dict | None = None,
                 name: str = "plant") -> None:
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if params:
            self.set(params)
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, values: dict) -> None:
        """Set real variables by name."""
        names = list(values)
        self.fmu.setReal([self.vr[n] for n in names], [float(values[n]) for n in names])

    def get(self, names=None) -> dict:
        """Read real variables by name (default: every output)."""
        names = list(names or self.outputs)
        vals = self.fmu.getReal([self.vr[n] for n in names])
        return dict(zip(names, vals, strict=True))

    def step(self, h: float) -> None:
        """One communication step of ``h`` seconds from the current time."""
        self.fmu.doStep(self.t, h)
        self.t += h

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


@pytest.fixture(scope="session")
def wmr_unzipped(wmr_fmu) -> Path:
    """The extracted ``WMR.fmu`` (one copy for the session)."""
    d = Path(tempfile.mkdtemp(prefix="wmr-unzip-"))
    with zipfile.ZipFile(wmr_fmu) as zf:
        zf.extractall(d)
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def wmr_driver(wmr_fmu, wmr_unzipped):
    """Factory ``wmr_driver(params=None, name="plant") -> WMRDriver``; closed at teardown."""
    made = []

    def make(params: dict | None = None, name: str = "plant") -> WMRDriver:
        d = WMRDriver(wmr_fmu, wmr_unzipped, params, name)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


@pytest.fixture(scope="session")
def test_fmu(tmp_path_factory):
    """Factory ``test_fmu(name) -> Path`` of the C test FMUs of ``tests/testfmus`` (see its
    README): builds ``<name>.fmu`` once per session into a session temporary folder."""
    from testfmus.kit import build

    out_dir = tmp_path_factory.mktemp("testfmus")
    built: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in built:
            built[name] = build(name, out_dir)
        return built[name]

    return get
