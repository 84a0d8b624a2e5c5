"""Many FMUs per tick: the C batch stepper and its threads (wmr_cosim.hosting.fmi.native).

Stepping the co-simulation FMUs of one rate in one C call per thread must change nothing
but the speed: every recorded value equals the one-at-a-time Python path bit for bit, for
Jacobi and Gauss-Seidel, one thread or several. Instances of an FMU file that is not known
to be reentrant must never step at the same moment (Overlap2 of the test kit counts it).
"""

from __future__ import annotations

import numpy as np
import pytest
from cli_runner import run_cli
from wmr_cosim.cli.main import main
from wmr_cosim.hosting.fmi import native


def fleet(tmp_path, n: int, *, algorithm: str = "jacobi", workers="auto", fmu: str = "wmr",
          extra: str = "", name: str = "fleet") -> str:
    """A scenario of ``n`` WMR plants, each driven by its own voltage schedule and with its
    own mass, so that a mix-up between instances would show."""
    times = [0.0, 0.4, 0.9]
    outs = []
    for i in range(n):
        outs.append(f"r{i} = [{6.0 + i}, {-2.0 + 0.5 * i}, 3.0]")
        outs.append(f"l{i} = [{3.0 - 0.25 * i}, 4.0, {-1.0 - i}]")
    conns = ", ".join(f'["drive.r{i}", "p{i}.u_r"], ["drive.l{i}", "p{i}.u_l"]'
                      for i in range(n))
    workers_line = f'workers = "{workers}"' if workers == "auto" else f"workers = {workers}"
    lines = [f'name = "{name}"', f"connections = [{conns}]", "[simulation]",
             "stop_time = 1.2", "base_step = 0.02", f'algorithm = "{algorithm}"',
             workers_line, "[components.drive]", 'type = "components.sources:Schedule"',
             "step = 0.1", f"parameters = {{ times = {times}, {', '.join(outs)} }}"]
    for i in range(n):
        lines += [f"[components.p{i}]", f'fmu = "{fmu}"', "step = 0.02",
                  f"parameters = {{ m_c = {30.0 + 2.0 * i} }}", extra]
    p = tmp_path / f"{name}.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


@pytest.fixture
def python_path(monkeypatch):
    """Make the master step every FMU from Python, as without a C compiler."""
    def off():
        monkeypatch.setattr(native, "stepper", lambda: None)
    return off


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_batch_stepping_is_bit_identical_to_one_at_a_time(tmp_path, python_path, algorithm):
    path = fleet(tmp_path, 10, algorithm=algorithm, workers=2)
    r = run_cli(path, tmp_path / "batched")
    t, batched, m = r.time, r.signals, r.metrics
    assert r.code == 0 and m["completed"]
    [group] = m["batch_stepping"]
    assert sorted(group["components"]) == sorted(f"p{i}" for i in range(10))
    assert group["threads"] == 2 and group["step"] == pytest.approx(0.02)

    r1 = run_cli(fleet(tmp_path, 10, algorithm=algorithm, workers=1, name="one"),
                 tmp_path / "one")
    one_thread = r1.signals
    assert r1.code == 0 and r1.metrics["batch_stepping"][0]["threads"] == 1

    python_path()
    r2 = run_cli(fleet(tmp_path, 10, algorithm=algorithm, workers=2, name="plain"),
                 tmp_path / "plain")
    t2, plain = r2.time, r2.signals
    assert r2.code == 0 and r2.metrics["batch_stepping"] == []
    np.testing.assert_array_equal(t, t2)
    assert set(batched) == set(plain) == set(one_thread)
    for key in plain:
        np.testing.assert_array_equal(batched[key], plain[key], err_msg=key)
        np.testing.assert_array_equal(one_thread[key], plain[key], err_msg=key)
    # the instances really differ, so a mix-up would have shown
    assert len({float(batched[f"p{i}.x"][-1]) for i in range(10)}) == 10


def test_fmi3_plants_are_batched_too(tmp_path, python_path):
    r = run_cli(fleet(tmp_path, 8, fmu="wmr3", workers=2), tmp_path / "b")
    batched, m = r.signals, r.metrics
    assert r.code == 0 and len(m["batch_stepping"][0]["components"]) == 8
    python_path()
    r2 = run_cli(fleet(tmp_path, 8, fmu="wmr3", name="p"), tmp_path / "p")
    plain = r2.signals
    assert r2.code == 0
    for key in plain:
        np.testing.assert_array_equal(batched[key], plain[key], err_msg=key)


def test_isolated_plants_are_batched_with_the_others(tmp_path, python_path):
    """Two of four plants in processes of their own: their steps are requests the batch
    stepper posts before stepping the two in this process and collects after; every value
    equals the all-in-process, one-at-a-time run."""
    text = open(fleet(tmp_path, 4, workers=2, name="mixed")).read()
    for i in (1, 3):
        text = text.replace(f"[components.p{i}]\n", f'[components.p{i}]\nisolation = "process"\n')
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(text)
    r = run_cli(mixed, tmp_path / "b")
    t, batched, m = r.time, r.signals, r.metrics
    assert r.code == 0 and m["completed"]
    [group] = m["batch_stepping"]
    assert sorted(group["components"]) == ["p0", "p1", "p2", "p3"]
    python_path()
    r2 = run_cli(fleet(tmp_path, 4, name="plain"), tmp_path / "p")
    t2, plain = r2.time, r2.signals
    assert r2.code == 0
    np.testing.assert_array_equal(t, t2)
    for key in plain:
        np.testing.assert_array_equal(batched[key], plain[key], err_msg=key)
    assert len({float(batched[f"p{i}.x"][-1]) for i in range(4)}) == 4


def test_auto_workers_keep_small_systems_on_one_thread(tmp_path):
    r = run_cli(fleet(tmp_path, 3), tmp_path / "out")
    m = r.metrics
    assert r.code == 0 and m["batch_stepping"][0]["threads"] == 1


def overlap_system(tmp_path, overlap_fmu, n: int, thread_safe: bool | None) -> str:
    safe = "" if thread_safe is None else f"thread_safe = {str(thread_safe).lower()}"
    lines = ['name = "overlap"', "[simulation]", "stop_time = 0.2", "base_step = 0.01",
             "workers = 2"]
    for i in range(n):
        lines += [f"[components.o{i}]", f'fmu = "{overlap_fmu}"', "step = 0.01",
                  'isolation = "none"', f"parameters = {{ u = {1.0 + i}, hold_us = 300 }}",
                  safe]
    p = tmp_path / f"overlap-{thread_safe}.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def test_fmu_not_known_to_be_reentrant_never_steps_concurrently(tmp_path, test_fmu):
    f = test_fmu("Overlap2")
    r = run_cli(overlap_system(tmp_path, f, 8, None), tmp_path / "out")
    t, sig, m = r.time, r.signals, r.metrics
    assert r.code == 0 and m["completed"]
    assert len(m["batch_stepping"][0]["components"]) == 8
    assert max(sig[f"o{i}.overlap"].max() for i in range(8)) == 1.0
    for i in range(8):  # y = (1 + i) t exactly, on every row
        np.testing.assert_allclose(sig[f"o{i}.y"], (1.0 + i) * t, rtol=0, atol=1e-12)


def test_thread_safe_fmu_steps_on_two_threads_at_once(tmp_path, test_fmu):
    """The other side of the test above: declared reentrant, the same instances do run
    concurrently, so the counter can see it."""
    f = test_fmu("Overlap2")
    r = run_cli(overlap_system(tmp_path, f, 8, True), tmp_path / "out")
    t, sig, m = r.time, r.signals, r.metrics
    assert r.code == 0 and m["batch_stepping"][0]["threads"] == 2
    assert max(sig[f"o{i}.overlap"].max() for i in range(8)) == 2.0
    for i in range(8):
        np.testing.assert_allclose(sig[f"o{i}.y"], (1.0 + i) * t, rtol=0, atol=1e-12)


def test_failing_fmu_in_a_batch_is_named(tmp_path, test_fmu):
    """Faults2 mode 5 returns fmi2Error at t >= 0.5 from inside the batch: the run ends
    with exit 1 naming that component and time, rows before it kept."""
    f, ok = test_fmu("Faults2"), test_fmu("Overlap2")
    lines = ['name = "fault"', "[simulation]", "stop_time = 1.0", "base_step = 0.1",
             "workers = 2"]
    for i in range(7):
        lines += [f"[components.o{i}]", f'fmu = "{ok}"', "step = 0.1", 'isolation = "none"',
                  "parameters = { hold_us = 0 }"]
    lines += ["[components.bad]", f'fmu = "{f}"', "step = 0.1", 'isolation = "none"',
              "parameters = { mode = 5, fault_time = 0.5 }"]
    p = tmp_path / "fault.toml"
    p.write_text("\n".join(lines) + "\n")
    r = run_cli(p, tmp_path / "out")
    assert r.code == 1
    assert r.metrics["completed"] is False
    assert "bad" in r.metrics["error"] and "0.5" in r.metrics["error"]
    assert r.time[-1] == pytest.approx(0.5)


def test_workers_key_checked(tmp_path):
    p = fleet(tmp_path, 2, workers=0)
    assert main(["run", p, "--out", str(tmp_path / "o"), "--no-plots"]) == 2


def test_thread_safe_key_checked(tmp_path):
    p = fleet(tmp_path, 2, extra='thread_safe = "yes"')
    assert main(["run", p, "--out", str(tmp_path / "o"), "--no-plots"]) == 2
