"""What an exported archive says about the machine that wrote it."""

from __future__ import annotations

import io
import sys
import zipfile
from pathlib import Path

__all__ = ["machine_paths", "members_naming"]


def machine_paths(*more: Path) -> list[str]:
    """Paths of this machine an export must not carry: the repository, the Python
    installation (site-packages) and ``more`` (a test's folders)."""
    repo = Path(__file__).resolve().parents[2]
    return sorted({str(repo), sys.prefix, *(str(Path(p).resolve()) for p in more),
                   *(str(p) for p in more)})


def members_naming(archive: Path | bytes, needles: list[str], prefix: str = "") -> list[str]:
    """``member: needle`` for each member of the zip ``archive`` (and of the zip archives
    inside it, as ``outer/inner``) whose bytes contain one of ``needles``."""
    data = archive if isinstance(archive, bytes) else Path(archive).read_bytes()
    found = []
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        for info in zf.infolist():
            body = zf.read(info)
            name = prefix + info.filename
            if body[:4] == b"PK\x03\x04":
                found += members_naming(body, needles, name + "/")
            found += [f"{name}: {n}" for n in needles if n.encode() in body]
    return found
