"""Repository-wide pytest set-up: the ``slow`` marker.

Tests marked ``slow`` (the full 60 s paper scenarios, long runs) are skipped in a plain
``python -m pytest`` on a developer's machine and run when ``CI`` is set (as ``.ci/run``
does) or with ``--run-slow``; ``-m slow`` selects only them. Run by several pytest-xdist
workers, the slow tests go first, dealt out between the workers.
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
    if ci or config.getoption("--run-slow") or "slow" in (config.getoption("-m") or ""):
        workers = getattr(config, "workerinput", {}).get("workercount", 1)
        if workers > 1:
            items[:] = deal_slow_first(items, workers)
        return
    skip = pytest.mark.skip(reason="slow: runs in CI, or with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def deal_slow_first(items: list, workers: int) -> list:
    """The tests reordered for ``workers`` pytest-xdist workers under ``--dist worksteal``.

    Worksteal hands each worker one contiguous share of the collection (the first
    ``len // workers`` tests to the first, and so on) and lets an idle worker take over
    the end of a busy one's queue. Each share here starts with its turn of the slow
    tests (dealt in collection order), so that every slow test starts early on some
    worker instead of ending the run alone; the other tests keep their order, so the
    tests of a module stay together (module fixtures are made once per worker).
    """
    slow = [it for it in items if "slow" in it.keywords]
    rest = [it for it in items if "slow" not in it.keywords]
    order: list = []
    left = len(items)
    for w in range(workers):
        size = left // (workers - w)  # the share worksteal sends this worker first
        mine = slow[w::workers]
        take = max(0, size - len(mine))
        order += mine + rest[:take]
        rest = rest[take:]
        left -= size
    return order + rest
