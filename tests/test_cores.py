"""The cores a process counts as its own (orchestrator/hosting/cores.py)."""

from __future__ import annotations

import os

import pytest
from wmr_cosim.hosting import cores


def affinity() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def test_the_affinity_mask_without_a_share(monkeypatch):
    monkeypatch.delenv(cores.ENV, raising=False)
    assert cores.usable_cores() == max(1, affinity())


def test_a_share_caps_the_count(monkeypatch):
    monkeypatch.setenv(cores.ENV, "1")
    assert cores.usable_cores() == 1
    monkeypatch.setenv(cores.ENV, str(affinity() + 5))  # never more than the mask
    assert cores.usable_cores() == max(1, affinity())


@pytest.mark.parametrize("value", ["", "0", "-1", "two", "1.5"])
def test_a_share_that_is_no_whole_number_above_zero_is_ignored(monkeypatch, value):
    monkeypatch.setenv(cores.ENV, value)
    assert cores.usable_cores() == max(1, affinity())
