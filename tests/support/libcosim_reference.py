"""libcosim's (OSP's) run of one FMU, in a child process: a second, independent FMI
importer to compare the master and FMPy with.

libcosim is a C++ library with its own threads and logging; in a child process a crash
there fails the one test that ran it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

__all__ = ["simulate"]

_CHILD = textwrap.dedent(r'''
    import json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    spec = json.loads(sys.stdin.read())
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(int(round(spec["h"] * 1e9)))  # nanoseconds
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=spec["fmu"], instance_name="s"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    override = CosimManipulator.create_override()
    ex.add_manipulator(override)
    for name, value in spec["start"].items():
        assert ex.real_initial_value(idx, vr[name], value), name
    out_vrs = [vr[n] for n in spec["outputs"]]
    rows = []
    for n, inputs in spec["schedule"]:
        if inputs:
            assert override.slave_real_values(idx, [vr[k] for k in inputs], list(inputs.values()))
        for _ in range(n):
            assert ex.step(1)
            rows.append(list(observer.last_real_values(idx, out_vrs)))
    status = ex.status()
    print(json.dumps({"rows": rows, "time_ns": status.current_time,
                      "error_code": int(getattr(status.error_code, "value", status.error_code))}))
''')


def simulate(fmu: Path, h: float, outputs: list[str], schedule: list[tuple[int, dict]],
             start: dict[str, float] | None = None, timeout: float = 120.0) -> dict:
    """Run ``fmu`` in libcosim with a fixed step and record real outputs after each step.

    Parameters
    ----------
    fmu : Path
        The FMU file.
    h : float
        Step size (s).
    outputs : list of str
        Real variables to record.
    schedule : list of (int, dict)
        ``(number of steps, {input: value})``: the real inputs set (overridden) before that
        many steps; an empty dict keeps the inputs as they are.
    start : dict, optional
        Initial values of real variables (parameters).
    timeout : float
        Seconds the child may take.

    Returns
    -------
    dict
        ``rows`` (one list of ``outputs`` per step, after the step), ``time_ns`` (the
        end time, ns) and ``error_code`` (libcosim's, 0 when none).
    """
    spec = {"fmu": str(fmu), "h": h, "outputs": list(outputs), "start": dict(start or {}),
            "schedule": [[n, dict(inputs)] for n, inputs in schedule]}
    proc = subprocess.run([sys.executable, "-c", _CHILD], input=json.dumps(spec),
                          capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"libcosim's run failed ({proc.returncode}): {proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])
