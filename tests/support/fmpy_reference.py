"""FMPy's own simulation of an FMU, run in a child process.

FMPy's native logger proxy is process-wide: a ``simulate_fmu`` in the test process would
leave it pointing at a callback that dies with the call, and a later FMU message in the
process would crash it. A child process keeps the reference runs apart.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np

_CHILD = textwrap.dedent("""
    import json, sys
    import numpy as np
    from fmpy import simulate_fmu
    args = json.loads(sys.stdin.read())
    inp = args.pop("input", None)
    if inp is not None:
        names = list(inp)
        inp = np.array(list(zip(*[inp[n] for n in names])),
                       dtype=[(n, np.float64) for n in names])
    res = simulate_fmu(args.pop("path"), input=inp, **args)
    out = {}
    for name in res.dtype.names:
        col = res[name]
        out[name] = [v.item() if hasattr(v, "item") else v for v in col]
    print(json.dumps(out))
""")


def simulate(path, **kwargs) -> dict[str, np.ndarray]:
    """``fmpy.simulate_fmu(path, **kwargs)`` in a child process, as ``{column: array}``.

    ``input`` may be given as ``{"time": [...], "u": [...]}`` (float columns).
    """
    proc = subprocess.run([sys.executable, "-c", _CHILD], input=json.dumps(
        {"path": str(path), **kwargs}), capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"FMPy reference run failed ({proc.returncode}): {proc.stderr}")
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    return {k: np.asarray(v) for k, v in data.items()}
