"""One BLAS thread while simulating (orchestrator/hosting/blas.py).

A Simulation runs BLAS on one thread from its construction until its results are final,
and restores the earlier thread counts after; a user who set a thread count keeps it;
isolated Python components start with one BLAS thread.
"""

from __future__ import annotations

import pytest
from wmr_cosim import Simulation, load_scenario
from wmr_cosim.errors import ScenarioError
from wmr_cosim.hosting import blas

threadpoolctl = pytest.importorskip("threadpoolctl")


def blas_threads() -> set[int]:
    """Thread counts of numpy's BLAS (the limit covers the libraries loaded when a
    simulation first asks; numpy's always is)."""
    got = {i["num_threads"] for i in threadpoolctl.threadpool_info()
           if i["user_api"] == "blas" and "numpy" in i["filepath"]}
    if not got:
        pytest.skip("numpy's BLAS is not a library of its own here")
    return got


@pytest.fixture
def no_user_choice(monkeypatch):
    for name in blas.ENV:
        monkeypatch.delenv(name, raising=False)


@pytest.fixture
def two_threads():
    """BLAS on two threads, as on a 2-core machine by default (restored after)."""
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        yield


def short_case1():
    return load_scenario("paper_case1", ["simulation.stop_time=0.4"])


def test_one_thread_from_construction_to_the_results(no_user_choice, two_threads):
    sim = Simulation(short_case1(), plots=False)
    assert blas_threads() == {1}
    res = sim.run(progress=False)
    assert res.ok, res.error
    assert blas_threads() == {2}
    sim.close()  # releasing twice gives nothing back twice
    assert blas_threads() == {2}


def test_the_last_simulation_restores(no_user_choice, two_threads):
    a = Simulation(short_case1(), plots=False)
    b = Simulation(short_case1(), plots=False)
    a.run(progress=False)
    assert blas_threads() == {1}  # b still runs
    b.run(progress=False)
    assert blas_threads() == {2}


def test_a_failed_construction_gives_the_limit_back(no_user_choice, two_threads):
    sc = load_scenario("paper_case1", ['components.controller.type="os:system"'])
    with pytest.raises(ScenarioError, match="not allowed"):
        Simulation(sc, plots=False)
    assert blas_threads() == {2}


def test_a_thread_count_the_user_chose_is_kept(monkeypatch, two_threads):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    sim = Simulation(short_case1(), plots=False)
    assert blas_threads() == {2}
    sim.run(progress=False)
    assert blas_threads() == {2}


def test_a_system_of_fmus_alone_is_left_alone(no_user_choice, two_threads, tmp_path):
    sc = tmp_path / "fmus.toml"
    sc.write_text('name = "fmus"\n[simulation]\nstop_time = 0.1\nbase_step = 0.02\n'
                  '[components.plant]\nfmu = "wmr"\nstep = 0.02\n')
    sim = Simulation(load_scenario(sc), plots=False)
    assert blas_threads() == {2}
    assert sim.run(progress=False).ok
    assert blas_threads() == {2}


def test_python_components_in_processes_of_their_own_leave_this_one_alone(
        no_user_choice, two_threads):
    sc = load_scenario("paper_case1", ["simulation.stop_time=0.4",
                                       'components.controller.isolation="process"',
                                       'components.reference.isolation="process"'])
    assert not blas.needed(sc)
    assert blas.needed(short_case1())


def test_component_processes_get_one_thread():
    env = blas.child_environment({"PATH": "/bin"})
    assert all(env[name] == "1" for name in blas.ENV) and env["PATH"] == "/bin"
    chosen = blas.child_environment({"OMP_NUM_THREADS": "4"})
    assert chosen == {"OMP_NUM_THREADS": "4"}
