"""Repository-wide pytest set-up: the ``slow`` marker.

Tests marked ``slow`` (the full 60 s paper scenarios, long runs) are skipped in a plain
``python -m pytest`` on a developer's machine and run when ``CI`` is set (as ``.ci/run``
does) or with ``--run-slow``; ``-m slow`` selects only them.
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


def pytest_collection_modifyitems(config, items):
    ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    if ci or config.getoption("--run-slow") or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: runs in CI, or with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
