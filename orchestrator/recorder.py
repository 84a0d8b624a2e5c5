"""Recording: one row of every recorded signal per base step, in memory and/or to CSV.

The CSV is written as the run goes (flushed every ``flush_every`` rows), so a long run
can be watched while it runs and a failure loses at most the rows not yet flushed,
which :meth:`Recorder.close` still writes. Values are written with 17 significant
digits, so reading the CSV back gives the very floats that were recorded.
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np

__all__ = ["Recorder", "read_signals_csv"]


class Recorder:
    """Collects rows ``[time, signal...]``.

    Parameters
    ----------
    columns : list of str
        Signal names (``component.variable``), without ``time``.
    csv_path : Path, optional
        Where to stream ``signals.csv``; None records in memory only.
    keep : bool
        Keep rows in memory (for the Python API). A long CLI run sets False so that
        memory stays flat; the results are then read back from the CSV.
    flush_every : int
        Rows between flushes of the CSV file.
    """

    def __init__(self, columns: list[str], csv_path: Path | None = None, keep: bool = True,
                 flush_every: int = 500) -> None:
        self.columns = list(columns)
        self.keep = keep
        self._rows: list[list[float]] = []
        self._pending: list[list[float]] = []
        self.flush_every = max(1, int(flush_every))
        self.n_rows = 0
        self.csv_path = Path(csv_path) if csv_path is not None else None
        self._file = None
        if self.csv_path is not None:
            self.csv_path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.csv_path, "w", newline="", encoding="utf-8")  # noqa: SIM115
            self._writer = csv.writer(self._file)
            self._writer.writerow(["time", *self.columns])
            self._file.flush()

    def record(self, t: float, values: list[float]) -> None:
        """Append the row for time ``t`` (s); ``values`` in the order of ``columns``."""
        row = [t, *values]
        self.n_rows += 1
        if self.keep:
            self._rows.append(row)
        if self._file is not None:
            self._pending.append(row)
            if len(self._pending) >= self.flush_every:
                self.flush()

    def flush(self) -> None:
        """Write the pending rows to the CSV file."""
        if self._file is None or not self._pending:
            return
        self._writer.writerows([[repr(float(x)) for x in row] for row in self._pending])
        self._pending.clear()
        self._file.flush()

    def close(self) -> None:
        """Flush and close the CSV file (safe to call twice)."""
        if self._file is not None:
            self.flush()
            self._file.close()
            self._file = None

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(time, {signal: values})`` as numpy arrays, shape ``(n_rows,)`` each.

        From memory when rows are kept, otherwise read back from the CSV.
        """
        if self.keep:
            data = np.asarray(self._rows, dtype=float).reshape(-1, len(self.columns) + 1)
            return data[:, 0].copy(), {c: data[:, i + 1].copy()
                                       for i, c in enumerate(self.columns)}
        if self.csv_path is None:
            raise RuntimeError("recorder keeps no rows and writes no CSV: nothing to return")
        self.flush()
        return read_signals_csv(self.csv_path)


def read_signals_csv(path: Path | str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a ``signals.csv`` written by :class:`Recorder`, also while it is being written.

    Returns
    -------
    time : ndarray, shape (n,)
        Seconds.
    signals : dict of str to ndarray, shape (n,)
    """
    path = Path(path)
    with open(path, encoding="utf-8", newline="") as f:
        header = f.readline().strip().split(",")
        # A file another process is still writing may end in the middle of a row: read
        # only the complete lines (every written row ends with a line break).
        complete = (line for line in f if line.endswith("\n"))
        with warnings.catch_warnings():  # a run that failed at once has no rows
            warnings.filterwarnings("ignore", "loadtxt: input contained no data")
            data = np.loadtxt(complete, delimiter=",", ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(header)))
    return data[:, 0], {c: data[:, i] for i, c in enumerate(header) if i > 0}
