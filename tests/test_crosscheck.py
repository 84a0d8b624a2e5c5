"""crosscheck: one system in every master here, compared with our Jacobi run."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main
from wmr_cosim.errors import ScenarioError
from wmr_cosim.scenario.schema import load_scenario

from wmr_experiments import crosscheck as xc

pytest.importorskip("pythonfmu")

REPO = Path(__file__).resolve().parents[1]

SCENARIO = """\
name = "xcheck_drive"
connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]

[simulation]
stop_time = 1.0
base_step = 0.02
settle_time = 0.5

[metrics]
controller = "driver"

[components.reference]
type = "components.references:ReferenceComponent"
step = 0.02
parameters.trajectory = {{ kind = "line", start = [0.0, 0.0], heading = 0.3, speed = 0.5 }}

[components.driver]
type = "components.sources:Schedule"
step = 0.1
parameters = {{ times = [0.0, 0.3, 0.6], u_r = [3.0, 8.0, -2.0], u_l = [3.0, 4.0, 6.0] }}

[components.plant]
fmu = "{fmu}"
step = 0.02
parameters = {{ theta0 = 0.3, F_v_lin = 1.0 }}
"""


@pytest.fixture(scope="module")
def drive(tmp_path_factory, wmr_fmu):
    d = tmp_path_factory.mktemp("xcheck")
    scen = d / "drive.toml"
    scen.write_text(SCENARIO.format(fmu=wmr_fmu.as_posix()))
    report = xc.crosscheck(scen, out=d / "out")
    return d, scen, report


def test_every_available_master_agrees_and_the_files_are_written(drive):
    d, _scen, report = drive
    by = {m["master"]: m for m in report["masters"]}
    assert list(by)[:5] == list(xc.MASTERS)
    assert by["ours-jacobi"]["verdict"] == "reference"
    assert by["ours-gauss-seidel"]["verdict"] == "pass"
    # The schedule drives the plant with 3 V from t = 0: FMPy's connectors start at 0.0,
    # so it differs there, as documented (and says so).
    assert by["fmpy"]["verdict"] == "expected", by["fmpy"]
    assert "driver.u_r = 3" in by["fmpy"]["reason"]
    assert by["fmpy"]["signals"]["driver.u_r"] == 0.0
    for master in ("libcosim", "ecospy"):
        assert by[master]["verdict"] in ("pass", "skipped"), by[master]
        if by[master]["verdict"] == "skipped":
            assert by[master]["reason"]
        else:
            assert by[master]["max_abs_diff"] <= 1e-9
            assert by[master]["wall_time_s"] > 0
            assert by[master]["compared_samples"] == 50   # after each of the 50 steps
    assert by["libcosim"]["verdict"] == "pass"   # libcosimpy is a test dependency
    # The scenario had Python components: the in-process runs are listed for information.
    assert by["ours-sampled-jacobi"]["verdict"] == "info"
    # A schedule has no inputs: exported, it equals the in-process one.
    assert by["ours-sampled-jacobi"]["signals"]["plant.x"] <= 1e-12
    assert report["ok"]
    out = d / "out"
    data = json.loads((out / "crosscheck.json").read_text())
    assert data["tolerance"] == 1e-9 and data["ok"]
    rows = list(csv.DictReader((out / "crosscheck.csv").open()))
    assert {r["master"] for r in rows} >= set(xc.MASTERS)
    assert any(r["master"] == "libcosim" and r["signal"] == "plant.x" for r in rows)
    md = (out / "crosscheck.md").read_text()
    assert "| master | verdict |" in md and "plant.i_r (*)" in md
    assert (out / "xcheck_drive.ssp").is_file() and (out / "runs" / "ours-jacobi.npz").is_file()
    # The MSE each master's values give is ours.
    ref_mse = by["ours-jacobi"]["mse_position"]
    assert ref_mse > 0
    for m in report["masters"]:
        if m["verdict"] == "pass":
            assert m["mse_position"] == pytest.approx(ref_mse, rel=1e-9), m["master"]


def test_multi_rate_runs_in_libcosim_and_skips_single_rate_masters(tmp_path, drive):
    _d, scen, _report = drive
    report = xc.crosscheck(scen, rates="scenario", out=tmp_path,
                           masters=["ours-jacobi", "libcosim", "fmpy", "ecospy"])
    by = {m["master"]: m for m in report["masters"]}
    assert by["libcosim"]["verdict"] == "pass", by["libcosim"]
    for master in ("fmpy", "ecospy"):
        assert by[master]["verdict"] == "skipped"
        if master == "ecospy" and "not installed" in by[master]["reason"]:
            continue  # an optional peer (the interop extra), not in the test set-up
        assert "step" in by[master]["reason"]
    assert report["ok"]


def test_mse_from_recorded_values_is_the_metrics_definition(drive):
    _d, scen, _report = drive
    res = Simulation(load_scenario(scen), plots=False).run(progress=False)
    run = xc.Run("x", ticks=np.arange(len(res.time)),
                 signals={k: np.asarray(v, float) for k, v in res.signals.items()})
    roles = {"plant": "plant", "reference": "reference", "controller": "driver"}
    mse = xc._mse(run, roles, 0.0, 1.0, 50, 5, 0.5)
    assert mse == res.metrics["mse_position"]


def test_an_unavailable_master_is_skipped_not_failed(tmp_path, drive, monkeypatch):
    d, _scen, _report = drive
    real = xc._installed
    monkeypatch.setattr(xc, "_installed", lambda m: False if m == "libcosimpy" else real(m))
    report = xc.crosscheck(d / "out" / "xcheck_drive.ssp", masters=["ours-jacobi", "libcosim"],
                           out=tmp_path / "out")
    by = {m["master"]: m for m in report["masters"]}
    assert by["libcosim"]["verdict"] == "skipped"
    assert "not installed" in by["libcosim"]["reason"]
    assert report["ok"]
    assert "skipped: libcosimpy is not installed" in (tmp_path / "out" / "crosscheck.md"
                                                       ).read_text()


def _run(master, ticks, **signals):
    return xc.Run(master, ticks=np.asarray(ticks),
                  signals={k: np.asarray(v, float) for k, v in signals.items()})


def test_verdicts():
    ref = _run("ours-jacobi", [0, 1, 2], **{"p.x": [0, 1, 2], "p.i": [0, 0, 0]})
    runs = {"ours-jacobi": ref,
            "libcosim": _run("libcosim", [1, 2], **{"p.x": [1, 2 + 5e-10], "p.i": [3, 3]}),
            "fmpy": _run("fmpy", [1, 2], **{"p.x": [1, 2.1], "p.i": [0, 0]}),
            "ecospy": xc.Run("ecospy", "skipped", "no libtbb")}
    rep = xc._compare(runs, 1e-9, {}, 0.0, 2.0, 2, 1.0, 1, 0.0, feedthrough={"p.i"})
    by = {m["master"]: m for m in rep["masters"]}
    assert by["libcosim"]["verdict"] == "pass"          # feedthrough p.i is not judged
    assert by["libcosim"]["signals"]["p.i"] == 3.0
    assert by["libcosim"]["compared_samples"] == 2
    assert by["fmpy"]["verdict"] == "differs"
    assert math.isclose(by["fmpy"]["max_abs_diff"], 0.1)
    assert by["ecospy"]["verdict"] == "skipped"
    assert not rep["ok"]
    runs.pop("fmpy")
    assert xc._compare(runs, 1e-9, {}, 0.0, 2.0, 2, 1.0, 1, 0.0, {"p.i"})["ok"]


def test_bad_arguments_exit_2(tmp_path, drive, capsys):
    d, scen, _report = drive
    ssp = d / "out" / "xcheck_drive.ssp"
    assert main(["crosscheck", str(scen), "--masters", "nobody", "--out", str(tmp_path)]) == 2
    assert "unknown master" in capsys.readouterr().err
    assert main(["crosscheck", str(ssp), "--set", "simulation.stop_time=1",
                 "--out", str(tmp_path)]) == 2
    assert "applies to a scenario" in capsys.readouterr().err
    with pytest.raises(ScenarioError):
        xc.crosscheck(scen, tolerance=-1.0, out=tmp_path)


@pytest.mark.slow
def test_paper_case1_in_libcosim_and_fmpy_agrees_with_ours(tmp_path):
    """Case 1 (WMR.fmu, the exported NMPC and reference FMUs) over 60 s: libcosim and
    FMPy's SSP simulation agree with our Jacobi run of the same all-FMU system to 1e-9 m
    on x and y, and the position MSE from their recorded values is ours."""
    report = xc.crosscheck(REPO / "scenarios" / "paper_case1.toml",
                           masters=["ours-jacobi", "libcosim", "fmpy"], out=tmp_path)
    by = {m["master"]: m for m in report["masters"]}
    ref_mse = by["ours-jacobi"]["mse_position"]
    assert ref_mse is not None and ref_mse < 1e-3
    for master in ("libcosim", "fmpy"):
        m = by[master]
        assert m["verdict"] == "pass", m
        assert m["signals"]["plant.x"] <= 1e-9 and m["signals"]["plant.y"] <= 1e-9
        assert m["compared_samples"] == 3000
        assert m["mse_position"] == pytest.approx(ref_mse, rel=1e-6, abs=1e-15)
    assert by["ours-sampled-jacobi"]["verdict"] == "info"


def test_an_ssp_in_another_tools_style(tmp_path, wmr_fmu):
    """Nested systems and LinearTransformations: only our master runs it; the others say
    why not; Gauss-Seidel passes the transformed value on at once, Jacobi one step later."""
    from test_ssp import _foreign_ssp

    ssp = _foreign_ssp(tmp_path, wmr_fmu)
    with pytest.warns(UserWarning):
        report = xc.crosscheck(ssp, out=tmp_path / "out")
    by = {m["master"]: m for m in report["masters"]}
    assert "top-level System" in by["libcosim"]["reason"]
    assert "LinearTransformation" in by["fmpy"]["reason"]
    assert by["ecospy"]["verdict"] == "skipped"
    assert by["ours-gauss-seidel"]["verdict"] == "expected"
    assert "Leader.v" in by["ours-gauss-seidel"]["reason"]
    assert report["ok"]


LQR_DISTURBED = """\
name = "lqr_disturbed"
connections = [
    ["plant.x", "controller.x"], ["plant.y", "controller.y"],
    ["plant.theta", "controller.theta"], ["plant.v", "controller.v"],
    ["plant.omega", "controller.omega"],
    ["controller.u_r", "plant.u_r"], ["controller.u_l", "plant.u_l"],
    ["disturbance.tau_d_v", "plant.tau_d_v"], ["disturbance.tau_d_w", "plant.tau_d_w"],
]

[simulation]
stop_time = 2.0
base_step = 0.02
settle_time = 1.0

[shared]
trajectory = {{ kind = "circle", center = [10.0, 25.0], radius = 7.5, omega = 0.2 }}
model = {{ m_c = 25.2, I_c = 10.94, K1 = 8.64, K2 = 2.074 }}

[components.reference]
type = "components.references:ReferenceComponent"
step = 0.02

[components.controller]
type = "components.baseline:LQRBaseline"
step = 0.1

[components.disturbance]
type = "components.disturbances:StepDisturbance"
step = 0.02
parameters = {{ t_on = 1.0, tau_d_v = 40.0, tau_d_w = 8.0 }}

[components.plant]
fmu = "{fmu}"
step = 0.02
parameters = {{ F_v_lin = 5.0, F_c_lin = 4.0, x0 = 19.0, y0 = 24.0, theta0 = 1.5707963267948966 }}
"""


@pytest.mark.slow
def test_lqr_baseline_and_disturbance_as_fmus_in_every_master(tmp_path, wmr_fmu):
    """The LQR baseline and the step disturbance exported too (the disturbance's
    amplitudes, named like its outputs, become parameters.tau_d_v/_w): the closed loop
    agrees in libcosim and FMPy."""
    scen = tmp_path / "lqr.toml"
    scen.write_text(LQR_DISTURBED.format(fmu=wmr_fmu.as_posix()))
    report = xc.crosscheck(scen, out=tmp_path / "out",
                           masters=["ours-jacobi", "libcosim", "fmpy"])
    by = {m["master"]: m for m in report["masters"]}
    for master in ("libcosim", "fmpy"):
        assert by[master]["verdict"] == "pass", by[master]
        assert by[master]["signals"]["plant.x"] <= 1e-9
    # The disturbance switched on at 1 s reached the plant in every master.
    assert by["libcosim"]["signals"]["disturbance.tau_d_v"] == 0.0
    assert report["ok"]


def test_a_scenario_with_python_components_needs_pythonfmu(tmp_path, capsys, monkeypatch):
    """Its Python components become FMUs for the other masters: without PythonFMU the
    crosscheck is refused (exit 2, the extra named) before any folder is made."""
    import sys

    monkeypatch.setitem(sys.modules, "pythonfmu.builder", None)
    out = tmp_path / "out"
    assert main(["crosscheck", "paper_case1", "--out", str(out), "--stop-time", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("crosscheck of a scenario with Python components needs PythonFMU") == 1
    assert 'pip install "wmr-cosim[interop]"' in err
    assert not out.exists()


def test_the_report_files_hold_texts_as_texts(tmp_path):
    """A reason or a signal that starts like a spreadsheet formula is text in
    crosscheck.csv, and a | in one does not break crosscheck.md's tables."""
    ref = _run("ours-jacobi", [0, 1], **{"p.x|y": [0, 1]})
    other = _run("libcosim", [0, 1], **{"p.x|y": [0, 1]})
    other.reason = '=HYPERLINK("http://x")'
    rep = xc._compare({"ours-jacobi": ref, "libcosim": other}, 1e-9, {}, 0.0, 1.0, 1, 1.0, 1,
                      0.0)
    rep.update({"system": "s", "ssp": "s.ssp", "tolerance": 1e-9, "start_time": 0.0,
                "stop_time": 1.0, "base_step": 1.0, "metric_sample_step": 1.0,
                "settle_time": 0.0, "rates": "single", "notes": []})
    xc._write(rep, tmp_path)
    rows = list(csv.DictReader((tmp_path / "crosscheck.csv").open()))
    assert [r["reason"] for r in rows] == ["", "'" + other.reason]
    assert [r["signal"] for r in rows] == ["", "p.x|y"]  # the reference: no differences
    md = (tmp_path / "crosscheck.md").read_text()
    assert "| p.x\\|y | 0 |" in md
    for line in md.splitlines():
        if line.startswith("| libcosim"):
            assert line.replace("\\|", "").count("|") == 7, line
