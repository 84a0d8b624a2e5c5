"""The FMI API's ctypes declarations for FMPy's loaders, read once per loader class.

When an FMPy loader (``FMU2Slave``, ``FMU2Model``, ``FMU3Slave``, ``FMU3Model``) is
created it declares the argument and result types of every FMI function of the loaded
library from the annotations of its Python wrappers, found with ``inspect.getmembers``
and ``inspect.signature``, which is slow next to an FMU's set-up and is paid by the
first instance of every FMU of a run and by every isolated FMU's child process
(docs/bench.md has the figures). The wrappers are the same for every library, so
:func:`api_table` reads the table once per class, from the wrappers' code objects and
annotations, and
:func:`fast_loader` gives a subclass that applies it as FMPy does. Anything in a
wrapper this reading does not understand (a missing or string annotation, ``*args``, a
decorated wrapper) leaves the class to FMPy's own declaration. A test
(tests/test_fmpy_contract.py) checks that both declare the same functions, with the
same names, argument types and result type, so that a new FMPy that changes how it
declares them fails there first.
"""

from __future__ import annotations

import ctypes
import inspect
import threading
import types
import typing
from typing import Any

__all__ = ["api_table", "fast_loader"]

#: (C function name, argument names, argument types, result type)
Row = tuple[str, list[str], list[Any], Any]

_PREFIXES = {"FMU2": "fmi2", "FMU3": "fmi3"}
_MISSING = object()
_ODD_FLAGS = inspect.CO_VARARGS | inspect.CO_VARKEYWORDS
_FAST: dict[type, type] = {}
_FAST_LOCK = threading.Lock()


def _ctype(annotation: Any) -> Any:
    """The ctypes type FMPy declares for an annotation (the first member of a union),
    or :data:`_MISSING` when there is none to read."""
    if annotation is _MISSING or isinstance(annotation, str):
        return _MISSING
    if isinstance(annotation, types.UnionType):
        return typing.get_args(annotation)[0]
    return annotation


def api_table(cls: type) -> list[Row] | None:
    """The FMI functions ``cls`` (an FMPy loader class) declares, as FMPy would.

    Parameters
    ----------
    cls : type
        ``fmpy.fmi2.FMU2Slave``, ``FMU2Model``, ``fmpy.fmi3.FMU3Slave`` or ``FMU3Model``
        (or a subclass whose name starts the same).

    Returns
    -------
    list of (str, list of str, list, ctypes type) or None
        Per wrapper method named ``fmi2...`` / ``fmi3...``, in name order: the C
        function's name (the method's), its argument names and ctypes argument types
        (the annotations, the first member of a union), and its ctypes result type
        (``bytes`` is ``c_char_p``, ``int`` is ``c_int``). None when the class is not
        one of those or a wrapper cannot be read without ``inspect``.
    """
    prefix = next((p for k, p in _PREFIXES.items() if cls.__name__.startswith(k)), None)
    if prefix is None:
        return None
    rows: list[Row] = []
    for name in sorted(dir(cls)):
        if not name.startswith(prefix):
            continue
        fn = getattr(cls, name)
        code = getattr(fn, "__code__", None)
        annotations = getattr(fn, "__annotations__", None)
        if (code is None or not isinstance(annotations, dict)
                or hasattr(fn, "__wrapped__") or code.co_flags & _ODD_FLAGS
                or code.co_kwonlyargcount or code.co_argcount < 1):
            return None
        argnames = list(code.co_varnames[1:code.co_argcount])  # without self
        argtypes = [_ctype(annotations.get(a, _MISSING)) for a in argnames]
        restype = annotations.get("return", _MISSING)
        if restype is bytes:
            restype = ctypes.c_char_p
        elif restype is int:
            restype = ctypes.c_int
        if _MISSING in argtypes or _ctype(restype) is _MISSING:
            return None
        rows.append((name, argnames, argtypes, restype))
    return rows


def fast_loader(cls: type) -> type:
    """``cls`` (an FMPy loader class) with its declaration step taken from
    :func:`api_table`, read once; ``cls`` itself when the table cannot be read.

    The subclass keeps ``cls``'s name (FMPy decides some behaviour by it) and declares
    each function on the instance's library exactly as FMPy's ``_loadFunctions`` does:
    ``argnames``, ``argtypes`` and ``restype`` set on the library's function, which is
    kept in the loader's function table. A function the library lacks raises the
    ``AttributeError`` FMPy's own declaration raises.
    """
    with _FAST_LOCK:
        fast = _FAST.get(cls)
        if fast is None:
            table = api_table(cls)
            fast = cls if table is None else _subclass(cls, table)
            _FAST[cls] = fast
    return fast


def _subclass(cls: type, table: list[Row]) -> type:
    def _loadFunctions(self) -> None:  # noqa: N802 - FMPy's name, overridden
        for name, argnames, argtypes, restype in table:
            c_fun = getattr(self.dll, name)
            c_fun.argnames = argnames
            c_fun.argtypes = argtypes
            c_fun.restype = restype
            self._functions[name] = c_fun

    return type(cls.__name__, (cls,), {
        "_loadFunctions": _loadFunctions, "__module__": __name__,
        "__qualname__": cls.__name__,
        "__doc__": f"FMPy's {cls.__name__}, its API declared from a table read once."})
