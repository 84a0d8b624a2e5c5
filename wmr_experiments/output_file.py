"""The file an export writes (``export-fmu -o``, ``export-ssp -o``): checked before
anything is built, written whole or not at all.

Before the export starts, the target is refused (:class:`ScenarioError`, exit 2, nothing
left behind) when it is a folder, something other than a regular file (a device, a
pipe), or one of the export's inputs (its scenario, an FMU it copies, a module it
bundles): the archive would destroy it. The temporary file is created exclusively
(``O_EXCL``, a name nobody can guess) in the target's folder, so a symbolic link planted
at a predictable name is never followed; it becomes the target by one rename when the
archive is complete, and is removed when the export fails. The target gets the mode a
plain new file gets.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from wmr_cosim.errors import ScenarioError
from wmr_cosim.hosting.userfiles import file_mode

__all__ = ["OutputFile"]


class OutputFile:
    """The target ``out`` of an export, and the temporary file it is written to.

    Use as a context manager: write to :attr:`file` (an open binary file), call
    :meth:`commit` when it is complete; leaving the block without it removes the
    temporary file.

    Parameters
    ----------
    out : str or Path
        The file to write.
    inputs : iterable of path
        Files the export reads; ``out`` may not be one of them.
    option : str
        The command-line option that named ``out``, for messages.

    Raises
    ------
    ScenarioError
        When ``out`` cannot be the target (module docstring), or its folder cannot be
        made or written to.
    """

    def __init__(self, out: str | Path, inputs: Iterable[str | Path] = (),
                 option: str = "-o") -> None:
        self.path = Path(out)
        self.option = option
        self._check(inputs)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp",
                                       dir=self.path.parent)
        except OSError as exc:
            raise self._refuse(f"cannot be written ({exc.strerror or exc})") from None
        self.tmp = Path(tmp)
        self.file = os.fdopen(fd, "w+b")
        self.committed = False

    def _refuse(self, why: str) -> ScenarioError:
        return ScenarioError(self.option, "", f"{str(self.path)!r} {why}")

    def _check(self, inputs: Iterable[str | Path]) -> None:
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise self._refuse(f"cannot be written ({exc.strerror or exc})") from None
        if stat.S_ISDIR(st.st_mode) or (stat.S_ISLNK(st.st_mode) and self.path.is_dir()):
            raise self._refuse("is a folder; expected the file to write")
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
            raise self._refuse("is not a regular file; expected the file to write")
        for given in inputs:
            try:
                other = os.stat(given)
            except OSError:
                continue
            if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
                raise self._refuse(f"is an input of this export ({given}); writing the "
                                   "export there would destroy it")

    def commit(self) -> Path:
        """Make the complete temporary file the target; the target's path."""
        self.file.flush()
        os.fchmod(self.file.fileno(), file_mode())  # mkstemp gives 0600
        self.file.close()
        os.replace(self.tmp, self.path)
        self.committed = True
        return self.path

    def discard(self) -> None:
        """Remove the temporary file (the target stays as it was)."""
        self.file.close()
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> OutputFile:
        return self

    def __exit__(self, *exc) -> None:
        if not self.committed:
            self.discard()
