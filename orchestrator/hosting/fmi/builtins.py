"""Named FMUs: where ``fmu = "NAME"`` comes from, and the per-user cache they are built into.

A scenario names an FMU by path or by a short name (``fmu = "wmr"``). Short names are
registered by installed packages under the entry-point group :data:`GROUP`; the engine
knows none of them itself. An entry point's value names an object with two methods::

    inputs() -> list[Path]          the files the FMU is made from (sources, tables)
    build(out_dir: Path) -> Path    build the FMU into out_dir and return its file

Built FMUs live in this user's cache only (:func:`wmr_cosim.hosting.userfiles.cache_root`),
in a folder named after the FMU and the hash of its inputs, beside a record of the
built file's SHA-256. A file is loaded only when its content still has that hash; any
other file there (planted, truncated, edited) is rebuilt first. Nothing is read from,
or written to, the folder the command runs in.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from wmr_cosim.errors import MissingExtra
from wmr_cosim.hosting.userfiles import cache_root, file_mode

__all__ = ["GROUP", "BuiltinError", "builtin_fmu", "is_builtin", "names", "resolve_fmu"]

#: Entry-point group of named FMUs.
GROUP = "wmr_cosim.fmus"

#: The record of a built FMU, beside it in its cache folder.
RECORD = "built.json"


class BuiltinError(RuntimeError):
    """A named FMU that cannot be had: unknown, or its build failed (the message says)."""


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name.lower(): ep for ep in metadata.entry_points(group=GROUP)}


def names() -> tuple[str, ...]:
    """The registered names (lower case, sorted)."""
    return tuple(sorted(_entry_points()))


def is_builtin(target: str) -> bool:
    """Whether ``target`` (a scenario's ``fmu`` value) is a registered name."""
    return target.strip().lower() in _entry_points()


def resolve_fmu(target: str, base_dir: Path) -> Path:
    """Path of the FMU a scenario names.

    Parameters
    ----------
    target : str
        A registered name (built on first use into the cache, see :func:`builtin_fmu`)
        or a path to an ``.fmu`` file.
    base_dir : Path
        Folder a relative path is looked up in first (the scenario's), then the
        working directory.

    Returns
    -------
    Path
        The file (which may not exist: the caller reports that).
    """
    if is_builtin(target):
        return builtin_fmu(target)
    path = Path(target).expanduser()
    if not path.is_absolute():
        candidates = [base_dir / path, Path.cwd() / path]
        path = next((c for c in candidates if c.exists()), candidates[0])
    return path


def _digest(files: list[Path]) -> str:
    h = hashlib.sha256()
    for f in sorted(Path(p) for p in files):
        h.update(f.name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _recorded(folder: Path) -> Path | None:
    """The FMU in ``folder`` if its content has the recorded hash, else None."""
    try:
        record = json.loads((folder / RECORD).read_text(encoding="utf-8"))
        path = folder / str(record["file"])
        if path.parent != folder or path.is_symlink():
            return None
        return path if _sha256(path) == record["sha256"] else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def builtin_fmu(name: str) -> Path:
    """The FMU registered as ``name``, built into the cache when it is not there intact.

    Parameters
    ----------
    name : str
        A registered name, case-insensitive.

    Returns
    -------
    Path
        The ``.fmu`` file in the cache, whose content has the hash recorded when it
        was built.

    Raises
    ------
    BuiltinError
        Unknown name, a registration that cannot be loaded, or a failed build.
    wmr_cosim.errors.MissingExtra
        The builder needs an optional package that is not installed.
    """
    key = name.strip().lower()
    ep = _entry_points().get(key)
    if ep is None:
        raise BuiltinError(f"unknown FMU name {name!r}; the registered names are "
                           f"{', '.join(names()) or 'none'}")
    try:
        builder = ep.load()
        inputs = list(builder.inputs())
    except Exception as exc:
        raise BuiltinError(f"the FMU {key!r} registered by {ep.value} cannot be loaded: "
                           f"{type(exc).__name__}: {exc}") from exc
    home = cache_root() / "fmus"
    home.mkdir(mode=0o700, parents=True, exist_ok=True)
    folder = home / f"{key}-{_digest(inputs)}"
    found = _recorded(folder)
    if found is not None:
        return found
    # One build at a time per name: other processes (test workers, a study's workers)
    # wait here and then find the finished build.
    with open(home / f".{key}.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        found = _recorded(folder)
        if found is not None:
            return found
        return _build(key, builder, home, folder)


def _build(key: str, builder, home: Path, folder: Path) -> Path:
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=home))
    try:
        try:
            built = Path(builder.build(tmp))
        except MissingExtra:
            raise
        except Exception as exc:
            raise BuiltinError(f"building the FMU {key!r} failed: {exc}") from exc
        if built.parent.resolve() != tmp.resolve() or not built.is_file():
            raise BuiltinError(f"the builder of {key!r} returned {built}, not a file in the "
                               f"folder it was given")
        os.chmod(built, file_mode())
        (tmp / RECORD).write_text(json.dumps({"file": built.name, "sha256": _sha256(built)}),
                                  encoding="utf-8")
        if folder.exists() or folder.is_symlink():
            if folder.is_symlink() or not folder.is_dir():
                folder.unlink()
            else:
                shutil.rmtree(folder)
        os.rename(tmp, folder)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp)
    found = _recorded(folder)
    if found is None:
        raise BuiltinError(f"the FMU {key!r} built into {folder} does not match its record")
    return found
