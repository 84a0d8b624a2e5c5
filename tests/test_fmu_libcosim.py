"""WMR runs in a second, independent FMI importer (libcosim / OSP) and gives the same
outputs as under FMPy (libcosim in a child process: tests/support/libcosim_reference.py).
"""

from __future__ import annotations

import libcosim_reference as libcosim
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


def test_libcosim_matches_fmpy(wmr_fmu, wmr_driver):
    report = libcosim.simulate(wmr_fmu, H, OUTPUTS,
                               [(n, {"u_r": a, "u_l": b}) for n, a, b in SCHEDULE],
                               start=PARAMS)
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
