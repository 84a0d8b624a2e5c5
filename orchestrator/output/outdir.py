"""The output folder of a run: where it is, who uses it, and files written safely.

- :func:`default_out_dir` keeps a run inside ``results/``: a scenario ``name`` such as
  ``../../x`` or ``/abs/path`` becomes one safe folder name.
- :class:`OutputLock` makes a folder one run's: a second run on a folder in use is
  refused (exit 2) while the first runs; the lock is held by the system for the owner's
  process, so a lock left by a killed run is simply taken.
- :func:`write_json_atomic` replaces a file in one step (write a temporary file, then
  rename), so a reader never sees half a ``metrics.json``.
- :func:`csv_text` and :func:`markdown_cell` write a text into a CSV cell that a
  spreadsheet shows as text (never runs as a formula) and into a Markdown table's cell.
- :func:`check_output_size` estimates what a run will write and keep before it starts,
  and refuses past its limits (:mod:`wmr_cosim.scenario.limits`: ``WMR_COSIM_MAX_CSV_MB``,
  ``WMR_COSIM_MAX_MEMORY_MB``, which a scenario's ``[limits]`` may lower).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

from wmr_cosim.errors import ScenarioError
from wmr_cosim.hosting.userfiles import file_mode
from wmr_cosim.scenario.limits import LIMITS, effective_mb

__all__ = ["LOCK_NAME", "OutputLock",
           "check_output_size", "csv_read", "csv_text", "default_out_dir", "markdown_cell",
           "prepare_out_dir", "safe_name", "write_json_atomic"]

LOCK_NAME = ".wmr-cosim.lock"
#: Bytes per value in the CSV (17 significant digits, sign, exponent, separator) and in
#: memory (float64, or a pointer for other kinds).
_CSV_BYTES, _MEMORY_BYTES = 24, 8


def safe_name(name: str) -> str:
    """``name`` as one folder name: path separators and other odd characters become
    ``_``, leading dots are dropped (no ``..``, no hidden or absolute paths)."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).lstrip(".")
    return cleaned[:120] or "scenario"


def default_out_dir(scenario_name: str) -> Path:
    """``results/<safe scenario name>`` below the working directory."""
    return Path("results") / safe_name(scenario_name)


class OutputLock:
    """Exclusive use of an output folder by one run (see the module docstring).

    The lock is an advisory ``flock`` on the file :data:`LOCK_NAME` of the folder, which
    also holds the owner's process id (for the message a second run gets). The system
    lets go of it when its process ends however it ends, so a lock file left by a killed
    run is simply taken: no process id is trusted (one may belong to another process by
    now), and two runs cannot both take over the same stale lock.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.held = False
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock, or raise ScenarioError naming the run that holds it."""
        for _ in range(5):
            if self.path.is_symlink() or (self.path.exists() and not self.path.is_file()):
                raise ScenarioError(str(self.path), "", "is not a plain file; a run keeps "
                                    "its lock in a file of this name: remove it or choose "
                                    "another --out")
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0),
                             0o644)
            except OSError as exc:
                raise ScenarioError(str(self.folder), "", "cannot be used as the output "
                                    f"folder ({exc.strerror or exc}); expected a writable "
                                    "folder") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = os.pread(fd, 32, 0).decode(errors="replace").split()
                os.close(fd)
                who = f" (process {owner[0]})" if owner and owner[0].isdigit() else ""
                raise ScenarioError(str(self.folder), "", f"the output folder is in use "
                                    f"by another run{who}; wait for it or choose another "
                                    "--out") from None
            except OSError as exc:
                os.close(fd)
                raise ScenarioError(str(self.folder), "", "cannot lock the output folder "
                                    f"({exc.strerror or exc}); expected a local folder") \
                    from None
            # The file may have been released and removed between the open and the
            # lock; then the lock is on a file no one else will look at: try again.
            try:
                here = os.stat(self.path, follow_symlinks=False)
                mine = os.fstat(fd)
                same = (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino)
            except OSError:
                same = False
            if not same:
                os.close(fd)
                continue
            self._fd = fd
            self.held = True
            try:
                self._record(os.getpid())
            except OSError as exc:  # a full disk
                self.release()
                raise ScenarioError(str(self.path), "", f"cannot be written "
                                    f"({exc.strerror or exc}); expected an output folder "
                                    "with room for the results") from None
            return
        raise ScenarioError(str(self.folder), "", "could not take the output folder's lock")

    def _record(self, pid: int) -> None:
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{pid}\n".encode(), 0)

    def handover(self, pid: int) -> None:
        """Record ``pid`` (a worker process) as the owner of a held lock."""
        if self.held:
            self._record(pid)

    def release(self) -> None:
        """Give the folder back (safe to call twice)."""
        if self.held:
            self.held = False
            try:
                self.path.unlink()
            except OSError:
                pass
            fd, self._fd = self._fd, None
            if fd is not None:
                os.close(fd)


#: Folders whose files are devices or kernel interfaces: never an output folder.
_SYSTEM_FOLDERS = (Path("/dev"), Path("/proc"), Path("/sys"))
_SHM = Path("/dev/shm")


def prepare_out_dir(out: Path) -> bool:
    """Create the output folder if needed and check its result files can be written;
    True when the folder was created here.

    Raises
    ------
    ScenarioError
        When it cannot be created or written, or a result file's name is taken by a
        folder: found before anything ran.
    """
    out = Path(out)
    real = out.resolve()
    system = next((top for top in _SYSTEM_FOLDERS if real == top or top in real.parents),
                  None)
    if system == Path("/dev") and (real == _SHM or _SHM in real.parents):
        system = None  # /dev/shm is a plain memory file system
    if system is not None:
        raise ScenarioError(str(out), "", f"is in {system}, the system's folder of device "
                            "or kernel files; expected a folder for results")
    existed = out.is_dir()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(str(out), "", "cannot be used as the output folder "
                            f"({exc.strerror or exc}); expected a writable folder") from None
    if not out.is_dir():
        raise ScenarioError(str(out), "", "is not a folder; expected an output folder")
    for name in ("signals.csv", "metrics.json"):
        if (out / name).is_symlink():
            raise ScenarioError(str(out / name), "", "is a symbolic link; the run writes a "
                                "file of this name and never through a link: remove it or "
                                "choose another --out")
        if (out / name).is_dir():
            raise ScenarioError(str(out / name), "", "is a folder; the run writes a file of "
                                "this name: remove it or choose another --out")
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ScenarioError(str(out), "", "the output folder is not writable "
                            f"({exc.strerror or exc})") from None
    return not existed


def write_json_atomic(path: Path, data: Any, reserve: int = 0) -> None:
    """Write ``data`` as JSON to ``path``, replacing it in one step.

    Parameters
    ----------
    path : Path
    data : JSON-able
    reserve : int
        Pad the file with blanks to this many bytes (JSON allows them), so that a later
        write of up to that size can overwrite it in place when the disk is full.

    Raises
    ------
    OSError
        With the path in the message (a full disk names the file).
    """
    path = Path(path)
    text = json.dumps(data, indent=2) + "\n"
    text += " " * max(0, reserve - len(text.encode("utf-8")))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, file_mode())  # as a plain open would (mkstemp gives 0600)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except (OSError, UnboundLocalError):
            pass
        if exc.errno == errno.ENOSPC and _overwrite(path, text):
            return
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None


def _overwrite(path: Path, text: str) -> bool:
    """On a full disk: write ``text`` over the file ``path`` in place, padded with
    blanks to its length, when it fits in the blocks the file has (see ``reserve``)."""
    data = text.encode("utf-8")
    try:
        fd = os.open(path, os.O_WRONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return False
    try:
        size = os.fstat(fd).st_size
        if len(data) > size:
            return False
        os.pwrite(fd, data + b" " * (size - len(data)), 0)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def check_output_size(scenario, n_csv_columns: int, n_memory_columns: int | None) -> None:
    """Refuse a run whose estimated output exceeds its limits (:mod:`.limits`).

    Parameters
    ----------
    scenario : Scenario
    n_csv_columns : int
        Columns of ``signals.csv`` (0: no CSV).
    n_memory_columns : int or None
        Columns kept in memory (None: rows not kept).

    Raises
    ------
    ScenarioError
        Naming the estimate, the limit, the key and the environment variable that
        raises it.
    """
    rows = scenario.n_ticks + 1
    if n_csv_columns:
        mb = rows * (n_csv_columns + 1) * _CSV_BYTES / 2**20
        _refuse_above(scenario, "max_csv_mb", mb, f"write about {mb:,.0f} MB of signals.csv "
                      f"({rows:,} rows of {n_csv_columns + 1} columns)",
                      "record fewer signals (record = [...])")
    if n_memory_columns is not None:
        # The rows, and the metrics' samples (three per controller instant, as Python floats).
        mb = (rows * (n_memory_columns + 1) * _MEMORY_BYTES + rows * 3 * 32) / 2**20
        _refuse_above(scenario, "max_memory_mb", mb, f"keep about {mb:,.0f} MB of results "
                      f"in memory ({rows:,} rows of {n_memory_columns + 1} columns)",
                      "record fewer signals")


def _refuse_above(scenario, key: str, mb: float, would: str, fewer: str) -> None:
    """Refuse the run when ``mb`` (its estimate) exceeds limit ``key``."""
    limit = effective_mb(key, scenario.limits)
    if mb > limit:
        raise ScenarioError(scenario.source, f"limits.{key}", f"the run would {would}, more "
                            f"than the limit of {limit:,.0f} MB; shorten the run, {fewer} or "
                            f"raise the limit with the environment variable "
                            f"{LIMITS[key].env}")


# -- text in tables ------------------------------------------------------------------
#: First characters that make a spreadsheet read a CSV cell as a formula (or, with a
#: tab or a carriage return first, that some strip before doing so).
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
#: A number as this project writes one (a spreadsheet reads it as a number).
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|nan)")


def csv_text(text: str) -> str:
    """``text`` as a CSV cell a spreadsheet shows as text: one that starts like a formula
    (``=``, ``+``, ``-``, ``@``, a tab or a carriage return) and is not a number gets a
    ``'`` in front, and so does one that starts with ``'`` (so :func:`csv_read` gives
    every text back as it was)."""
    if text.startswith(_FORMULA_START + ("'",)) and not _NUMBER.fullmatch(text):
        return "'" + text
    return text


def csv_read(cell: str) -> str:
    """The text a :func:`csv_text` cell holds."""
    return cell[1:] if cell.startswith("'") else cell


def markdown_cell(text: str) -> str:
    """``text`` in one cell of a Markdown table: ``|`` escaped, line breaks as spaces."""
    return " ".join(text.replace("\\", "\\\\").replace("|", "\\|").splitlines())
