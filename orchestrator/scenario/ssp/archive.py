"""The SSP file: its members, checked once by :mod:`wmr_cosim.safe_zip`, read and
extracted by name; every problem a :class:`ScenarioError` naming ``SSP:member``."""

from __future__ import annotations

import posixpath
import zipfile
from pathlib import Path

from wmr_cosim.errors import ScenarioError
from wmr_cosim.safe_zip import ArchiveError, check_members, extract_member
from wmr_cosim.scenario.ssp.schema import SSD_NAME, parse_xml, validate

__all__ = ["SspArchive"]


class SspArchive:
    """The members of the SSP ``path`` and where they came from, for messages.

    Raises
    ------
    ScenarioError
        When the file is missing, a folder, not a zip archive, or fails the checks of
        :func:`wmr_cosim.safe_zip.check_members` (the same limits as an FMU's).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.label = str(path)
        if path.is_dir():
            raise ScenarioError(self.label, "", "is a folder; expected an SSP archive "
                                f"(a .ssp zip file holding {SSD_NAME})")
        if not path.is_file():
            raise ScenarioError(self.label, "", "no such SSP file")
        try:
            self.zip = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise ScenarioError(self.label, "", f"is not an SSP archive: not a zip file "
                                f"({exc}); expected a .ssp zip holding {SSD_NAME}") from None
        infos = self.zip.infolist()
        try:
            check_members(infos, self.label, "SSP")
        except ArchiveError as exc:
            self.zip.close()
            raise ScenarioError(self.label, "", exc.reason) from None
        self.names = {self._norm(i.filename): i for i in infos if not i.is_dir()}

    @staticmethod
    def _norm(name: str) -> str:
        return posixpath.normpath(name.replace("\\", "/")).lstrip("/")

    def where(self, member: str) -> str:
        """``SSP:member``, the source of a message about ``member``."""
        return f"{self.label}:{member}"

    def has(self, member: str) -> bool:
        """Whether the archive holds ``member`` (a relative name)."""
        return self._norm(member) in self.names

    def read(self, member: str) -> bytes:
        """The bytes of ``member``."""
        return self.zip.read(self.names[self._norm(member)])

    def extract(self, member: str, folder: Path) -> Path:
        """``member`` as a file below ``folder`` (extracted once)."""
        rel = self._norm(member)
        target = folder / rel
        if not target.exists():
            extract_member(self.zip, self.names[rel], target)
        return target

    def parse(self, member: str, kind: str):
        """The root element of the XML ``member``, validated against the schema of
        ``kind`` (``ssd``, ``ssv``, ``ssm``)."""
        where = self.where(member)
        root = parse_xml(self.read(member), where)
        validate(root, kind, where)
        return root
