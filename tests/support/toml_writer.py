"""A small TOML writer for tests (the standard library reads TOML but does not write it).

``dumps(data)`` writes top-level scalars and arrays first, then one ``[table]`` per
nested table, with tables inside arrays or below the second level written inline. Keys
and values are written by the study module's writer (:func:`wmr_experiments.study.toml_value`,
which a study uses for its ``--set`` overrides), so these tests exercise that one too.
"""

from __future__ import annotations

from typing import Any

from wmr_experiments.study import toml_key as key
from wmr_experiments.study import toml_value as value

__all__ = ["dumps", "key", "value"]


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
