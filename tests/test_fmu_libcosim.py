"""WMR runs in a second, independent FMI importer (libcosim / OSP) and gives the same
outputs as under FMPy.

libcosim runs in a child process: it is a C++ library with its own threads and logging,
and a crash there must fail this test only.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("libcosimpy")

H = 0.02
PARAMS = {"F_v_lin": 0.5, "F_c_lin": 1.0, "F_v_ang": 0.2, "eps_sgn": 0.01, "L_a": 0.005,
          "h_max": 2e-4, "theta0": 0.4}
# (number of 0.02 s steps, u_r, u_l): a voltage schedule with sign changes.
SCHEDULE = [(25, 3.92, 3.29), (40, 8.0, -4.0), (30, -6.0, 6.0), (50, 12.0, 11.0),
            (25, 0.0, 0.0), (30, -12.0, -10.0)]
OUTPUTS = ["x", "y", "theta", "v", "omega", "i_r", "i_l", "w_r", "w_l"]

CHILD = textwrap.dedent(r'''
    import json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    fmu_path, spec = sys.argv[1], json.loads(sys.argv[2])
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(int(round(spec["h"] * 1e9)))  # nanoseconds
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu_path, instance_name="plant"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    override = CosimManipulator.create_override()
    ex.add_manipulator(override)
    for name, value in spec["params"].items():
        assert ex.real_initial_value(idx, vr[name], value), name
    out_vrs = [vr[n] for n in spec["outputs"]]
    rows = []
    for n, u_r, u_l in spec["schedule"]:
        assert override.slave_real_values(idx, [vr["u_r"], vr["u_l"]], [u_r, u_l])
        for _ in range(n):
            assert ex.step(1)
            rows.append(list(observer.last_real_values(idx, out_vrs)))
    status = ex.status()
    print(json.dumps({"rows": rows, "time_ns": status.current_time,
                      "error_code": int(getattr(status.error_code, "value", status.error_code))}))
''')


def test_libcosim_matches_fmpy(wmr_fmu, wmr_driver):
    spec = {"h": H, "params": PARAMS, "schedule": SCHEDULE, "outputs": OUTPUTS}
    proc = subprocess.run([sys.executable, "-c", CHILD, str(wmr_fmu), json.dumps(spec)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    cosim = np.array(report["rows"])
    n_steps = sum(n for n, _, _ in SCHEDULE)
    assert report["error_code"] == 0
    assert report["time_ns"] == round(n_steps * H * 1e9)

    d = wmr_driver(PARAMS)
    rows = []
    for n, u_r, u_l in SCHEDULE:
        d.set({"u_r": u_r, "u_l": u_l})
        for _ in range(n):
            d.step(H)
            y = d.get(OUTPUTS)
            rows.append([y[k] for k in OUTPUTS])
    fmpy_rows = np.array(rows)

    assert cosim.shape == fmpy_rows.shape == (n_steps, len(OUTPUTS))
    np.testing.assert_allclose(cosim, fmpy_rows, rtol=0, atol=1e-9)
    assert np.max(np.abs(fmpy_rows[:, 3])) > 1.0  # the robot really drove
