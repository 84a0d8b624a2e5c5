"""The FMU file: checks of the zip archive and extraction, once per file.

An FMU from someone else is untrusted input. Before anything is extracted, the archive
is checked: it must be a zip file with a ``modelDescription.xml`` at its top level, no
member may leave the extraction folder (absolute paths, ``..``, drive letters,
backslashes), and the members' total uncompressed size must stay under a limit
(:data:`DEFAULT_EXTRACT_LIMIT_MB`, overridable by the environment variable
``WMR_COSIM_MAX_FMU_MB`` or the scenario's ``[limits] fmu_extract_mb``), so that a small
archive that expands to gigabytes (a "zip bomb") is refused instead of filling the disk.
Its number of members is bounded the same way (:data:`MAX_MEMBERS`, overridable by
``WMR_COSIM_MAX_FMU_MEMBERS``): a small archive of many empty files would otherwise
fill the file system's inodes and take minutes to unpack.

:func:`extract` unpacks each file once per process and hands the same folder to every
instance (the folders live until the process ends; the least recently used ones beyond
:data:`CACHE_SIZE` are removed when no instance uses them). They live in one folder per
process, named after its id (:func:`cache_roots`), which :func:`cleanup` removes at exit
and which another process can remove after this one was killed.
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
from pathlib import Path, PurePosixPath

__all__ = ["ArchiveError", "DEFAULT_EXTRACT_LIMIT_MB", "Extraction", "MAX_MEMBERS",
           "cache_roots", "check_archive", "cleanup", "extract", "extract_limit_bytes",
           "release"]

#: Largest total uncompressed size of an FMU's members (MB) unless overridden.
DEFAULT_EXTRACT_LIMIT_MB = 1024.0
#: Environment variable that overrides :data:`DEFAULT_EXTRACT_LIMIT_MB` (MB).
LIMIT_ENV = "WMR_COSIM_MAX_FMU_MB"
#: Most members an FMU archive may have unless overridden.
MAX_MEMBERS = 50_000
#: Environment variable that overrides :data:`MAX_MEMBERS`.
MEMBERS_ENV = "WMR_COSIM_MAX_FMU_MEMBERS"
#: Extracted FMUs kept for reuse while unused.
CACHE_SIZE = 32
#: The start of the name of each process's folder of extractions (then ``PID-``).
ROOT_PREFIX = "wmr-cosim-fmus-"


class ArchiveError(ValueError):
    """The file is not a usable FMU archive; the message says why."""


def extract_limit_bytes(limit_mb: float | None = None) -> int:
    """The extraction limit in bytes: ``limit_mb``, else the environment's, else the default.

    Raises
    ------
    ArchiveError
        When the environment variable is not a positive number.
    """
    if limit_mb is None:
        raw = os.environ.get(LIMIT_ENV)
        if raw is None:
            limit_mb = DEFAULT_EXTRACT_LIMIT_MB
        else:
            try:
                limit_mb = float(raw)
            except ValueError:
                raise ArchiveError(f"{LIMIT_ENV}={raw!r} is not a number of megabytes") \
                    from None
            if not limit_mb > 0:
                raise ArchiveError(f"{LIMIT_ENV}={raw!r} must be > 0 (MB)")
    return int(limit_mb * 1024 * 1024)


def max_members() -> int:
    """The most members an archive may have: :data:`MEMBERS_ENV`, else
    :data:`MAX_MEMBERS`.

    Raises
    ------
    ArchiveError
        When the environment variable is not a positive whole number.
    """
    raw = os.environ.get(MEMBERS_ENV)
    if raw is None:
        return MAX_MEMBERS
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value <= 0:
        raise ArchiveError(f"{MEMBERS_ENV}={raw!r}: expected a whole number of members > 0")
    return value


def _unsafe(name: str) -> str | None:
    """Why the member name ``name`` could leave the extraction folder, or None."""
    if "\\" in name:
        return "contains a backslash"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "is an absolute path"
    if ".." in PurePosixPath(name).parts:
        return "contains '..'"
    if "\x00" in name:
        return "contains a NUL character"
    return None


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
    if not path.exists():
        raise ArchiveError(f"{where!r}: no such FMU file")
    if path.is_dir():
        raise ArchiveError(f"{where!r} is a folder; expected an .fmu file (an FMU is a zip "
                           "archive: zip an extracted FMU's contents)")
    if not zipfile.is_zipfile(path):
        raise ArchiveError(f"{where!r} is not an FMU (not a zip archive)")
    limit = extract_limit_bytes() if limit_bytes is None else int(limit_bytes)
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise ArchiveError(f"{where!r}: cannot read the zip archive ({exc})") from None
    names = [i.filename for i in infos]
    most = max_members()
    if len(names) > most:
        raise ArchiveError(f"{where!r} has {len(names)} members, more than the limit of "
                           f"{most}; raise it with the environment variable {MEMBERS_ENV} "
                           "if you trust this FMU")
    if "modelDescription.xml" not in names:
        raise ArchiveError(f"{where!r} is not an FMU (no modelDescription.xml at the top "
                           "level of the archive)")
    for name in names:
        why = _unsafe(name)
        if why is not None:
            raise ArchiveError(f"{where!r}: the member {name!r} {why}; an FMU's members "
                               "must stay inside the folder it is extracted to")
    total = sum(i.file_size for i in infos)
    if total > limit:
        raise ArchiveError(
            f"{where!r} expands to {total / 2**20:.1f} MB, more than the limit of "
            f"{limit / 2**20:.1f} MB; raise it with [limits] fmu_extract_mb in the scenario "
            f"or the environment variable {LIMIT_ENV} if you trust this FMU")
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


def _cache_root() -> Path:
    global _root
    if _root is None:
        _root = Path(tempfile.mkdtemp(prefix=f"{ROOT_PREFIX}{os.getpid()}-"))
        atexit.register(cleanup)
    return _root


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
