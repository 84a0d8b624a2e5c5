"""Stepping many co-simulation FMUs per tick in C, on several threads.

:func:`stepper` compiles ``stepper.c`` once (with the C compiler the project builds its
FMUs with; the library is cached by the source's hash) and loads it. A
:class:`BatchPlan` holds one ``wmr_job`` per FMU instance that can be stepped this way
(co-simulation, real outputs only) and splits them over threads: a ctypes call releases
the interpreter lock, so each thread's C loop runs in parallel with the others, and a
tick costs one Python call per thread instead of several per FMU. An FMU isolated in a
process of its own is a job too when its steps go through the shared region
(:mod:`.host`): its request is posted before the FMUs in this process step and
collected after, so that the isolated FMUs step meanwhile and cost this process no
Python per step.

Threads never step two instances of one FMU file at the same time unless it is known to
be reentrant (the project's own FMUs, or a component with ``thread_safe = true``): the
FMI standard promises no more. Results are bit-identical to stepping one after the
other: every instance's inputs were set before the tick's steps, and no step reads
another's outputs.
"""

from __future__ import annotations

import ctypes
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from wmr_cosim.hosting.toolchain import compile_library

__all__ = ["BatchPlan", "Job", "compile_library", "stepper"]

_SOURCE = Path(__file__).with_name("stepper.c")
_LIB = None
_LOCK = threading.Lock()
_FAILED = False


class Job(ctypes.Structure):
    """The C struct ``wmr_job`` of stepper.c."""

    _fields_ = [
        ("comp", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("get", ctypes.c_void_p),
        ("vr", ctypes.POINTER(ctypes.c_uint)),
        ("nvr", ctypes.c_size_t),
        ("nvalues", ctypes.c_size_t),
        ("out", ctypes.POINTER(ctypes.c_double)),
        ("fmi", ctypes.c_int),
        ("status", ctypes.c_int),
        ("flags", ctypes.c_int),
        ("last", ctypes.c_double),
        ("finite", ctypes.c_int),
        ("stage", ctypes.c_int),
    ]


def stepper():
    """The loaded batch-stepper library, or None when it cannot be built here."""
    global _LIB, _FAILED
    with _LOCK:
        if _LIB is not None or _FAILED:
            return _LIB
        try:
            _LIB = _build()
        except Exception:  # no compiler, odd platform: the Python path does the same work
            _FAILED = True
            return None
        return _LIB


def _build():
    lib_path = compile_library(_SOURCE)
    lib = ctypes.CDLL(str(lib_path))
    lib.wmr_step_jobs.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double,
                                  ctypes.c_double]
    lib.wmr_step_jobs.restype = ctypes.c_int
    lib.wmr_job_size.restype = ctypes.c_size_t
    if lib.wmr_job_size() != ctypes.sizeof(Job):
        raise RuntimeError("the stepper's job layout differs from ctypes'")
    return lib


class BatchPlan:
    """The jobs of the instances stepped together at one rate, split over threads.

    Parameters
    ----------
    parts : list of dict
        One per instance, from :meth:`wmr_cosim.hosting.fmu_component.FMUComponent.native_job`:
        ``comp``, ``do_step``, ``get`` (addresses), ``vrs``, ``n_values``, ``fmi`` (2, 3,
        or 0: an isolated FMU's request through its shared region), ``binary`` (the
        library file), ``reentrant``, and optionally ``keep`` (what the addresses point
        into).
    workers : int
        Threads to use (1: the calling thread alone).
    """

    def __init__(self, parts: list[dict], workers: int) -> None:
        self.lib = stepper()
        order, self.slices = _split(parts, max(1, workers))
        self.order = order  # position in the job array -> index into parts
        self.jobs = (Job * len(parts))()
        self._keep = []
        # Every job's outputs go to one buffer, in job order, read with one slice per tick.
        self.offsets = [0] * len(parts)  # index into parts -> first value in the buffer
        total = sum(p["n_values"] for p in parts)
        self.buffer = (ctypes.c_double * max(1, total))()
        base = ctypes.addressof(self.buffer)
        at = 0
        self._k = [0] * len(parts)
        for k, i in enumerate(order):
            p = parts[i]
            vr = (ctypes.c_uint * max(1, len(p["vrs"])))(*p["vrs"])
            self._keep.extend((vr, p.get("keep")))
            job = self.jobs[k]
            job.comp, job.do_step, job.get = p["comp"], p["do_step"], p["get"]
            job.vr, job.nvr = ctypes.cast(vr, ctypes.POINTER(ctypes.c_uint)), len(p["vrs"])
            job.nvalues = p["n_values"]
            job.out = ctypes.cast(base + 8 * at, ctypes.POINTER(ctypes.c_double))
            job.fmi = p["fmi"]
            self.offsets[i], self._k[i] = at, k
            at += p["n_values"]
        self.n_values = [p["n_values"] for p in parts]
        self._runs: list[tuple[int, int, int]] = []
        self._size = ctypes.sizeof(Job)
        self._base = ctypes.addressof(self.jobs)
        live = [s for s in self.slices if s[1] > 0]
        self.slices = live
        self._pool = ThreadPoolExecutor(max_workers=len(live) - 1,
                                        thread_name_prefix="wmr-step") \
            if len(live) > 1 else None

    def step(self, t: float, h: float) -> int:
        """Step every job from ``t`` by ``h``; return how many need a look from Python."""
        call, base, size = self.lib.wmr_step_jobs, self._base, self._size
        if self._pool is None:
            start, count = self.slices[0]
            return call(base + start * size, count, t, h)
        futures = [self._pool.submit(call, base + s * size, c, t, h)
                   for s, c in self.slices[1:]]
        start, count = self.slices[0]
        odd = call(base + start * size, count, t, h)
        return odd + sum(f.result() for f in futures)

    def job(self, i: int) -> Job:
        """The job of instance ``i`` (index into the parts given)."""
        return self.jobs[self._k[i]]

    def values(self, i: int) -> list[float]:
        """Instance ``i``'s outputs after the last step."""
        at = self.offsets[i]
        return self.buffer[at:at + self.n_values[i]]

    def route(self, destinations: list[list[int]]) -> None:
        """Where :meth:`publish` puts each instance's outputs: ``destinations[i]`` are the
        positions of instance ``i``'s outputs in the master's value list. Runs that are
        contiguous on both sides become one slice assignment."""
        pairs = sorted((self.offsets[i] + j, d) for i, dst in enumerate(destinations)
                       for j, d in enumerate(dst))
        runs: list[list[int]] = []
        for src, dst in pairs:
            if runs and runs[-1][0] + runs[-1][2] == src and runs[-1][1] + runs[-1][2] == dst:
                runs[-1][2] += 1
            else:
                runs.append([src, dst, 1])
        self._runs = [(s, d, n) for s, d, n in runs]

    def publish(self, values: list) -> None:
        """Copy the last step's outputs into ``values`` (see :meth:`route`)."""
        buf = self.buffer[:]
        for s, d, n in self._runs:
            values[d:d + n] = buf[s:s + n]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _split(parts: list[dict], workers: int) -> tuple[list[int], list[tuple[int, int]]]:
    """Order the jobs by thread and cut them into contiguous slices of similar size;
    the instances of an FMU file that is not reentrant all go to one thread."""
    groups: list[list[int]] = []
    by_binary: dict[str, list[int]] = {}
    for i, p in enumerate(parts):
        if p["reentrant"]:
            groups.append([i])
        else:
            by_binary.setdefault(p["binary"], []).append(i)
    groups.extend(by_binary.values())
    groups.sort(key=len, reverse=True)
    buckets: list[list[int]] = [[] for _ in range(workers)]
    for g in groups:  # largest first into the emptiest thread
        min(buckets, key=len).extend(g)
    order, slices, start = [], [], 0
    for b in buckets:
        order.extend(b)
        slices.append((start, len(b)))
        start += len(b)
    return order, slices
