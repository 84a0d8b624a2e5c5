"""This user's files: the per-user cache folder and the mode a new plain file gets.

Nothing the engine builds (built-in FMUs, native helper libraries) goes into the folder
a command runs in or into a shared temporary folder another user could prepare: it goes
into this user's cache, which only this user may write.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["CACHE_ENV", "CacheError", "cache_root", "file_mode"]

#: Environment variable that names the cache folder instead of the platform's.
CACHE_ENV = "WMR_COSIM_CACHE"


class CacheError(RuntimeError):
    """The cache folder is unusable (another user's, or writable by others)."""


def _platform_cache() -> Path:
    home = Path.home()
    if sys.platform == "darwin":
        return home / "Library" / "Caches" / "wmr-cosim"
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA")
        return (Path(base) if base else home / "AppData" / "Local") / "wmr-cosim" / "Cache"
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base and Path(base).is_absolute() else home / ".cache") / "wmr-cosim"


def cache_root() -> Path:
    """This user's cache folder, created (mode 0700) when missing.

    ``$WMR_COSIM_CACHE`` if set, else the platform's: ``$XDG_CACHE_HOME/wmr-cosim`` or
    ``~/.cache/wmr-cosim`` on Linux, ``~/Library/Caches/wmr-cosim`` on macOS,
    ``%LOCALAPPDATA%\\wmr-cosim\\Cache`` on Windows.

    Raises
    ------
    CacheError
        When the folder belongs to another user or others may write into it: code built
        there is loaded into this process, so nobody else may place files in it.
    """
    env = os.environ.get(CACHE_ENV)
    root = Path(env).expanduser() if env else _platform_cache()
    root = root.absolute()
    root.mkdir(mode=0o700, parents=True, exist_ok=True)
    if hasattr(os, "getuid"):
        st = root.lstat()
        if root.is_symlink():
            st = root.stat()
        if st.st_uid != os.getuid() or st.st_mode & 0o022:
            raise CacheError(
                f"the cache folder {root} belongs to another user or may be written by "
                f"others (mode {st.st_mode & 0o777:o}); it holds code that is loaded into "
                f"this process. Use a folder of your own: set {CACHE_ENV}")
    return root


def file_mode() -> int:
    """The mode a plain new file gets here: 0666 less this process's umask."""
    return 0o666 & ~_umask()


def _umask() -> int:
    """This process's umask: from /proc where Linux gives it (reading it otherwise means
    setting it for a moment, which other threads could see)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
