"""The C toolchain: which compiler builds native code here, and one-file helper libraries.

The engine's batch stepper and shared-memory loop (``orchestrator/fmi``), the built-in
FMUs of installed packages and their native kernels are all C compiled on the user's
machine; this module is the one place that says which compiler that is and how a
one-file helper library is built and cached. It holds no engine state, so any package
may use it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from wmr_cosim.hosting.userfiles import cache_root

__all__ = ["NoCompiler", "compile_library", "find_compiler"]


class NoCompiler(RuntimeError):
    """No C compiler on this machine (the message says where it looked)."""


def find_compiler() -> str:
    """The C compiler: ``$CC`` if set, else ``cc`` or ``gcc`` from ``PATH``.

    Returns
    -------
    str
        The command (``$CC`` may carry flags, e.g. ``"gcc -m64"``).

    Raises
    ------
    NoCompiler
        When ``$CC`` names a program that is not on ``PATH``, or there is no compiler.
    """
    env_cc = os.environ.get("CC")
    if env_cc:
        # CC may carry flags ("gcc -m64"); only the program itself must exist.
        prog = env_cc.split()[0]
        if shutil.which(prog) is None:
            raise NoCompiler(f"the C compiler CC={env_cc!r} was not found on PATH")
        return env_cc
    for name in ("cc", "gcc"):
        if shutil.which(name):
            return name
    raise NoCompiler(
        "no C compiler found (tried $CC, cc, gcc); native code is compiled from C here. "
        "Install one, e.g. `apt-get install gcc`, or set CC to your compiler."
    )


def compile_library(source: Path) -> Path:
    """The shared library built from the C file ``source``, compiled on first use.

    The library is cached in this user's cache folder (``native/`` below
    :func:`wmr_cosim.hosting.userfiles.cache_root`) under the source's name and hash, so that
    a changed source is rebuilt and an unchanged one is compiled once per machine.

    Parameters
    ----------
    source : Path
        The C file (one translation unit, C99, linked with ``-lm``).

    Returns
    -------
    Path
        The compiled library.

    Raises
    ------
    NoCompiler
        When there is no C compiler.
    subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError
        When compiling fails.
    """
    source = Path(source)
    digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
    cache = cache_root() / "native"
    cache.mkdir(mode=0o700, exist_ok=True)
    lib_path = cache / f"{source.stem}-{digest}.so"
    if not lib_path.exists():
        cc = find_compiler()
        fd, tmp = tempfile.mkstemp(prefix=f".{source.stem}-", suffix=".so", dir=cache)
        os.close(fd)
        try:
            subprocess.run([*cc.split(), "-std=c99", "-O2", "-fPIC", "-shared", str(source),
                            "-o", tmp, "-lm"], check=True, capture_output=True, timeout=120)
            os.replace(tmp, lib_path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return lib_path
