"""Shared fixtures: the built FMUs (the plant's and the test kit's) and FMPy drivers.

The FMUs are built once per test run into a folder every pytest-xdist worker shares,
under a file lock, so that workers neither build the same FMU twice nor read one being
written.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from fmpy_driver import FMUDriver, extract

REPO = Path(__file__).resolve().parents[1]


def shared_folder(tmp_path_factory, name: str) -> Path:
    """A folder ``name`` of this test run that every xdist worker shares (without xdist,
    one of the session's temporary folder)."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the run's folder, above each worker's own
    folder = root / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@contextmanager
def locked(folder: Path, what: str) -> Iterator[None]:
    """Hold the exclusive lock ``folder/.what.lock`` (waits for another worker's)."""
    with open(folder / f".{what}.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _plant_fmu(tmp_path_factory, name: str) -> Path:
    from wmr_fmus.build import ensure_fmu

    folder = shared_folder(tmp_path_factory, "fmus")
    with locked(folder, name):
        return ensure_fmu(name, folder)


@pytest.fixture(scope="session")
def wmr_fmu(tmp_path_factory) -> Path:
    """Path of ``WMR.fmu``, built once per test run into a temporary folder."""
    return _plant_fmu(tmp_path_factory, "wmr")


@pytest.fixture(scope="session")
def wmr3_fmu(tmp_path_factory) -> Path:
    """Path of ``WMR3.fmu`` (the FMI 3.0 build), built once per test run."""
    return _plant_fmu(tmp_path_factory, "wmr3")


@pytest.fixture(scope="session")
def unzipped_fmu(tmp_path_factory):
    """Factory ``unzipped_fmu(fmu) -> Path``: each ``.fmu`` file extracted once per
    session (per worker) into a session temporary folder."""
    done: dict[Path, Path] = {}

    def get(fmu: Path) -> Path:
        fmu = Path(fmu)
        if fmu not in done:
            done[fmu] = extract(fmu, tmp_path_factory.mktemp(f"unzip-{fmu.stem}"))
        return done[fmu]

    return get


@pytest.fixture
def fmu_driver(unzipped_fmu):
    """Factory ``fmu_driver(fmu, params=None, name="plant", **kw) -> FMUDriver`` (the
    keywords of :class:`fmpy_driver.FMUDriver`); every driver is closed at teardown."""
    made: list[FMUDriver] = []

    def make(fmu: Path, params: dict | None = None, name: str = "plant",
             **kw) -> FMUDriver:
        d = FMUDriver(fmu, unzipped_fmu(fmu), params, name, **kw)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


@pytest.fixture
def wmr_driver(fmu_driver, wmr_fmu):
    """Factory ``wmr_driver(params=None, name="plant", **kw) -> FMUDriver`` of ``WMR.fmu``
    (co-simulation unless ``interface`` says otherwise)."""
    return lambda params=None, name="plant", **kw: fmu_driver(wmr_fmu, params, name, **kw)


@pytest.fixture
def wmr3_driver(fmu_driver, wmr3_fmu):
    """Factory ``wmr3_driver(params=None, name="plant", **kw) -> FMUDriver`` of
    ``WMR3.fmu``."""
    return lambda params=None, name="plant", **kw: fmu_driver(wmr3_fmu, params, name, **kw)


@pytest.fixture(scope="session")
def test_fmu(tmp_path_factory):
    """Factory ``test_fmu(name) -> Path`` of the C test FMUs of ``tests/testfmus`` (see its
    README): builds ``<name>.fmu`` once per test run into a temporary folder."""
    from testfmus.kit import build

    out_dir = shared_folder(tmp_path_factory, "testfmus")
    built: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in built:
            with locked(out_dir, name):
                built[name] = build(name, out_dir)
        return built[name]

    return get
