"""The processes a test starts and everything they start, from ``/proc`` (Linux).

A process is named by its pid and its start time (field 22 of ``/proc/PID/stat``), so
that a pid reused by an unrelated process is never taken for, or killed as, one of the
test's. :class:`Tracked` remembers the processes a test saw and kills those still running
when the test ends, passed or failed, with every process in the groups they lead (what
they started after the test looked, even once orphaned)::

    with Tracked() as tracked:
        tracked.add_tree(proc.pid)      # the command and its descendants now
        ...
        assert not tracked.wait_gone(2.5)
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

__all__ = ["Proc", "Tracked", "descendants", "running"]

Proc = tuple[int, int]  #: (pid, start time in clock ticks)


def _stat(pid: int) -> tuple[int, str, int, int] | None:
    """``(parent pid, state, start time, process group)`` of ``pid``, or None when it
    is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return int(fields[1]), fields[0], int(fields[19]), int(fields[2])


def _all() -> dict[int, tuple[int, str, int, int]]:
    """Every process now, by pid (see :func:`_stat`)."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None:
                out[int(entry)] = st
    return out


def running(proc: Proc) -> bool:
    """Whether ``proc`` still runs (exists with its start time, and is not a zombie)."""
    st = _stat(proc[0])
    return st is not None and st[2] == proc[1] and st[1] != "Z"


def descendants(pid: int) -> list[Proc]:
    """``pid`` and every process below it now (zombies left out)."""
    children: dict[int, list[int]] = {}
    for p, st in _all().items():
        children.setdefault(st[0], []).append(p)
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        st = _stat(p)
        if st is not None and st[1] != "Z":
            out.append((p, st[2]))
        todo.extend(children.get(p, ()))
    return out


class Tracked:
    """Processes a test saw; whatever of them still runs is killed on leaving."""

    def __init__(self) -> None:
        self.procs: set[Proc] = set()
        self.groups: set[int] = set()  # process groups led by a tracked process

    def add_tree(self, pid: int) -> list[Proc]:
        """Track ``pid`` and its descendants now; returns them."""
        found = descendants(pid)
        self.procs.update(found)
        for p, _ in found:
            st = _stat(p)
            if st is not None and st[3] == p:
                self.groups.add(p)
        return found

    def alive(self) -> list[Proc]:
        return sorted(p for p in self.procs if running(p))

    def wait_gone(self, timeout: float) -> list[Proc]:
        """Wait up to ``timeout`` s for every tracked process to end; those still
        running then."""
        deadline = time.monotonic() + timeout
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.alive()

    def kill(self) -> None:
        """SIGKILL to every tracked process still running, and to every process in a
        group one of them leads (never the test's own group)."""
        everyone = _all()
        groups = self.groups - {os.getpgrp()}
        doomed = set(self.alive()) | {(p, st[2]) for p, st in everyone.items()
                                      if st[3] in groups and st[1] != "Z"}
        for proc in doomed:
            if running(proc):
                try:
                    os.kill(proc[0], signal.SIGKILL)
                except OSError:
                    pass

    def __enter__(self) -> Tracked:
        return self

    def __exit__(self, *exc) -> None:
        self.kill()
