"""The plant FMU ``WMR`` against independent integrations of its equations, and its
validity as an FMU file."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from wmr_equations import rhs
from wmr_fmus.plant_table import table

DEFAULTS = table().defaults("physical")
H = 0.02  # communication step (s), the plant's rate in the paper's scenarios


def random_schedule(seed: int, t_end: float, disturbance: bool):
    """Piecewise-constant inputs ``[(t_start, n_steps, u_r, u_l, tau_v, tau_w)]`` with
    pieces of 0.2-2 s on the communication grid, voltages uniform in [-12, 12] V."""
    rng = np.random.default_rng(seed)
    pieces, k, k_end = [], 0, round(t_end / H)
    while k < k_end:
        n = min(int(rng.integers(10, 101)), k_end - k)
        u_r, u_l = rng.uniform(-12, 12, size=2)
        tau_v, tau_w = (0.0, 0.0)
        if disturbance and k * H >= 8.0:
            tau_v, tau_w = 15.0, -4.0  # a step disturbance from t = 8 s on
        pieces.append((k * H, n, u_r, u_l, tau_v, tau_w))
        k += n
    return pieces


def run_fmu(driver, params: dict, schedule, x0=None):
    d = driver({**params, **(x0 or {})})
    rows = []
    for _t0, n, u_r, u_l, tv, tw in schedule:
        d.set(dict(u_r=u_r, u_l=u_l, tau_d_v=tv, tau_d_w=tw))
        for _ in range(n):
            d.step(H)
        rows.append([d.get()[k] for k in ("x", "y", "theta", "v", "omega", "i_r", "i_l")])
    return np.array(rows)


def run_scipy(params: dict, schedule, s0=None):
    s = np.zeros(7) if s0 is None else np.array(s0, dtype=float)
    rows = []
    for t0, n, u_r, u_l, tv, tw in schedule:
        # Each constant piece separately: the RHS jumps between pieces.
        sol = solve_ivp(rhs(params, u_r, u_l, tv, tw), (t0, t0 + n * H), s, method="DOP853",
                        rtol=1e-11, atol=1e-11)
        assert sol.success, sol.message
        s = sol.y[:, -1]
        rows.append(s.copy())
    return np.array(rows)


CASES = {
    # h_max 0.5 ms keeps RK4's truncation error (~h^4) two decades under the 1e-6 bound.
    "friction": dict(F_v_lin=0.5, F_c_lin=2.0, F_v_ang=0.3, F_c_ang=1.0, eps_sgn=0.01,
                     h_max=5e-4),
    "inductance": dict(L_a=0.01, F_v_lin=0.2, F_v_ang=0.1, h_max=2e-4),
    "disturbance": dict(F_v_lin=0.5, F_c_lin=1.0, eps_sgn=0.01, h_max=5e-4),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fmu_matches_independent_scipy_solution(wmr_driver, case):
    params = {**DEFAULTS, **CASES[case]}
    schedule = random_schedule(seed=1 + sorted(CASES).index(case), t_end=20.0,
                               disturbance=(case == "disturbance"))
    fmu = run_fmu(wmr_driver, params, schedule)
    ref = run_scipy(params, schedule)
    pos_err = np.max(np.hypot(fmu[:, 0] - ref[:, 0], fmu[:, 1] - ref[:, 1]))
    vel_err = np.max(np.abs(fmu[:, 3:5] - ref[:, 3:5]))
    assert pos_err <= 1e-6, f"position error {pos_err:.3e} m"
    assert vel_err <= 1e-6, f"velocity error {vel_err:.3e}"
    assert np.max(np.abs(fmu[:, 2] - ref[:, 2])) <= 1e-6
    if params["L_a"] > 0:
        assert np.max(np.abs(fmu[:, 5:7] - ref[:, 5:7])) <= 1e-5  # currents (A)
    # The robot really moved: the comparison is not between two zeros.
    assert np.max(np.abs(ref[:, 3])) > 0.5


def test_fmu_matches_numpy_reference_to_rounding(wmr_driver):
    """Same RK4 with the same substeps as components/robot_model.integrate()."""
    import wmr_components.robot_model as rm
    extra = dict(F_v_lin=0.5, F_c_lin=2.0, F_v_ang=0.3, F_c_ang=1.0, eps_sgn=0.01, d=0.3)
    for la in (0.0, 0.01):
        params = {**DEFAULTS, **extra, "L_a": la, "h_max": 0.0005}
        p = rm.RobotParameters.from_dict({k: v for k, v in params.items() if k != "h_max"})
        d = wmr_driver({**params, "theta0": 0.3, "v0": 0.2})
        n = 7 if la > 0 else 5
        s = np.array([0, 0, 0.3, 0.2, 0, 0, 0][:n], dtype=float)
        rng = np.random.default_rng(7)
        for _ in range(50):
            u = rng.uniform(-12, 12, 2)
            tau = rng.uniform(-3, 3, 2)
            h = float(rng.choice([0.02, 0.013, 0.1]))
            d.set(dict(u_r=u[0], u_l=u[1], tau_d_v=tau[0], tau_d_w=tau[1]))
            d.step(h)
            s = rm.integrate(p, s, u, h, h_max=0.0005, tau_d=tau)
        y = d.get()
        got = np.array([y[k] for k in ("x", "y", "theta", "v", "omega", "i_r", "i_l")][:n])
        np.testing.assert_allclose(got, s, rtol=0, atol=1e-11)


def test_paper_operating_point(wmr_driver):
    """u_r = 3.92 V, u_l = 3.29 V held from rest settle at v = 1.5 m/s, omega = 0.2 rad/s."""
    d = wmr_driver()
    d.set(dict(u_r=3.92, u_l=3.29))
    for _ in range(round(10.0 / H)):
        d.step(H)
    y = d.get()
    assert y["v"] == pytest.approx(1.5, abs=1e-2)
    assert y["omega"] == pytest.approx(0.2, abs=1e-2)


def test_algebraic_outputs(wmr_driver):
    d = wmr_driver(dict(v0=1.0, omega0=0.5))
    d.set(dict(u_r=5.0, u_l=2.0))
    d.step(0.3)
    y = d.get()
    r, b, k = DEFAULTS["r"], DEFAULTS["b"], DEFAULTS["K2"] / DEFAULTS["K1"]
    assert y["w_r"] == pytest.approx((y["v"] + b * y["omega"]) / r, rel=1e-14)
    assert y["w_l"] == pytest.approx((y["v"] - b * y["omega"]) / r, rel=1e-14)
    assert y["i_r"] == pytest.approx((5.0 - k * y["w_r"]) / DEFAULTS["R_a"], rel=1e-14)
    assert y["i_l"] == pytest.approx((2.0 - k * y["w_l"]) / DEFAULTS["R_a"], rel=1e-14)


def test_initial_state_and_currents_start_at_zero(wmr_driver):
    d = wmr_driver(dict(x0=1.0, y0=-2.0, theta0=0.5, v0=0.3, omega0=-0.1, L_a=0.05))
    y = d.get()
    assert (y["x"], y["y"], y["theta"], y["v"], y["omega"]) == (1.0, -2.0, 0.5, 0.3, -0.1)
    assert y["i_r"] == 0.0 and y["i_l"] == 0.0


def test_fmpy_validation_reports_no_problems(wmr_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(wmr_fmu)) == []


def test_fmu_archive_layout(wmr_fmu):
    with zipfile.ZipFile(wmr_fmu) as zf:
        names = set(zf.namelist())
    assert {"modelDescription.xml", "binaries/linux64/WMR.so", "sources/fmu.c",
            "sources/model.c", "sources/model.h", "sources/buildDescription.xml"} <= names


def test_model_description_contract(wmr_fmu):
    from fmpy import read_model_description

    md = read_model_description(str(wmr_fmu))
    cs = md.coSimulation
    assert cs.modelIdentifier == "WMR"
    assert cs.canHandleVariableCommunicationStepSize
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert outputs == ["x", "y", "theta", "v", "omega", "i_r", "i_l", "w_r", "w_l"]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == ["u_r", "u_l", "tau_d_v", "tau_d_w"]


def test_validate_fmu_file_accepts_wmr(wmr_fmu, capsys):
    from wmr_cosim.cli.validate import main_validate, validate_fmu_file

    assert validate_fmu_file(wmr_fmu) == []
    assert main_validate(wmr_fmu) == 0
    assert "OK" in capsys.readouterr().out


def test_validate_fmu_file_refuses_text_file(tmp_path, capsys):
    from wmr_cosim.cli.validate import main_validate, validate_fmu_file

    fake = tmp_path / "fake.fmu"
    fake.write_text("this is not an FMU\n")
    problems = validate_fmu_file(fake)
    assert len(problems) == 1 and "not a zip" in problems[0]
    assert main_validate(fake) == 2
    assert "not a zip" in capsys.readouterr().err


def test_validate_fmu_file_refuses_zip_without_model_description(tmp_path):
    from wmr_cosim.cli.validate import validate_fmu_file

    z = tmp_path / "empty.fmu"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("binaries/linux64/X.so", b"")
    problems = validate_fmu_file(z)
    assert len(problems) == 1 and "modelDescription.xml" in problems[0]
    assert validate_fmu_file(tmp_path / "missing.fmu")[0].endswith("no such FMU file")


def test_validate_fmu_file_refuses_missing_binary(wmr_fmu, tmp_path):
    from wmr_cosim.cli.validate import validate_fmu_file

    z = tmp_path / "nobin.fmu"
    with zipfile.ZipFile(wmr_fmu) as src, zipfile.ZipFile(z, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    problems = validate_fmu_file(z)
    assert len(problems) == 1 and "linux64" in problems[0]


def test_ensure_fmu_rebuilds_only_when_stale(wmr_fmu, tmp_path):
    import os

    from wmr_fmus.build import ensure_fmu

    first = ensure_fmu("wmr", tmp_path)
    mtime = first.stat().st_mtime_ns
    assert ensure_fmu("wmr", tmp_path).stat().st_mtime_ns == mtime
    os.utime(first, ns=(0, 0))  # older than every source: must be rebuilt
    assert ensure_fmu("wmr", tmp_path).stat().st_mtime_ns > 0


def test_missing_compiler_gives_clear_error(tmp_path, monkeypatch):
    from wmr_fmus import build

    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(build.BuildError, match="not found"):
        build.build_fmu("wmr", tmp_path)
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(build.BuildError, match="apt-get install gcc"):
        build.build_fmu("wmr", tmp_path)


def test_build_fmus_without_an_optional_builder_exits_2(tmp_path, monkeypatch, capsys):
    """Without PythonFMU (the README's plain install), the C plants are built and printed,
    and the command then refuses with exit 2, naming the package and its extra."""
    import sys

    from wmr_cosim.cli.main import main

    monkeypatch.setenv("WMR_COSIM_CACHE", str(tmp_path / "cache"))  # nothing built yet
    monkeypatch.setitem(sys.modules, "pythonfmu", None)  # import pythonfmu -> ImportError
    out_dir = tmp_path / "out"
    assert main(["build-fmus", "--out", str(out_dir)]) == 2
    out, err = capsys.readouterr()
    assert sorted(p.name for p in out_dir.glob("*.fmu")) == ["WMR.fmu", "WMR3.fmu"]
    assert "WMR.fmu" in out and "WMR3.fmu" in out
    assert "PythonFMU" in err and 'pip install "wmr-cosim[interop]"' in err


def test_unknown_fmu_name(tmp_path):
    from wmr_fmus.build import BuildError, build_fmu

    with pytest.raises(BuildError, match="unknown FMU"):
        build_fmu("nope", tmp_path)


def test_validate_fmu_file_accepts_model_exchange_only(wmr_fmu, tmp_path):
    """Without its CoSimulation element WMR is a model-exchange FMU, which the master
    integrates itself: valid, and its smoke run passes."""
    import re

    from wmr_cosim.cli.validate import validate_fmu_file

    with zipfile.ZipFile(wmr_fmu) as zf:
        xml = zf.read("modelDescription.xml").decode()
    # WMR offers both interfaces: without its CoSimulation element it is model exchange only.
    xml, n = re.subn(r"\s*<CoSimulation\b.*?</CoSimulation>", "", xml, flags=re.S)
    assert n == 1 and "<ModelExchange" in xml
    me = tmp_path / "me.fmu"
    with zipfile.ZipFile(wmr_fmu) as src, zipfile.ZipFile(me, "w") as dst:
        for item in src.infolist():
            data = xml.encode() if item.filename == "modelDescription.xml" else src.read(item)
            dst.writestr(item, data)
    assert validate_fmu_file(me) == []


@pytest.mark.parametrize("fixture, binary", [("wmr_fmu", "linux64/WMR.so"),
                                              ("wmr3_fmu", "x86_64-linux/WMR3.so")],
                         ids=["fmi2", "fmi3"])
def test_source_fmu_rebuilds_with_fmpy(fixture, binary, tmp_path, request):
    """The sources/ folder (with its buildDescription.xml) is complete: FMPy's CMake
    build of it gives a working binary, for the FMI 2.0 and the FMI 3.0 build."""
    import shutil

    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    from fmpy import simulate_fmu
    from fmpy.build import build_platform_binary

    fmu = request.getfixturevalue(fixture)
    unzip = tmp_path / "src"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzip, build_dir=tmp_path / "cmake")
    assert (unzip / "binaries" / binary).is_file()
    start = {"v0": 1.0, "omega0": 0.2}
    rebuilt = simulate_fmu(str(unzip), stop_time=1.0, start_values=start)
    original = simulate_fmu(str(fmu), stop_time=1.0, start_values=start)
    for name in ("x", "y", "v", "omega"):
        np.testing.assert_allclose(rebuilt[name], original[name], rtol=1e-12, atol=1e-12)
