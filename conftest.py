"""Repository-wide pytest set-up: the ``slow`` marker, and the tests' order for pytest-xdist.

Tests marked ``slow`` (the full 60 s paper scenarios, long runs) are skipped in a plain
``python -m pytest`` on a developer's machine and run when ``CI`` is set (as ``.ci/run``
does) or with ``--run-slow``; ``-m slow`` selects only them. Run by pytest-xdist with
``--dist loadgroup`` (as ``.ci/run`` does), the tests are grouped and ordered for the
workers (:func:`order_for_workers`).
"""

import os
from pathlib import Path

import pytest

# The tests' own components (tests/support) are named by the scenarios the tests write;
# scenarios may name modules only from allowed folders, and this is the tests' folder.
_SUPPORT = str(Path(__file__).resolve().parent / "tests" / "support")
_allowed = [p for p in os.environ.get("WMR_COSIM_ALLOW_MODULES", "").split(os.pathsep) if p]
if _SUPPORT not in _allowed:
    os.environ["WMR_COSIM_ALLOW_MODULES"] = os.pathsep.join([*_allowed, _SUPPORT])


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", help="also run tests marked slow")


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long runs (full paper scenarios); CI runs them")


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per CPU this process may run on (its affinity mask), not
    per physical core (pytest-xdist's count when psutil is installed, which gives one
    worker on a machine of two hyper-threads)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def pytest_collection_modifyitems(config, items):
    ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    if not (ci or config.getoption("--run-slow") or "slow" in (config.getoption("-m") or "")):
        skip = pytest.mark.skip(reason="slow: runs in CI, or with --run-slow")
        for item in items:
            if "slow" in item.keywords:
                item.add_marker(skip)
    if getattr(config, "workerinput", {}).get("dist") == "loadgroup":
        items[:] = order_for_workers(items)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """Tell each pytest-xdist worker the distribution mode (a worker's own ``--dist`` option
    reads ``no``)."""
    node.workerinput["dist"] = node.config.getoption("dist")


def _shares_a_module_fixture(item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    return info is not None and any(
        defs and defs[-1].scope in ("module", "class")
        for defs in info.name2fixturedefs.values())


def order_for_workers(items: list) -> list:
    """The tests grouped and ordered for pytest-xdist's ``--dist loadgroup``.

    Loadgroup hands out work units, the tests of one ``xdist_group`` together and any
    other test alone, in the order of the collection, one more to each worker that runs
    low. The tests of a module with a module- or class-scoped fixture (a Dask cluster,
    FMU misuse cases run all at once) become one group, so that the fixture is made
    once; then the slow tests go first (with their groups), the groups next, and the
    single tests last, where they fill the gaps, so that no long test starts at the end.
    """
    grouped = {item.path for item in items if _shares_a_module_fixture(item)}
    for item in items:
        if item.path in grouped:
            item.add_marker(pytest.mark.xdist_group(item.path.name))
    slow = [it for it in items if "slow" in it.keywords]
    groups = [it for it in items if it.path in grouped and "slow" not in it.keywords]
    single = [it for it in items if it.path not in grouped and "slow" not in it.keywords]
    return slow + groups + single
