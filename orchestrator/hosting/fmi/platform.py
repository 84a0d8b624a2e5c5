"""Where an FMU keeps the shared library this machine loads (FMI 2.0 and 3.0 differ)."""

from __future__ import annotations

from fmpy import platform as PLATFORM
from fmpy import platform_tuple as PLATFORM_TUPLE
from fmpy import sharedLibraryExtension

__all__ = ["PLATFORM", "PLATFORM_TUPLE", "binary_folder", "binary_path"]


def binary_folder(fmi_version: str | int) -> str:
    """The ``binaries/`` sub-folder for this machine: ``linux64`` for FMI 1.0/2.0, the
    platform tuple (``x86_64-linux``) for FMI 3.0."""
    return PLATFORM_TUPLE if str(fmi_version).startswith("3") else PLATFORM


def binary_path(fmi_version: str | int, model_identifier: str) -> str:
    """Path inside the FMU archive of the shared library this machine loads, e.g.
    ``binaries/linux64/WMR.so``."""
    return f"binaries/{binary_folder(fmi_version)}/{model_identifier}{sharedLibraryExtension}"
