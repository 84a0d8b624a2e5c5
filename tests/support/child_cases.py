"""Run test cases each in its own child process, all at once.

A case that crashes the FMU (a segfault) then fails that case alone, not the suite. The
cases are forked from one Python process that has imported FMPy once (a case server),
instead of each starting an interpreter and importing FMPy again: a fork costs a small
part of that, and each case still runs alone, as ``python -c CODE FMU CASE`` would run
it (``sys.argv``, its own stdout and stderr, ``SystemExit``, exit handlers, exit status).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

# The case server: reads {"code", "fmu", "cases", "folder", "timeout", "preload"} on
# stdin, forks one child per case and prints {case: [exit status, stdout, stderr]}.
_SERVER = textwrap.dedent(r'''
    import atexit, builtins, importlib, json, os, signal, sys, time, traceback
    job = json.loads(sys.stdin.read())
    for name in job["preload"]:
        importlib.import_module(name)
    code = compile(job["code"], "<string>", "exec")
    children = {}
    for i, case in enumerate(job["cases"]):
        out = os.path.join(job["folder"], f"{i}.out")
        err = os.path.join(job["folder"], f"{i}.err")
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            status = 0
            try:
                for fd, path in ((1, out), (2, err)):
                    f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                    os.dup2(f, fd)
                    os.close(f)
                sys.argv = ["-c", job["fmu"], case]
                exec(code, {"__name__": "__main__", "__builtins__": builtins})
            except SystemExit as exc:
                c = exc.code
                status = c if isinstance(c, int) else (0 if c is None else 1)
                if not isinstance(c, int) and c is not None:
                    print(c, file=sys.stderr)
            except BaseException:
                traceback.print_exc()
                status = 1
            try:
                atexit._run_exitfuncs()
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(status & 0xFF)
        children[pid] = (case, out, err)
    deadline = time.monotonic() + job["timeout"]
    done = {}
    while children:
        pid, status = os.waitpid(-1, os.WNOHANG)
        if pid == 0:
            if time.monotonic() > deadline:
                for p in children:
                    os.kill(p, signal.SIGKILL)
                deadline = float("inf")
            time.sleep(0.01)
            continue
        if pid not in children:
            continue
        case, out, err = children.pop(pid)
        with open(out, errors="replace") as fo, open(err, errors="replace") as fe:
            done[case] = [os.waitstatus_to_exitcode(status), fo.read(), fe.read()]
    print(json.dumps(done))
''')

#: Modules the case server imports before it forks (what the cases' code imports first).
PRELOAD = ("fmpy", "fmpy.fmi1", "fmpy.fmi2", "fmpy.fmi3")


def run_cases(child_code: str, fmu: Path, cases: Iterable[str], timeout: float = 60.0,
              preload: Iterable[str] = PRELOAD) -> dict[str, tuple[int, str, str]]:
    """Run ``child_code`` for every case at once, each as ``python -c child_code FMU CASE``
    would, in a process forked from one that has imported ``preload``.

    Parameters
    ----------
    child_code : str
        Python source; it finds the FMU and the case in ``sys.argv[1:]``.
    fmu : Path
        The FMU file, ``sys.argv[1]``.
    cases : iterable of str
        The case names, ``sys.argv[2]`` of each child.
    timeout : float
        Seconds after which the children still running are killed (they are reported
        with their exit status, -9).
    preload : iterable of str
        Modules imported once before the children are forked.

    Returns
    -------
    dict
        ``case -> (exit status, stdout, stderr)``; the exit status is negative for a
        child ended by a signal (``-11``: a segfault), as :mod:`subprocess` gives it.
    """
    import tempfile

    cases = list(cases)
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1"}  # no BLAS threads in a process that forks
    with tempfile.TemporaryDirectory(prefix="child-cases-") as folder:
        job = {"code": child_code, "fmu": str(fmu), "cases": cases, "folder": folder,
               "timeout": timeout, "preload": list(preload)}
        proc = subprocess.run([sys.executable, "-c", _SERVER], input=json.dumps(job),
                              capture_output=True, text=True, env=env, timeout=timeout + 60)
    if proc.returncode != 0:
        raise RuntimeError(f"the case server failed ({proc.returncode}): {proc.stderr}")
    done = json.loads(proc.stdout.strip().splitlines()[-1])
    return {case: tuple(done[case]) for case in cases}
