"""A small TOML writer for tests (the standard library reads TOML but does not write it).

``dumps(data)`` writes top-level scalars and arrays first, then one ``[table]`` per
nested table, with tables inside arrays or below the second level written inline. It
handles every value ``tomllib`` returns except dates and times: str, bool, int, float
(including nan and inf), lists and dicts; keys that are not bare keys are quoted.
"""

from __future__ import annotations

import math
import re
from typing import Any

__all__ = ["dumps", "key", "value"]

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def key(k: str) -> str:
    """A key as TOML writes it: bare when possible, else quoted."""
    return k if _BARE.match(k) else _string(k)


def value(v: Any) -> str:
    """A value as an inline TOML expression."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def dumps(data: dict[str, Any]) -> str:
    """TOML text for ``data`` (a dict as :func:`tomllib.loads` would return it)."""
    lines = [f"{key(k)} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            _table(lines, [k], v)
    return "\n".join(lines) + "\n"


def _table(lines: list[str], path: list[str], table: dict[str, Any]) -> None:
    lines.append("")
    lines.append("[" + ".".join(key(p) for p in path) + "]")
    subtables = []
    for k, v in table.items():
        if isinstance(v, dict) and v and len(path) < 2:
            subtables.append((k, v))
        else:
            lines.append(f"{key(k)} = {value(v)}")
    for k, v in subtables:
        _table(lines, [*path, k], v)
