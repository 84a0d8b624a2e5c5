"""The orchestrator with real FMUs: swapping plants, foreign names, libcosim agreement, faults."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import libcosim_reference as libcosim
import numpy as np
import pytest
from scenario_builder import write_scenario
from wmr_cosim import Simulation
from wmr_cosim.cli.main import main
from wmr_cosim.hosting.fmi.backend import FmiError

# (number of 0.02 s steps, u_r, u_l)
SCHEDULE = [(25, 3.92, 3.29), (40, 8.0, -4.0), (30, -6.0, 6.0), (50, 12.0, 11.0), (30, 0.0, 0.0)]
N_STEPS = sum(n for n, _, _ in SCHEDULE)
OUTPUTS = ["x", "y", "theta", "v", "omega", "i_r", "i_l", "w_r", "w_l"]
PARAMS = {"F_v_lin": 0.5, "F_c_lin": 1.0, "F_v_ang": 0.2, "eps_sgn": 0.01, "L_a": 0.005,
          "h_max": 2e-4, "theta0": 0.4}


def open_loop(plant_line: str, params: dict | None = None, extra: str = "") -> str:
    times, u_r, u_l, t = [], [], [], 0
    for n, a, b in SCHEDULE:
        times.append(round(t * 0.02, 10))
        u_r.append(a)
        u_l.append(b)
        t += n
    params = PARAMS if params is None else params
    ptxt = ", ".join(f"{k} = {v!r}" for k, v in params.items())
    return f"""
name = "open_loop"
connections = [["driver.u_r", "plant.u_r"], ["driver.u_l", "plant.u_l"]]
[simulation]
stop_time = {N_STEPS * 0.02:.10g}
base_step = 0.02
[components.driver]
type = "components.sources:Schedule"
step = 0.02
parameters = {{ times = {times}, u_r = {u_r}, u_l = {u_l} }}
[components.plant]
{plant_line}
step = 0.02
parameters = {{ {ptxt} }}
{extra}
"""


def libcosim_schedule() -> list[tuple[int, dict]]:
    """:data:`SCHEDULE` as :func:`libcosim_reference.simulate` takes it."""
    return [(n, {"u_r": a, "u_l": b}) for n, a, b in SCHEDULE]


def run_text(tmp_path: Path, text: str, name: str = "s.toml"):
    """Run the scenario ``text`` through the API, its FMUs in this process (the tests of
    retries below keep the default, an FMU file in a process of its own)."""
    p = write_scenario(tmp_path, text, name=Path(name).stem, isolation="none")
    sim = Simulation.from_file(p)
    return sim, sim.run(progress=False)


def test_open_loop_equals_libcosim(tmp_path, wmr_fmu):
    pytest.importorskip("libcosimpy")
    _, res = run_text(tmp_path, open_loop(f'fmu = "{wmr_fmu}"'))
    assert res.ok
    cosim = np.array(libcosim.simulate(wmr_fmu, 0.02, OUTPUTS, libcosim_schedule(),
                                       start=PARAMS)["rows"])
    # libcosim's row k is after step k, i.e. time (k + 1) h: the orchestrator's row k + 1.
    ours = np.column_stack([res[f"plant.{o}"][1:] for o in OUTPUTS])
    assert ours.shape == cosim.shape
    np.testing.assert_allclose(ours, cosim, rtol=0, atol=1e-9)
    assert np.max(np.abs(res["plant.v"])) > 1.0


def test_fmu_and_python_plant_agree(tmp_path, wmr_fmu):
    params = {k: v for k, v in PARAMS.items() if k != "L_a"} | {"h_max": 0.002}
    _, fmu = run_text(tmp_path, open_loop(f'fmu = "{wmr_fmu}"', params), "a.toml")
    _, py = run_text(tmp_path, open_loop('type = "components.plants:PythonRobotPlant"', params),
                     "b.toml")
    for o in ("x", "y", "theta", "v", "omega"):
        np.testing.assert_allclose(fmu[f"plant.{o}"], py[f"plant.{o}"], rtol=0, atol=1e-9)


def test_builtin_name_and_unicycle_swap(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # built-in FMUs come from the cache, never from here
    params = {"h_max": 0.002}
    _, wmr = run_text(tmp_path, open_loop('fmu = "wmr"', params), "a.toml")
    _, uni = run_text(tmp_path, open_loop('fmu = "unicycle"', params), "b.toml")
    assert not (tmp_path / "build").exists()
    assert wmr.ok and uni.ok
    # Both plants follow the same voltages: same first leg steady speed (no Coriolis in
    # the unicycle, so only roughly).
    assert wmr["plant.v"][24] == pytest.approx(uni["plant.v"][24], rel=0.05)
    assert not np.array_equal(wmr["plant.x"], uni["plant.x"])


def _renamed_fmu(src: Path, dst: Path, renames: dict[str, str]) -> Path:
    """A 'foreign' FMU: WMR with other variable names in its model description."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                for a, b in renames.items():
                    text = text.replace(f'name="{a}"', f'name="{b}"')
                data = text.encode()
            zout.writestr(item, data)
    return dst


def test_foreign_fmu_through_map(tmp_path, wmr_fmu):
    renames = {"u_r": "V_right", "u_l": "V_left", "x": "pos_x", "m_c": "body_mass"}
    foreign = _renamed_fmu(wmr_fmu, tmp_path / "Foreign.fmu", renames)
    params = {"h_max": 0.002, "m_c": 30.0}
    mapping = 'map = { u_r = "V_right", u_l = "V_left", x = "pos_x", m_c = "body_mass" }'
    _, ref = run_text(tmp_path, open_loop(f'fmu = "{wmr_fmu}"', params), "a.toml")
    _, res = run_text(tmp_path, open_loop(f'fmu = "{foreign}"\n{mapping}', params), "b.toml")
    assert res.ok
    np.testing.assert_array_equal(res["plant.x"], ref["plant.x"])
    # Without the map the same scenario is refused before it runs.
    p = tmp_path / "c.toml"
    p.write_text(open_loop(f'fmu = "{foreign}"', params))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2


def test_unknown_fmu_parameter_and_variable(tmp_path, wmr_fmu, capsys):
    p = tmp_path / "bad.toml"
    p.write_text(open_loop(f'fmu = "{wmr_fmu}"', {"mass": 3.0}))
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert "components.plant.parameters.mass" in err and "no parameter" in err
    p.write_text(open_loop(f'fmu = "{wmr_fmu}"', {}).replace('"plant.u_l"]]', '"plant.volt"]]'))
    assert main(["run", str(p)]) == 2
    assert "has no input 'volt'" in capsys.readouterr().err
    p.write_text(open_loop(f'fmu = "{wmr_fmu}"', {}, 'map = { x = "nothere" }'))
    assert main(["run", str(p)]) == 2
    assert "components.plant.map.x" in capsys.readouterr().err


def test_not_an_fmu_and_wrong_platform(tmp_path, wmr_fmu, capsys):
    bogus = tmp_path / "bogus.fmu"
    bogus.write_text("not a zip")
    p = tmp_path / "bad.toml"
    p.write_text(open_loop(f'fmu = "{bogus}"', {}))
    assert main(["run", str(p)]) == 2
    assert "not an FMU" in capsys.readouterr().err
    other = tmp_path / "Win.fmu"
    with zipfile.ZipFile(wmr_fmu) as zin, zipfile.ZipFile(other, "w") as zout:
        for item in zin.infolist():
            name = item.filename.replace("binaries/linux64/WMR.so", "binaries/win64/WMR.dll")
            zout.writestr(name, zin.read(item.filename))
    p.write_text(open_loop(f'fmu = "{other}"', {}))
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert "no binary for this platform" in err and "win64" in err
    p.write_text(open_loop(f'fmu = "{tmp_path / "missing.fmu"}"', {}))
    assert main(["run", str(p)]) == 2
    assert "no such FMU file" in capsys.readouterr().err


def test_fmu_instances_are_independent_in_one_master(tmp_path, wmr_fmu):
    text = open_loop(f'fmu = "{wmr_fmu}"', {"h_max": 0.002}) + f"""
[components.plant2]
fmu = "{wmr_fmu}"
step = 0.04
parameters = {{ h_max = 0.002, m_c = 50.0 }}
"""
    text = text.replace('connections = [', 'connections = [["driver.u_r", "plant2.u_r"], '
                        '["driver.u_l", "plant2.u_l"], ')
    sim, res = run_text(tmp_path, text)
    assert res.ok
    assert not np.allclose(res["plant.v"], res["plant2.v"])
    shutil.rmtree(tmp_path / "unused", ignore_errors=True)


def test_failed_fmu_step_is_retried_from_the_saved_state(tmp_path, wmr_fmu):
    """A step that fails after having moved the FMU is redone from the saved state in
    sub-steps; the results equal a run without the fault, and an event says so."""
    params = {"h_max": 0.001}
    _, clean = run_text(tmp_path, open_loop(f'fmu = "{wmr_fmu}"', params), "a.toml")
    p = tmp_path / "b.toml"
    p.write_text(open_loop(f'fmu = "{wmr_fmu}"\nretries = 2', params))
    sim = Simulation.from_file(p)
    sim.initialize()
    plant = sim.system.components["plant"]
    real_step, calls = plant.backend.do_step, {"n": 0}

    def flaky(t, h, rollback=False):
        calls["n"] += 1
        if calls["n"] == 40:  # the 40th call advances the FMU, then reports a failure
            real_step(t, h, rollback)
            raise FmiError("fmi2DoStep", 3, "injected fault")
        return real_step(t, h, rollback)

    plant.backend.do_step = flaky
    res = sim.run(progress=False)
    assert res.ok
    for o in ("x", "y", "theta", "v", "omega"):
        np.testing.assert_allclose(res[f"plant.{o}"], clean[f"plant.{o}"], rtol=0, atol=1e-12)
    ev = [e for e in res.metrics["events"] if e["kind"] == "fmu_step_retried"]
    assert len(ev) == 1 and ev[0]["component"] == "plant"
    assert ev[0]["time"] == pytest.approx(39 * 0.02) and "injected fault" in ev[0]["message"]


def test_retries_are_bounded(tmp_path, wmr_fmu):
    p = tmp_path / "s.toml"
    p.write_text(open_loop(f'fmu = "{wmr_fmu}"\nretries = 3', {"h_max": 0.001}))
    sim = Simulation.from_file(p)
    sim.initialize()
    plant = sim.system.components["plant"]
    real_step, calls = plant.backend.do_step, {"n": 0}

    def broken(t, h, rollback=False):
        calls["n"] += 1
        if t >= 0.5 - 1e-9:
            raise FmiError("fmi2DoStep", 3, "permanent fault")
        return real_step(t, h, rollback)

    plant.backend.do_step = broken
    res = sim.run(progress=False)
    assert not res.ok and "still failing after 3 retries" in res.error
    assert res.time[-1] == pytest.approx(0.5)
    # 25 good steps; at t = 0.5 the step and each of the 3 retries fail on their first call
    assert calls["n"] == 25 + 1 + 3


@pytest.mark.parametrize("value, needle", [(-1, "0 to 10"), (11, "0 to 10"), ("2", "0 to 10")])
def test_bad_retries_value(tmp_path, wmr_fmu, capsys, value, needle):
    p = tmp_path / "s.toml"
    p.write_text(open_loop(f'fmu = "{wmr_fmu}"\nretries = {value!r}'.replace("'", '"'), {}))
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert "components.plant.retries" in err and needle in err


def test_pythonfmu_unicycle_open_loop_equals_libcosim(tmp_path):
    """Interoperability across toolchains: the PythonFMU-built plant gives the same
    outputs in the orchestrator (FMPy) and in libcosim."""
    pytest.importorskip("libcosimpy")
    pytest.importorskip("pythonfmu")
    from wmr_fmus.build import ensure_fmu

    fmu = ensure_fmu("unicycle", tmp_path / "fmus")
    params = {"h_max": 0.002, "theta0": 0.4}
    _, res = run_text(tmp_path, open_loop(f'fmu = "{fmu}"', params))
    assert res.ok
    outs = ["x", "y", "theta", "v", "omega"]
    cosim = np.array(libcosim.simulate(fmu, 0.02, outs, libcosim_schedule(),
                                       start=params)["rows"])
    ours = np.column_stack([res[f"plant.{o}"][1:] for o in outs])
    np.testing.assert_allclose(ours, cosim, rtol=0, atol=1e-9)
    assert np.max(np.abs(res["plant.v"])) > 1.0
