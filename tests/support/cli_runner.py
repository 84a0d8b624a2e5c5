"""Run the command line in tests: in this process through ``wmr_cosim.cli.main.main`` (fast,
capsys sees its output), or as the installed ``wmr-cosim`` command in a child process
(what a user runs: exit status, signals, no traceback).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Run", "command", "run_cli", "run_command", "start_command"]


@dataclass(frozen=True)
class Run:
    """What one ``wmr-cosim run`` left: its exit status and its results folder.

    ``time`` and ``signals`` are those of ``signals.csv``, ``metrics`` is
    ``metrics.json``; each is ``None`` when the run did not write the file.
    """

    code: int
    out: Path
    time: object
    signals: dict | None
    metrics: dict | None


def run_cli(scenario, out: Path, *extra: str, plots: bool = False) -> Run:
    """``wmr-cosim run SCENARIO --out OUT [--no-plots] EXTRA...`` in this process.

    Parameters
    ----------
    scenario : str or Path
        A scenario file or a scenario's name.
    out : Path
        The results folder.
    extra : str
        More command-line arguments (``--set``, ...).
    plots : bool
        Draw the plots (off by default: most tests look only at the numbers).
    """
    from wmr_cosim.cli.main import main
    from wmr_cosim.output.observers import read_signals_csv

    out = Path(out)
    code = main(["run", str(scenario), "--out", str(out),
                 *(() if plots else ("--no-plots",)), *extra])
    csv, metrics = out / "signals.csv", out / "metrics.json"
    t, sig = read_signals_csv(csv) if csv.exists() else (None, None)
    return Run(code, out, t, sig,
               json.loads(metrics.read_text()) if metrics.exists() else None)


def command(*args: str) -> list[str]:
    """The argument vector of the ``wmr-cosim`` command with ``args``: the console script
    installed beside this Python (the one of its environment), else the one on PATH."""
    exe = Path(sys.executable).with_name("wmr-cosim")
    found = str(exe) if exe.exists() else shutil.which("wmr-cosim")
    if found is None:
        raise RuntimeError("the wmr-cosim command is not installed: pip install -e .")
    return [found, *map(str, args)]


def run_command(*args: str, timeout: float = 120.0, **kwargs) -> subprocess.CompletedProcess:
    """Run ``wmr-cosim ARGS...`` in a child process and wait for it (text output captured;
    ``kwargs`` go to :func:`subprocess.run`, e.g. ``cwd``, ``env``)."""
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=timeout,
                          **kwargs)


def start_command(*args: str, **kwargs) -> subprocess.Popen:
    """Start ``wmr-cosim ARGS...`` in a child process (text pipes for stdout and stderr;
    ``kwargs`` go to :class:`subprocess.Popen`), for tests that signal or watch it."""
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen(command(*args), text=True, **kwargs)
