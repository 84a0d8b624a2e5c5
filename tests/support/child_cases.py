"""Run test cases each in its own child Python process, all at once.

A case that crashes the FMU (a segfault) then fails that case alone, not the suite.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def run_cases(child_code: str, fmu: Path, cases: Iterable[str],
              timeout: float = 60.0) -> dict[str, tuple[int, str, str]]:
    """Start ``python -c child_code FMU CASE`` for every case in parallel.

    Returns
    -------
    dict
        ``case -> (exit status, stdout, stderr)``; a child that outlives ``timeout``
        seconds is killed and reported with its exit status.
    """
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs = {
        case: subprocess.Popen([sys.executable, "-c", child_code, str(fmu), case],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=env)
        for case in cases
    }
    out = {}
    for case, p in procs.items():
        try:
            stdout, stderr = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            stdout, stderr = p.communicate()
        out[case] = (p.returncode, stdout, stderr)
    return out
