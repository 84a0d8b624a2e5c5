"""One BLAS thread for co-simulation work.

A co-simulation multiplies small matrices (a few dozen numbers) thousands of times a
second. A multi-threaded BLAS, as numpy's OpenBLAS is by default (one thread per core),
hands some of them to its thread pool (numpy's ``A @ A.T`` becomes a threaded
``dsyrk``), and the pool's threads then spin waiting for more work before they sleep:
in paper case 1 on a 2-core machine, a tenth of a second of a core per run, taken from
the FMUs and components that run in processes of their own. So, unless the user chose
a thread count (one of :data:`ENV` set), a :class:`wmr_cosim.Simulation` with Python
components in its own process runs BLAS on one thread there from its construction until
its results are final, and the processes it starts for isolated Python components are
started with one BLAS thread. The earlier limits come back when the last simulation of
the process ends. A system of FMUs alone does no BLAS work in the tool's process (the
master moves a few numbers per step) and is left alone: finding the BLAS libraries costs
milliseconds of its set-up.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping

try:
    from threadpoolctl import ThreadpoolController
except ImportError:  # an install without it: thread counts are left as they are
    ThreadpoolController = None

__all__ = ["ENV", "child_environment", "needed", "one_thread", "release"]

#: Environment variables that set BLAS and OpenMP thread counts; when any is set, the
#: user chose, and the thread counts are left alone.
ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_LOCK = threading.Lock()
_HOLDERS = 0
_LIMITER = None  # threadpoolctl's limiter while a simulation holds the limit
# threadpoolctl's view of the loaded libraries, made once: finding them takes
# milliseconds, setting their thread counts microseconds.
_CONTROLLER = None


def _user_chose(env: Mapping[str, str]) -> bool:
    return any(name in env for name in ENV)


def needed(scenario) -> bool:
    """Whether ``scenario`` (an :class:`wmr_cosim.scenario.schema.Scenario`) runs Python
    components in this process, the only ones of a system that call BLAS here."""
    return any(spec.kind == "python" and spec.isolation != "process"
               for spec in scenario.components.values())


def one_thread() -> bool:
    """Limit the BLAS libraries loaded in this process to one thread (held until the
    matching :func:`release`; limits are counted, the first one sets them, on the
    libraries loaded when a simulation first asked: numpy's, and scipy's if
    scipy.linalg was imported by then).

    Returns
    -------
    bool
        True when this call holds the limit (call :func:`release` once, later); False
        when nothing was changed: one of :data:`ENV` is set, or ``threadpoolctl`` is
        missing.
    """
    global _HOLDERS, _LIMITER, _CONTROLLER
    if _user_chose(os.environ):
        return False
    with _LOCK:
        if _HOLDERS == 0:
            if _CONTROLLER is None:
                if ThreadpoolController is None:
                    return False
                _CONTROLLER = ThreadpoolController()
            _LIMITER = _CONTROLLER.limit(limits=1, user_api="blas")
        _HOLDERS += 1
        return True


def release() -> None:
    """Give back one :func:`one_thread` limit; the last one restores the earlier thread
    counts."""
    global _HOLDERS, _LIMITER
    with _LOCK:
        if _HOLDERS == 0:
            return
        _HOLDERS -= 1
        if _HOLDERS == 0 and _LIMITER is not None:
            _LIMITER.restore_original_limits()
            _LIMITER = None


def child_environment(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` for a process that hosts a component: one BLAS thread (each of
    :data:`ENV` set to ``1``) unless the user chose a thread count."""
    out = dict(env)
    if not _user_chose(env):
        out.update({name: "1" for name in ENV})
    return out
