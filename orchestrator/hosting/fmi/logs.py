"""Each FMU instance's log messages, routed to its own bounded log.

FMPy's native logger proxy (which formats FMI 2's printf-style messages) keeps ONE
process-wide pointer to the Python logger of the last callbacks it was given. A logger
bound to one instance would dangle once that instance is freed, and every later FMU
message in the process (any FMPy user's) would call freed memory. So one module-level
logger, alive for good, is what the proxy sees; it routes each message by the instance's
component environment to that instance's log. FMI 3 passes a logger per instance, which
needs no routing.
"""

from __future__ import annotations

import itertools
import threading
from collections import deque
from typing import Any

__all__ = ["LOG_KEEP", "decode", "fmi2_callbacks", "new_log", "unregister"]

#: Messages kept per instance (the newest): an FMU logging every call would otherwise
#: fill memory on a long run, and an error's explanation is among the last ones.
LOG_KEEP = 200

_SINKS: dict[int, deque] = {}
_IDS = itertools.count(1)
_LOCK = threading.Lock()
_DISPATCH = None


def new_log() -> deque:
    """An empty bounded log."""
    return deque(maxlen=LOG_KEEP)


def decode(message: Any) -> str:
    """A log message as text (FMUs pass bytes)."""
    if isinstance(message, bytes):
        return message.decode("utf-8", "replace")
    return str(message)


def _dispatch_logger():
    global _DISPATCH
    if _DISPATCH is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE, printLogMessage

        def dispatch(env, instance, status, category, message):
            sink = _SINKS.get(env or 0)
            if sink is not None:
                sink.append(decode(message))
            else:  # an FMU instantiated elsewhere with FMPy's default callbacks
                printLogMessage(env, instance, status, category, message)

        _DISPATCH = fmi2CallbackLoggerTYPE(dispatch)
    return _DISPATCH


def fmi2_callbacks(log: deque):
    """FMI 2 callbacks whose messages go to ``log``; returns ``(callbacks, env_id)``.

    Keep the callbacks alive as long as the instance; pass ``env_id`` to
    :func:`unregister` when the instance is freed.
    """
    import ctypes

    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
    )
    from fmpy.logging import addLoggerProxy

    with _LOCK:
        env = next(_IDS)
        _SINKS[env] = log
    cb = fmi2CallbackFunctions()
    cb.logger = _dispatch_logger()
    cb.componentEnvironment = env
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb, env


def unregister(env: int) -> None:
    """Stop routing messages of ``env`` (the instance is gone)."""
    with _LOCK:
        _SINKS.pop(env, None)
