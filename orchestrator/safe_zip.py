"""Untrusted zip archives (FMUs and SSPs): what may be extracted from them, one set of limits.

An FMU or an SSP from someone else is untrusted input. Before anything of it is
extracted, :func:`check_members` refuses an archive

- with a member that could land outside the extraction folder (an absolute path, ``..``,
  a drive letter, a backslash, a NUL character: "zip slip");
- with a member that is a symbolic link (extracted, it could point anywhere);
- with more members than :data:`MAX_MEMBERS` (a small archive of many empty files fills
  the file system's inodes and takes minutes to unpack), raised by the environment
  variable :data:`MEMBERS_ENV`;
- whose members' total uncompressed size is over :data:`DEFAULT_EXTRACT_LIMIT_MB`
  (a small archive that expands to gigabytes, a "zip bomb"), raised by the environment
  variable :data:`LIMIT_ENV`. Reading a member never gives more bytes than its declared
  size (:mod:`zipfile` stops there and checks the CRC), so the declared sizes bound what
  is written.

The same limits hold for both kinds of archive: an SSP's members, the FMUs it holds
included, count against the one extraction limit, and each FMU against it again when it
is extracted to run.
"""

from __future__ import annotations

import os
import shutil
import stat
import zipfile
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

__all__ = ["ArchiveError", "DEFAULT_EXTRACT_LIMIT_MB", "LIMIT_ENV", "MAX_MEMBERS",
           "MEMBERS_ENV", "check_members", "extract_limit_bytes", "extract_member",
           "whole_from_env",
           "max_members", "open_zip", "unsafe_name"]

#: Largest total uncompressed size of an archive's members (MB) unless overridden.
DEFAULT_EXTRACT_LIMIT_MB = 1024.0
#: Environment variable that overrides :data:`DEFAULT_EXTRACT_LIMIT_MB` (MB).
LIMIT_ENV = "WMR_COSIM_MAX_FMU_MB"
#: Most members an archive may have unless overridden.
MAX_MEMBERS = 50_000
#: Environment variable that overrides :data:`MAX_MEMBERS`.
MEMBERS_ENV = "WMR_COSIM_MAX_FMU_MEMBERS"


class ArchiveError(ValueError):
    """The file is not a usable archive; the message says why.

    Parameters
    ----------
    message : str
        The whole message, naming the file.
    reason : str, optional
        The message without the file's name (default: the message), for a caller that
        names the file its own way.
    """

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        self.reason = message if reason is None else reason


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
    """The most members an archive may have: :data:`MEMBERS_ENV`, else :data:`MAX_MEMBERS`.

    Raises
    ------
    ArchiveError
        When the environment variable is not a positive whole number.
    """
    return whole_from_env(MEMBERS_ENV, MAX_MEMBERS, "members")


def whole_from_env(env: str, default: int, what: str) -> int:
    """A count the user sets in the environment variable ``env`` (``default`` when unset).

    Raises
    ------
    ArchiveError
        When the variable is not a whole number > 0 (the message names it and ``what``
        it counts).
    """
    raw = os.environ.get(env)
    if raw is None:
        return default
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value <= 0:
        raise ArchiveError(f"{env}={raw!r}: expected a whole number of {what} > 0")
    return value


def unsafe_name(name: str) -> str | None:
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


def _is_link(info: zipfile.ZipInfo) -> bool:
    # Unix permissions live in the high 16 bits of external_attr (as zip -y writes them).
    return stat.S_ISLNK(info.external_attr >> 16)


def open_zip(path: Path, what: str) -> zipfile.ZipFile:
    """``path`` opened as a zip archive of kind ``what`` (``"FMU"``, ``"SSP"``).

    Raises
    ------
    ArchiveError
        When it does not exist, is a folder or is not a zip archive.
    """
    where = str(path)
    if not path.exists():
        raise ArchiveError(f"{where!r}: no such {what} file")
    if path.is_dir():
        raise ArchiveError(f"{where!r} is a folder; expected an {what} file (a zip archive)")
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise ArchiveError(f"{where!r} is not an {what}: not a zip archive ({exc})") \
            from None


def check_members(infos: Iterable[zipfile.ZipInfo], where: str, what: str,
                  limit_bytes: int | None = None, note: str = "") -> None:
    """Refuse the archive ``where`` of kind ``what`` unless its members are safe to
    extract (module docstring).

    Parameters
    ----------
    infos : iterable of zipfile.ZipInfo
        The archive's members.
    where : str
        The archive's name, for messages.
    what : str
        ``"FMU"`` or ``"SSP"``, for messages.
    limit_bytes : int, optional
        Largest total uncompressed size (bytes); default :func:`extract_limit_bytes`.
    note : str
        Said after the message on the size limit (who else may change it).

    Raises
    ------
    ArchiveError
        Naming the archive, the member and what is wrong.
    """
    def refuse(reason: str) -> ArchiveError:
        return ArchiveError(f"{where!r}: {reason}", reason)

    infos = list(infos)
    limit = extract_limit_bytes() if limit_bytes is None else int(limit_bytes)
    most = max_members()
    if len(infos) > most:
        raise refuse(f"{len(infos)} members, more than the limit of {most}; raise it with "
                     f"the environment variable {MEMBERS_ENV} if you trust this {what}")
    for info in infos:
        why = unsafe_name(info.filename)
        if why is None and _is_link(info):
            why = "is a symbolic link"
        if why is not None:
            raise refuse(f"the member {info.filename!r} {why}; an {what}'s members must "
                         "stay inside the folder it is extracted to")
    total = sum(i.file_size for i in infos)
    if total > limit:
        raise refuse(f"expands to {total / 2**20:.1f} MB, more than the limit of "
                     f"{limit / 2**20:.1f} MB; raise it with the environment variable "
                     f"{LIMIT_ENV} if you trust this {what}{note}")


def extract_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, target: Path) -> None:
    """Write member ``info`` of ``zf`` (checked with :func:`check_members`) to ``target``,
    a new file (an existing file or link there is refused, not followed)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0),
                 0o666)
    with zf.open(info) as src, os.fdopen(fd, "wb") as dst:
        shutil.copyfileobj(src, dst)
