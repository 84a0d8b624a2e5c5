"""Checks of the values in a file a user hands the tool: scenarios, studies, SSPs.

Such a file is data (TOML or XML, never evaluated), and each value in it is checked
before anything runs. Each helper takes the file (``source``), the dotted key of the
value as the file writes it (``key``, e.g. ``components.plant.step``) and the value,
and either returns the value checked (and converted: a number as a float) or raises
:class:`~wmr_cosim.errors.ScenarioError` naming the file, the key and what is
expected. So every reader refuses the same mistakes with the same words:

- keys: :func:`dotted` (a key for messages), :func:`unknown_keys`, :func:`is_bare`,
  :func:`bare_name` (a name that becomes part of another name: bare-key characters);
- numbers: :func:`number` (finite; optionally ``> 0`` or ``>= 0``), :func:`number_text`
  (the same, written as text), :func:`whole` (an integer in a range),
  :func:`fits_64_bits` (every integer in a value);
- types: :func:`table`, :func:`text`, :func:`boolean`, :func:`strings`, :func:`one_of`;
- messages: :func:`short` (a value cut to a readable length).

Component parameters (the values a Python component's constructor gets) are checked by
the components themselves.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Collection, Iterator
from typing import Any

from wmr_cosim.errors import ScenarioError

__all__ = ["BARE_KEY", "bare_name", "boolean", "dotted", "fits_64_bits", "is_bare",
           "number", "number_text", "one_of", "short", "strings", "table", "text",
           "unknown_keys", "walk", "whole"]

#: A TOML bare key: letters, digits, ``_`` and ``-``.
BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def is_bare(key: Any) -> bool:
    """Whether ``key`` can stand in TOML without quotes (and so in a name or a suffix)."""
    return bool(BARE_KEY.match(str(key)))


def dotted(prefix: str, key: Any) -> str:
    """``prefix.key`` for messages, with ``key`` quoted as TOML writes it when it is not a
    bare key, so that a key holding a newline or a dot still gives a one-line message."""
    k = str(key)
    if not is_bare(k):
        k = json.dumps(k, ensure_ascii=False)
    return f"{prefix}.{k}" if prefix else k


def short(value: Any, n: int = 60) -> str:
    """``repr(value)`` cut to ``n`` characters, for messages about huge values."""
    out = repr(value)
    return out if len(out) <= n else out[:n] + "..."


def walk(value: Any, key: str = "") -> Iterator[tuple[str, Any, int]]:
    """Every node of a TOML value, without recursion: ``(key, node, depth)``, the key as
    messages write it (``a.b[2]``) and the depth in tables and arrays (the top is 1)."""
    todo = [(key, value, 1)]
    while todo:
        where, node, depth = todo.pop()
        yield where, node, depth
        if isinstance(node, dict):
            todo.extend((dotted(where, k), v, depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            todo.extend((f"{where}[{i}]", v, depth + 1) for i, v in enumerate(node))


def table(source: str, key: str, value: Any) -> dict[str, Any]:
    """``value`` if it is a table (a dict), else an error."""
    if not isinstance(value, dict):
        raise ScenarioError(source, key, f"expected a table, got {type(value).__name__} "
                            f"{short(value)}")
    return value


def unknown_keys(source: str, prefix: str, values: dict[str, Any], allowed: Collection[str],
                 hint: Callable[[str], str] | None = None) -> None:
    """Refuse the first key of ``values`` that is not in ``allowed``.

    Parameters
    ----------
    prefix : str
        The table's own key (``""`` at the top level); the message names
        ``prefix.key``.
    hint : callable, optional
        ``hint(key)`` gives more words for the message (or ``""``).
    """
    for k in values:
        if k not in allowed:
            more = hint(k) if hint is not None else ""
            raise ScenarioError(source, dotted(prefix, k),
                                f"unknown key; expected one of {sorted(allowed)}{more}")


def number(source: str, key: str, value: Any, *, positive: bool = False,
           nonnegative: bool = False) -> float:
    """A finite real number (an integer or a float, not a boolean) as a float.

    Parameters
    ----------
    positive, nonnegative : bool
        Also require ``> 0`` or ``>= 0``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(source, key, f"expected a number, got {short(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ScenarioError(source, key, f"expected a number of ordinary size, got an integer "
                            f"of {len(str(abs(value)))} digits") from None
    if not math.isfinite(value):
        raise ScenarioError(source, key, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ScenarioError(source, key, f"expected a number > 0, got {value!r}")
    if nonnegative and value < 0:
        raise ScenarioError(source, key, f"expected a number >= 0, got {value!r}")
    return value


def number_text(source: str, key: str, text: str | None, what: str) -> float:
    """A finite number written as text (an XML attribute, e.g. an SSP's ``factor``).

    Parameters
    ----------
    what : str
        The text's name in the message (``"factor"``: ``factor = 'x' is not a number``).
    """
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ScenarioError(source, key, f"{what} = {short(text)} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(source, key, f"{what} = {short(text)} is not finite")
    return value


def whole(source: str, key: str, value: Any, low: int, high: int | None = None) -> int:
    """An integer (not a boolean, not a float) from ``low`` to ``high`` (inclusive; no
    upper bound when ``high`` is None)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or \
            (high is not None and value > high):
        span = f"from {low} to {high}" if high is not None else f">= {low}"
        raise ScenarioError(source, key, f"expected a whole number {span}, got {short(value)}")
    return value


def fits_64_bits(source: str, key: str, value: Any) -> None:
    """Refuse an integer in ``value`` (a number, or a table or list of them) that no FMI
    type or numpy array holds (beyond 64 bits), naming its own key."""
    todo = [value]
    while todo:  # a first pass without the keys: most values have no such integer
        node = todo.pop()
        if isinstance(node, dict):
            todo.extend(node.values())
        elif isinstance(node, list):
            todo.extend(node)
        elif _beyond_64_bits(node):
            break
    else:
        return
    for where, node, _ in walk(value, key):
        if _beyond_64_bits(node):
            raise ScenarioError(source, where, f"expected a number that fits in 64 bits, got "
                                f"an integer of {len(str(abs(node)))} digits")


def _beyond_64_bits(node: Any) -> bool:
    return isinstance(node, int) and not isinstance(node, bool) and not -2**63 <= node < 2**64


def text(source: str, key: str, value: Any, what: str = "a non-empty string") -> str:
    """A string with more than blanks in it."""
    if not isinstance(value, str) or not value.strip():
        raise ScenarioError(source, key, f"expected {what}, got {short(value)}")
    return value


def boolean(source: str, key: str, value: Any) -> bool:
    """``true`` or ``false`` (not a number that looks like one)."""
    if not isinstance(value, bool):
        raise ScenarioError(source, key, f"expected true or false, got {short(value)}")
    return value


def strings(source: str, key: str, value: Any, what: str = "a list of strings") -> list[str]:
    """A list whose items are all strings."""
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(source, key, f"expected {what}")
    return value


def one_of(source: str, key: str, value: Any, choices: Collection[Any]) -> Any:
    """``value`` if it is one of ``choices``."""
    if isinstance(value, bool) or value not in choices:
        raise ScenarioError(source, key, f"expected one of {list(choices)}, got {short(value)}")
    return value


def bare_name(source: str, key: str, name: Any, what: str, becomes: str) -> str:
    """A name that becomes part of another name: bare-key characters only, so that it
    reads the same in a file name, a column or a metric.

    Parameters
    ----------
    what : str
        What the name is (``"a window name"``), for the message.
    becomes : str
        What it becomes (``"a suffix of the metric names"``).
    """
    if not is_bare(name):
        raise ScenarioError(source, key, f"{what} is a bare key (letters, digits, _ and -): "
                            f"it becomes {becomes}")
    return str(name)
