"""The FMU file: checks of the zip archive and extraction, once per file.

An FMU from someone else is untrusted input. Before anything is extracted, the archive
is checked: it must be a zip file with a ``modelDescription.xml`` at its top level, and
the checks of :mod:`wmr_cosim.safe_zip` must pass (no member may leave the
extraction folder or be a symbolic link; the number of members and their total
uncompressed size are bounded by limits that the environment variables
``WMR_COSIM_MAX_FMU_MEMBERS`` and ``WMR_COSIM_MAX_FMU_MB`` raise; a scenario's
``[limits] fmu_extract_mb`` may only lower the size limit of its FMUs, see
:mod:`wmr_cosim.scenario.limits`).

:func:`extract` unpacks each file once per process and hands the same folder to every
instance (the folders live until the process ends; the least recently used ones beyond
:data:`CACHE_SIZE` are removed when no instance uses them). They live in one folder per
process, named after its id (:func:`cache_roots`), which :func:`cleanup` removes at exit
and which another process can remove after this one was killed. Other extractions of
the run (an SSP's FMUs) take folders there too (:func:`scratch_folder`), so they go
the same way. A forked child starts a folder of its own: the parent's stays the
parent's.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import threading
import zipfile
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

from wmr_cosim.safe_zip import (
    DEFAULT_EXTRACT_LIMIT_MB,
    LIMIT_ENV,
    MAX_MEMBERS,
    MEMBERS_ENV,
    ArchiveError,
    check_members,
    extract_limit_bytes,
    open_zip,
)

__all__ = ["ArchiveError", "DEFAULT_EXTRACT_LIMIT_MB", "Extraction", "LIMIT_ENV",
           "MAX_MEMBERS", "MEMBERS_ENV", "cache_roots", "check_archive", "cleanup",
           "extract", "extract_limit_bytes", "release", "scratch_folder"]

#: Extracted FMUs kept for reuse while unused.
CACHE_SIZE = 32
#: The start of the name of each process's folder of extractions (then ``PID-``).
ROOT_PREFIX = "wmr-cosim-fmus-"


def check_archive(path: Path, limit_bytes: int | None = None) -> list[str]:
    """Check the archive and return its member names.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.
    limit_bytes : int, optional
        Largest total uncompressed size (bytes); default :func:`extract_limit_bytes`.

    Raises
    ------
    ArchiveError
        Naming the file and what is wrong.
    """
    path = Path(path)
    where = str(path)
    if path.is_dir():
        raise ArchiveError(f"{where!r} is a folder; expected an .fmu file (an FMU is a zip "
                           "archive: zip an extracted FMU's contents)")
    with open_zip(path, "FMU") as z:
        infos = z.infolist()
    check_members(infos, where, "FMU", limit_bytes,
                  note=" (a scenario's [limits] fmu_extract_mb may only lower it)")
    names = [i.filename for i in infos]
    if "modelDescription.xml" not in names:
        raise ArchiveError(f"{where!r} is not an FMU (no modelDescription.xml at the top "
                           "level of the archive)")
    return names


@dataclass
class Extraction:
    """An extracted FMU shared by its instances."""

    folder: Path
    users: int = 0
    checked: set = field(default_factory=set)  #: limits the archive was checked against


_lock = threading.Lock()
_cache: OrderedDict[tuple, Extraction] = OrderedDict()
_root: Path | None = None
_registered = False


def _cache_root() -> Path:
    global _root, _registered
    if _root is None:
        _root = Path(tempfile.mkdtemp(prefix=f"{ROOT_PREFIX}{os.getpid()}-"))
        if not _registered:  # a forked child has its parent's registration already
            atexit.register(cleanup)
            _registered = True
    return _root


def _forget_after_fork() -> None:
    """In a forked child: the parent's folder and extractions are not this process's."""
    global _lock, _root
    _lock = threading.Lock()  # another thread may have held it when the fork came
    _root = None
    _cache.clear()


os.register_at_fork(after_in_child=_forget_after_fork)


def scratch_folder(prefix: str) -> Path:
    """A new folder in this process's folder of extractions, removed with it."""
    with _lock:
        root = _cache_root()
    return Path(tempfile.mkdtemp(prefix=prefix, dir=root))


def cleanup() -> None:
    """Remove this process's extractions (at exit, and before an ``os._exit``)."""
    global _root
    with _lock:
        root, _root = _root, None
        _cache.clear()
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)


def cache_roots(pid: int) -> list[Path]:
    """The folders of extractions of process ``pid`` (to remove once it was killed)."""
    return sorted(Path(tempfile.gettempdir()).glob(f"{ROOT_PREFIX}{int(pid)}-*"))


def extract(path: Path, limit_bytes: int | None = None) -> Extraction:
    """Extract ``path`` (or reuse its extraction) and count one more user.

    Call :func:`release` with the result when the instance is freed. The check of
    :func:`check_archive` runs first; the extraction is keyed by the file's resolved
    path, size and modification time, so a rebuilt FMU is extracted anew.

    Raises
    ------
    ArchiveError
    """
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        st = None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns) if st is not None else None
    with _lock:
        found = _cache.get(key)
        if found is not None and found.folder.is_dir() and limit_bytes in found.checked:
            _cache.move_to_end(key)
            found.users += 1
            return found
    check_archive(path, limit_bytes)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    with _lock:
        found = _cache.get(key)
        if found is not None and found.folder.is_dir():
            _cache.move_to_end(key)
            found.users += 1
            found.checked.add(limit_bytes)
            return found
        folder = Path(tempfile.mkdtemp(prefix=f"{path.stem[:40]}-", dir=_cache_root()))
        try:
            with zipfile.ZipFile(path) as z:
                z.extractall(folder)
        except (OSError, zipfile.BadZipFile) as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise ArchiveError(f"{str(path)!r}: extracting failed ({exc})") from None
        entry = Extraction(folder, users=1, checked={limit_bytes})
        _cache[key] = entry
        _evict()
        return entry


def release(entry: Extraction) -> None:
    """One user fewer; unused extractions beyond :data:`CACHE_SIZE` are removed."""
    with _lock:
        entry.users = max(0, entry.users - 1)
        _evict()


def _evict() -> None:
    unused = [k for k, e in _cache.items() if e.users == 0]
    while len(_cache) > CACHE_SIZE and unused:
        k = unused.pop(0)
        shutil.rmtree(_cache.pop(k).folder, ignore_errors=True)
