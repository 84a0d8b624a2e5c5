"""Observers: what the master's rows go to (libcosim's observer model).

At every base step the master hands each observer the whole signal bus once::

    start(signals, kinds, t0)     once, before the first row
    record(n, t, values)          tick n, time t (s), values: one per signal, bus order
    close()                       once; safe to call twice

An observer keeps what it needs and nothing else, so a long run's memory stays flat
unless an observer is asked to keep everything:

- :class:`CsvWriter` streams ``signals.csv``: every row is handed to the operating
  system as soon as it is recorded, so a crash or a SIGKILL of the process loses no
  completed row (the kernel keeps what was written).
- :class:`MemoryRecorder` keeps every row in preallocated arrays (the Python API's
  results), up to a row limit fixed before the run.
- :class:`PlotBuffer` keeps a thinned copy (at most ``max_rows`` rows, evenly spaced)
  for the plots.
- analyses (:mod:`wmr_cosim.output.analyses`) accumulate a domain's metrics.

Results are read from these objects, never from the files they wrote.
"""

from __future__ import annotations

import contextlib
import csv
import io
import operator
import os
import struct
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

__all__ = ["CsvWriter", "MemoryRecorder", "Observer", "PlotBuffer", "picker",
           "read_signals_csv"]

#: Value kinds on the bus; see :mod:`wmr_cosim.master.system`.
KINDS = ("real", "integer", "boolean", "string")


class Observer(Protocol):
    """What the master calls; see the module docstring."""

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        """Called once before the first row with every signal's name and kind."""

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        """Row of tick ``n`` at time ``t`` (s): one value per signal, in bus order."""

    def close(self) -> None:
        """Release files; called once after the last row (and again harmlessly)."""


def _select(signals: Sequence[str], names: Sequence[str] | None) -> list[int]:
    if names is None:
        return list(range(len(signals)))
    index = {s: i for i, s in enumerate(signals)}
    return [index[n] for n in names]


def picker(idx: Sequence[Any]) -> Callable[[Any], tuple]:
    """A function ``values -> (values[i] for i in idx)`` as a tuple (indices into a
    sequence, or keys of a mapping).

    ``operator.itemgetter`` picks the columns in C, a few times faster than a list
    comprehension per row; it returns a bare value for one index, hence the cases.
    """
    if not idx:
        return lambda values: ()
    if len(idx) == 1:
        (i,) = idx
        return lambda values: (values[i],)
    return operator.itemgetter(*idx)


class CsvWriter:
    """Streams ``time`` and the chosen signals to a CSV file, one write per row.

    Parameters
    ----------
    path : Path
        The file (created or truncated).
    columns : sequence of str, optional
        Signals to write, in this order; default every signal.

    Notes
    -----
    Names are quoted as CSV requires, so any FMU variable name (``pos[1,1]``, names
    with quotes or commas) survives. Reals are written with ``repr`` (17 significant
    digits: reading them back gives the very floats recorded), integers as integers,
    booleans as ``1``/``0`` and strings as CSV-quoted text.
    """

    def __init__(self, path: Path | str, columns: Sequence[str] | None = None) -> None:
        self.path = Path(path)
        self.columns = None if columns is None else list(columns)
        self._fd: int | None = None
        self._idx: list[int] = []
        self._format = None
        self.n_rows = 0
        self._size = 0

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        """Create the file and write the header."""
        self._idx = _select(signals, self.columns)
        names = [signals[i] for i in self._idx]
        kinds_sel = [kinds[i] for i in self._idx]
        try:
            # never through a symbolic link planted where the file goes
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC
                               | getattr(os, "O_NOFOLLOW", 0), 0o666)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot write {self.path}: {exc.strerror or exc}") \
                from None
        self._write(_csv_line(["time", *names]))
        take = picker(self._idx)
        if all(k == "real" for k in kinds_sel):
            def fmt(t, values):
                return ",".join([repr(t), *map(repr, take(values))]) + "\n"
        else:
            conv = [_CONVERT[k] for k in kinds_sel]

            def fmt(t, values):
                return ",".join([repr(t), *[c(v) for c, v in zip(conv, take(values))]]) + "\n"
        self._format = fmt

    def _write(self, text: str) -> None:
        data = text.encode("utf-8")
        whole, size = self._size, len(data)
        try:
            while data:
                n = os.write(self._fd, data)
                data = data[n:]
        except OSError as exc:  # a full disk, a removed mount: say which file
            # Keep whole rows only: cut what the failed write left of its row (which
            # also gives its bytes back to a full disk, for metrics.json).
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, whole)
                os.lseek(self._fd, whole, os.SEEK_SET)
            raise OSError(exc.errno, f"cannot write {self.path}: {exc.strerror or exc}") \
                from None
        self._size = whole + size  # bytes of whole rows in the file

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        """Write the row now (one ``write`` system call)."""
        self._write(self._format(t, values))
        self.n_rows += 1

    def close(self) -> None:
        """Close the file."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _csv_line(fields: Sequence[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(fields)
    return buf.getvalue()


def _quote(s: Any) -> str:
    s = str(s)
    if any(c in s for c in ',"\n\r') or s != s.strip():
        return '"' + s.replace('"', '""') + '"'
    return s


_CONVERT = {
    "real": repr,
    "integer": lambda v: str(int(v)),
    "boolean": lambda v: "1" if v else "0",
    "string": _quote,
}


class MemoryRecorder:
    """Keeps every row of the chosen signals in preallocated arrays.

    Parameters
    ----------
    max_rows : int
        Rows the arrays hold (the run's row count, estimated and checked against the
        memory limit before the run); a row beyond it raises ``RuntimeError``.
    columns : sequence of str, optional
        Signals to keep; default every signal.

    Notes
    -----
    Reals are kept as float64, booleans as bool, integers and strings as Python objects
    (integers come out as int64 arrays when every value fits, so an FMI 3 UInt64 above
    2**63 - 1 is kept exactly).

    A row's reals are written into the array's memory by one ``struct`` pack (the same
    float64 values a numpy row assignment stores, at a fraction of its per-call cost).
    """

    def __init__(self, max_rows: int, columns: Sequence[str] | None = None) -> None:
        self.max_rows = int(max_rows)
        self.columns = None if columns is None else list(columns)
        self.n_rows = 0
        self.names: list[str] = []
        self._time = np.zeros(0)
        self._real_idx: list[int] = []
        self._real_names: list[str] = []
        self._real = np.zeros((0, 0))
        self._other: list[tuple[int, np.ndarray]] = []
        self._other_names: list[str] = []
        self._take = picker(())
        self._pack_row = None
        self._time_view = memoryview(self._time)
        self._real_view = memoryview(self._real)

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        """Allocate the arrays."""
        idx = _select(signals, self.columns)
        self.names = [signals[i] for i in idx]
        self._real_idx = [i for i in idx if kinds[i] == "real"]
        self._real_names = [signals[i] for i in self._real_idx]
        self._time = np.empty(self.max_rows)
        self._real = np.empty((self.max_rows, len(self._real_idx)))
        dtypes = {"integer": object, "boolean": bool, "string": object}
        self._other = [(i, np.empty(self.max_rows, dtype=dtypes[kinds[i]]))
                       for i in idx if kinds[i] != "real"]
        self._other_names = [signals[i] for i, _ in self._other]
        self._take = picker(self._real_idx)
        # Packs one row of reals into self._real at a byte offset; native float64, so
        # the bytes are those of the floats themselves.
        self._pack_row = struct.Struct(f"@{len(self._real_idx)}d").pack_into
        self._row_bytes = 8 * len(self._real_idx)
        self._time_view = memoryview(self._time)
        self._real_view = memoryview(self._real)

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        """Store the row."""
        k = self.n_rows
        if k >= self.max_rows:
            raise RuntimeError(f"the in-memory results hold {self.max_rows} rows; the run "
                               "produced more")
        self._time_view[k] = t
        if self._real_idx:
            self._pack_row(self._real_view, k * self._row_bytes, *self._take(values))
        for i, arr in self._other:
            arr[k] = values[i]
        self.n_rows = k + 1

    def close(self) -> None:
        """Nothing to release."""

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(time, {signal: values})``, shapes ``(n_rows,)``, copies of what was kept.

        Integer columns are int64 arrays when every value fits, else object arrays.
        """
        k = self.n_rows
        out: dict[str, np.ndarray] = {}
        for j, name in enumerate(self._real_names):
            out[name] = self._real[:k, j].copy()
        for name, (_, arr) in zip(self._other_names, self._other):
            col = arr[:k].copy()
            if col.dtype == object and len(col) and all(
                    isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                    and -2**63 <= v < 2**63 for v in col):
                col = col.astype(np.int64)
            out[name] = col
        ordered = {name: out[name] for name in self.names}
        return self._time[:k].copy(), ordered


class PlotBuffer:
    """A thinned copy of some numeric signals for plots: at most ``max_rows`` rows.

    When full, every second kept row is dropped and the stride doubles, so the kept
    rows stay evenly spaced over the whole run and memory stays bounded however long
    it is. The first row is always kept.

    Parameters
    ----------
    columns : sequence of str
        Signals to keep (missing ones and strings are ignored; integers and booleans are
        kept as floats).
    max_rows : int
        At most this many rows (>= 2).
    """

    def __init__(self, columns: Sequence[str], max_rows: int = 4096) -> None:
        self.wanted = list(columns)
        self.max_rows = max(2, int(max_rows))
        self.stride = 1
        self.names: list[str] = []
        self._idx: list[int] = []
        self._take = picker(())
        #: Kept rows ``(t, value, ...)``.
        self._rows: list[tuple[float, ...]] = []
        self._seen = 0
        self._last: tuple[float, ...] | None = None

    def start(self, signals: Sequence[str], kinds: Sequence[str], t0: float) -> None:
        """Choose the columns that exist and are numeric."""
        index = {s: i for i, s in enumerate(signals)}
        self.names = [c for c in self.wanted
                      if c in index and kinds[index[c]] in ("real", "integer", "boolean")]
        self._idx = [index[c] for c in self.names]
        self._take = picker(self._idx)

    def record(self, n: int, t: float, values: Sequence[Any]) -> None:
        """Keep the row if it falls on the current stride."""
        row = (t, *self._take(values))
        self._last = row
        if self._seen % self.stride == 0:
            self._rows.append(row)
            if len(self._rows) >= self.max_rows:
                self._rows = self._rows[::2]
                self.stride *= 2
        self._seen += 1

    def close(self) -> None:
        """Nothing to release."""

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(time, {signal: values})`` of the kept rows, the last recorded row included."""
        rows = list(self._rows)
        if self._last is not None and (not rows or rows[-1] is not self._last):
            rows.append(self._last)
        data = np.asarray(rows, dtype=float).reshape(-1, len(self.names) + 1)
        return data[:, 0].copy(), {c: data[:, j + 1].copy() for j, c in enumerate(self.names)}


def read_signals_csv(path: Path | str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a ``signals.csv`` written by :class:`CsvWriter`, also while it is written.

    For users and tools that work on the files; the run itself never reads them.

    Returns
    -------
    time : ndarray, shape (n,)
        Seconds.
    signals : dict of str to ndarray, shape (n,)
        Float arrays for numeric columns (integers and booleans included), object arrays
        of strings for the others.
    """
    path = Path(path)
    with open(path, encoding="utf-8", newline="") as f:
        text = f.read()
    # A file another process is still writing may end in the middle of a row: keep
    # only the complete lines (every written row ends with a line break).
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return np.zeros(0), {}
    header, body = rows[0], rows[1:]
    cols = list(zip(*body)) if body else [() for _ in header]
    out: dict[str, np.ndarray] = {}
    time = np.zeros(0)
    for j, name in enumerate(header):
        raw = cols[j] if j < len(cols) else ()
        try:
            arr = np.array([float(v) for v in raw], dtype=float)
        except ValueError:
            arr = np.array(raw, dtype=object)
        if j == 0:
            time = arr
        else:
            out[name] = arr
    return time, out
