"""``wmr-cosim validate FMU``: is this an FMU that ``wmr-cosim run`` will run?

The checks are those of the master itself, in order, stopping at the first group that
fails:

1. the archive and the model description (:func:`wmr_cosim.hosting.fmi.description.read_fmu`:
   a safe zip of bounded size, a readable description, model identifiers that are C
   identifiers), then FMPy's validation of the description (schema, names, structure);
2. an interface the master runs, a binary for this platform, variables the master can
   exchange (what the FMU adapter refuses at check time);
3. a smoke run of the FMU alone through the same adapter and master as ``run``
   (:data:`SMOKE_TIME` seconds, or its ``DefaultExperiment``), in a child process: the
   FMU's native code never runs in this process, so a library constructor, a crash, an
   ``exit()`` or a hang costs the child only and is reported with the signal or status.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

__all__ = ["SMOKE_TIME", "SMOKE_TIMEOUT", "main_validate", "validate_fmu_file"]

#: Length of the smoke run (s) when the FMU gives no DefaultExperiment stop time.
SMOKE_TIME = 1.0
#: Wall-clock limit of the smoke run (s).
SMOKE_TIMEOUT = 60.0

_CHILD = r"""
import json, sys
from wmr_cosim.cli.validate import _smoke
print("\n" + json.dumps(_smoke(sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3]))))
"""


def _smoke(path: str, seconds: float, parameters: dict | None = None) -> dict:
    """Run the FMU alone through the master (in the child process)."""
    from wmr_cosim.errors import ScenarioError
    from wmr_cosim.hosting.fmi.description import read_fmu
    from wmr_cosim.scenario.schema import parse_scenario
    from wmr_cosim.simulation import Simulation

    de = read_fmu(path).default_experiment()
    start = de.get("start", 0.0)
    stop = min(de.get("stop", start + seconds), start + seconds)
    step = de.get("step") or (stop - start) / 100
    n = max(1, round((stop - start) / step))
    data = {"name": "validate", "simulation": {"start_time": start, "stop_time": start + n * step,
                                                "base_step": step},
            "components": {"fmu": {"fmu": str(Path(path).resolve()), "step": step,
                                   "parameters": dict(parameters or {})}}}
    try:
        sim = Simulation(parse_scenario(data, str(path)), keep_in_memory=True)
        res = sim.run(progress=False)
    except ScenarioError as exc:
        return {"problems": [exc.message]}
    if res.error:
        return {"problems": [f"the smoke run failed: {res.error}"]}
    return {"problems": [], "rows": len(res.time), "end_time": res.metrics["end_time"],
            "events": [e.get("message", "") for e in res.metrics["events"]]}


def validate_fmu_file(path: str | Path, smoke_time: float = SMOKE_TIME,
                      parameters: dict | None = None) -> list[str]:
    """What keeps ``wmr-cosim run`` from running an FMU file; empty when nothing does.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    smoke_time : float
        Length of the smoke run (s); 0 skips it (no native code runs at all then).
    parameters : dict, optional
        Parameter values for the check and the smoke run, as a scenario gives them.

    Returns
    -------
    list of str
        The problems, each a sentence naming the file.
    """
    from wmr_cosim.errors import ScenarioError
    from wmr_cosim.hosting.fmi.description import FmuFileError, check_binary, read_fmu
    from wmr_cosim.hosting.fmu_component import FMUComponent

    path = Path(path)
    try:
        info = read_fmu(path)
    except FmuFileError as exc:
        return [str(exc) if str(path) in str(exc) else f"{path}: {exc}"]
    from fmpy.validation import validate_fmu

    try:
        problems = [f"{path}: {p}" for p in validate_fmu(str(path))]
    except Exception as exc:  # FMPy raises many kinds on malformed input
        problems = [f"{path}: FMPy could not validate the model description: {exc}"]
    if problems:
        return problems
    try:
        check_binary(info, info.choose_interface(None))
        FMUComponent(path, "fmu", parameters)  # what the adapter refuses before a run
    except (FmuFileError, ScenarioError) as exc:
        return [f"{path}: {getattr(exc, 'message', exc)}"]
    if smoke_time <= 0:
        return []
    try:
        proc = subprocess.run([sys.executable, "-c", _CHILD, str(path.resolve()),
                               repr(float(smoke_time)), json.dumps(parameters or {})],
                              capture_output=True, text=True, timeout=SMOKE_TIMEOUT)
    except subprocess.TimeoutExpired:
        return [f"{path}: the smoke run did not finish within {SMOKE_TIMEOUT:g} s (a hang in "
                "the FMU's code?)"]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        return [f"{path}: the smoke run ended the process ({_how(proc.returncode)}) before "
                f"it finished; the FMU's native code crashed or exited"
                + (f"; stderr: {proc.stderr.strip()[-300:]}" if proc.stderr.strip() else "")]
    return [f"{path}: {p}" for p in json.loads(lines[-1])["problems"]]


def _how(code: int) -> str:
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit status {code}"


def main_validate(path: str | Path, parameters: dict | None = None) -> int:
    """Validate an FMU and report on the terminal: 0 when valid (``OK: ...`` on stdout),
    2 otherwise (the problems on stderr)."""
    problems = validate_fmu_file(path, parameters=parameters)
    if problems:
        print(f"{path}: {len(problems)} problem(s) found:", file=sys.stderr)
        for p in problems:
            print(f"  - {p}", file=sys.stderr)
        return 2
    print(f"OK: {path} is an FMU that wmr-cosim runs (checked, validated and run for "
          f"{SMOKE_TIME:g} s through the master in a child process)")
    return 0
