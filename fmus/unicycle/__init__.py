"""The ``Unicycle`` plant FMU, written with PythonFMU (see :mod:`wmr_fmus.unicycle.build`).

``build(out_dir)`` packs ``unicycle.py`` into ``out_dir / "Unicycle.fmu"``. Importing
this package does not import PythonFMU; only :func:`build` needs it.
"""

from __future__ import annotations

from wmr_fmus.unicycle.build import FMU_NAME, build

__all__ = ["FMU_NAME", "build"]
