"""The foreign masters of ``wmr-cosim crosscheck``, each run in a child process.

``python -m wmr_experiments.foreign_masters SPEC.json`` runs ``spec["master"]``
(``libcosim``, ``fmpy`` or ``ecospy``) on the SSP the spec names (what
:func:`wmr_experiments.crosscheck._foreign_spec` writes: plain data), saves the
recorded values to ``spec["out"]`` (an ``.npz`` with the base-step indices under
``__ticks__``) and prints one line of JSON: the status (``ok``, ``skipped`` with the
reason when the master cannot run here, ``failed``), the wall time and the master's
version. A crash in a master's native code costs only this process.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["run_master"]


def run_master(spec: dict) -> dict:
    """Run ``spec["master"]`` on the SSP; write the values; return the status."""
    runner = {"libcosim": _libcosim, "fmpy": _fmpy, "ecospy": _ecospy}[spec["master"]]
    try:
        result = runner(spec)
    except _Skip as exc:
        return {"status": "skipped", "reason": str(exc)}
    except Exception as exc:  # noqa: BLE001 - reported as the master's failure
        return {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    ticks, signals, wall, version = result
    np.savez(spec["out"], __ticks__=np.asarray(ticks, dtype=int),
             **{k: np.asarray(v, dtype=float) for k, v in signals.items()})
    return {"status": "ok", "wall_time_s": wall, "version": version}


class _Skip(Exception):
    """The master cannot run here (an import that fails, a library that will not load)."""


def _libcosim(spec: dict):
    try:
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except (ImportError, OSError) as exc:
        raise _Skip(f"libcosimpy cannot be loaded: {exc}") from None
    from importlib import metadata

    version = f"libcosimpy {metadata.version('libcosimpy')}"
    log_output_level(CosimLogLevel.ERROR)
    n = int(spec["n_steps"])
    t0 = time.perf_counter()
    if spec["osp_base_step"]:
        ex = CosimExecution.from_ssp_file(spec["ssp"])
    else:
        ex = CosimExecution.from_ssp_file(spec["ssp"], step_size=round(spec["base_step"] * 1e9))
    idx = {i.name.decode(): i.index for i in ex.slave_infos()}
    obs = CosimObserver.create_time_series(buffer_size=n + 16)
    ex.add_observer(obs)
    cols = []
    for comp, names in spec["outputs"].items():
        if comp not in idx:
            raise RuntimeError(f"libcosim has no slave {comp!r} (it has {sorted(idx)})")
        i = idx[comp]
        variables = {v.name.decode(): (v.reference, v.type) for v in ex.slave_variables(i)}
        for var in names:
            ref, typ = variables[var]
            kind = {CosimVariableType.REAL.value: CosimVariableType.REAL,
                    CosimVariableType.INTEGER.value: CosimVariableType.INTEGER}.get(typ)
            if kind is None:
                continue
            obs.start_time_series(i, ref, kind)
            cols.append((f"{spec['names'][comp]}.{var}", i, ref, kind))
    stop_ns = round(spec["stop"] * 1e9)
    if not ex.simulate_until(stop_ns):
        from libcosimpy._internal import get_last_error_message

        raise RuntimeError(f"simulate_until failed: {get_last_error_message()}")
    wall = time.perf_counter() - t0
    # A slave stepped every k base steps (osp:StepSizeHint) is sampled at its own steps;
    # its outputs hold in between, so they are carried forward onto every base step.
    ticks = np.arange(1, n + 1)
    signals = {}
    for key, i, ref, kind in cols:
        if kind == CosimVariableType.REAL:
            t, steps, vals = obs.time_series_real_samples(i, ref, from_step=1, sample_count=n)
        else:
            t, steps, vals = obs.time_series_integer_samples(i, ref, from_step=1,
                                                             sample_count=n)
        signals[key] = _hold(np.asarray(steps, dtype=int), np.asarray(vals, dtype=float),
                             ticks)
    return ticks, signals, wall, version


def _hold(steps: np.ndarray, values: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """``values`` recorded at ``steps``, held onto ``ticks`` (NaN before the first)."""
    out = np.full(len(ticks), np.nan)
    if len(steps):
        pos = np.searchsorted(steps, ticks, side="right") - 1
        ok = pos >= 0
        out[ok] = values[pos[ok]]
    return out


def _fmpy(spec: dict):
    import fmpy
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    version = f"FMPy {fmpy.__version__}"
    ps = ParameterSet(name="wmr-cosim")
    for comp, params in spec["parameters"].items():
        for var, (kind, value) in params.items():
            if kind in ("string", "binary"):
                continue  # at its start value (checked by the parent)
            typ = {"real": "Real", "integer": "Integer", "boolean": "Boolean"}[kind]
            ps.parameters.append(Parameter(name=f"{comp}.{var}", type=typ, value=value))
    h, n = spec["base_step"], int(spec["n_steps"])
    t0 = time.perf_counter()
    res = simulate_ssp(spec["ssp"], start_time=spec["start"],
                       stop_time=spec["start"] + (n - 0.5) * h, step_size=h, parameter_set=ps)
    wall = time.perf_counter() - t0
    # Row k holds the connector values after the step from t_k: those of t_{k+1}.
    ticks = np.arange(1, len(res) + 1)
    signals = {}
    for comp, names in spec["outputs"].items():
        for var in names:
            signals[f"{spec['names'][comp]}.{var}"] = np.asarray(res[f"{comp}.{var}"],
                                                                dtype=float)
    return ticks, signals, wall, version


def _ecospy(spec: dict):
    try:
        from ecospy import EcosLib, EcosSimulation, SimulationListener
    except (ImportError, OSError) as exc:
        raise _Skip(f"ecospy cannot be loaded: {exc}") from None
    from importlib import metadata

    version = f"ecospy {metadata.version('ecospy')}"
    EcosLib.set_log_level("err")
    h, n = spec["base_step"], int(spec["n_steps"])
    ids = [(f"{spec['names'][comp]}.{var}", f"{comp}::{var}")
           for comp, names in spec["outputs"].items() for var in names]
    rows = np.empty((n, len(ids)))
    t0 = time.perf_counter()
    sim = EcosSimulation(step_size=h, ssp_path=spec["ssp"])
    get = sim.get_real
    count = [0]

    class Recorder(SimulationListener):
        def post(self, info):
            k = count[0]
            if k < n:
                rows[k] = [get(i) for _, i in ids]
            count[0] = k + 1

    recorder = Recorder()
    sim.add_listener("wmr-cosim", recorder)
    set_names = spec.get("set_names") or []
    if not sim.init(spec["start"], set_names[0] if set_names else None):
        raise RuntimeError(f"init failed: {EcosLib.get_last_error()}")
    sim.step(n)
    wall = time.perf_counter() - t0
    sim.terminate()
    ticks = np.arange(1, min(count[0], n) + 1)
    signals = {key: rows[:len(ticks), j].copy() for j, (key, _) in enumerate(ids)}
    return ticks, signals, wall, version


def _main() -> int:
    spec = json.loads(Path(sys.argv[1]).read_text())
    print(json.dumps(run_master(spec)), flush=True)
    return 0


if __name__ == "__main__":  # the child process of crosscheck._run_child
    sys.exit(_main())
