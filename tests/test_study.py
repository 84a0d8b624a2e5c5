"""Parameter studies (``wmr-cosim sweep``) on Dask clusters of worker processes.

The runs are short (paper case 1 for 1 s with the LQR baseline, whose set-up is quick;
the kit's Faults2 FMU for the crashes), so each test takes seconds, most of it starting
the cluster's worker processes.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

pytest.importorskip("distributed")

from wmr_cosim import Simulation  # noqa: E402
from wmr_cosim.cli.main import main  # noqa: E402
from wmr_cosim.errors import ScenarioError  # noqa: E402

from wmr_experiments.engine import CLUSTER_CONFIG, RunTask, cluster, run_many  # noqa: E402
from wmr_experiments.study import load_study, run_study, toml_value  # noqa: E402

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX processes")

LQR = ['components.controller.type="components.baseline:LQRBaseline"',
       'components.controller.parameters={ T = 0.1, u_min = -12.0, u_max = 12.0 }']

SMALL = f'''
name = "small"
scenario = "paper_case1"
samples = 3
seed = 7
stop_time = 1.0
set = {json.dumps(LQR + ["simulation.settle_time=0.2"])}
metrics_from = {{ onset = 0.5 }}
plots = false

[variants.lqr]
[variants.lqr_soft]
"components.controller.parameters.R" = [0.5, 0.5]

[vary]
"components.plant.parameters.m_c" = {{ uniform = [25.2, 46.8] }}
"components.plant.parameters.K1" = {{ normal = [7.2, 0.4] }}
"components.plant.parameters.F_v_lin" = {{ choice = [4.0, 5.0, 6.0] }}
'''


def write(tmp_path: Path, text: str, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def client():
    """A local cluster of 2 worker processes for the API-level tests."""
    with cluster(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def client1():
    """A local cluster of 1 worker process."""
    with cluster(workers=1) as c:
        yield c


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """The small study through the command on 2 workers: (study file, output folder)."""
    tmp = tmp_path_factory.mktemp("small")
    study = write(tmp, SMALL.replace("plots = false", "plots = true"))
    out = tmp / "out2"
    assert main(["sweep", str(study), "--out", str(out), "--workers", "2"]) == 0
    return study, out


# -- end to end ----------------------------------------------------------------------
def test_small_study_end_to_end_on_two_workers(small_run):
    study, out = small_run
    rows = read_rows(out / "runs.csv")
    assert [int(r["run"]) for r in rows] == list(range(6))
    header = list(rows[0])
    assert header[:7] == ["run", "sample", "variant", "components.plant.parameters.m_c",
                          "components.plant.parameters.K1",
                          "components.plant.parameters.F_v_lin", "status"]
    assert header[7] == "error"
    for col in ("mse_position", "mse_velocity", "mse_position_onset", "max_abs_u"):
        assert col in header
    assert "wall_time_s" not in header  # machine-dependent: timings.csv
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows)
    assert [r["variant"] for r in rows] == ["lqr", "lqr_soft"] * 3
    # common random numbers: sample s has the same plant in both variants
    for a, b in zip(rows[::2], rows[1::2]):
        assert a["components.plant.parameters.m_c"] == b["components.plant.parameters.m_c"]
        assert a["mse_position"] != b["mse_position"]
    assert all(25.2 <= float(r["components.plant.parameters.m_c"]) <= 46.8 for r in rows)
    assert {r["components.plant.parameters.F_v_lin"] for r in rows} <= {"4.0", "5.0", "6.0"}

    import pyarrow.parquet as pq

    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert len(table) == 6 and table[3]["run"] == 3
    assert table[3]["mse_position"] == float(rows[3]["mse_position"])
    assert table[3]["variant"] == "lqr_soft"

    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["failed"] == 0 and summary["complete"]
    assert summary["workers"] == 2
    assert [p["label"] for p in summary["grid_points"]] == ["lqr", "lqr_soft"]
    stats = summary["grid_points"][0]["metrics"]["mse_position"]
    assert stats["n"] == 3 and stats["median"] <= stats["p90"] <= stats["max"]
    md = (out / "summary.md").read_text()
    assert "## mse_position" in md and "| lqr_soft | 3 | 0 |" in md
    for png in ("distributions.png", "scatter_mse_position.png",
                "scatter_mse_position_onset.png"):
        assert (out / png).stat().st_size > 1000, png
    timings = read_rows(out / "timings.csv")
    assert len({t["worker"] for t in timings}) >= 1 and float(timings[0]["seconds"]) > 0
    assert not (out / "runs").exists()  # keep_signals = false


def test_study_json_set_list_repeats_a_run_exactly(small_run):
    study, out = small_run
    spec = json.loads((out / "study.json").read_text())
    run = spec["runs"][3]
    row = read_rows(out / "runs.csv")[3]
    res = Simulation.from_file(spec["scenario"], overrides=run["overrides"]).run(progress=False)
    assert repr(res.metrics["mse_position"]) == row["mse_position"]


def test_runs_are_the_same_on_one_and_two_workers(small_run, tmp_path, client1):
    study, out2 = small_run
    out1 = tmp_path / "out1"
    assert run_study(study, out1, client=client1, progress=False)["workers"] == 1
    assert (out1 / "runs.csv").read_bytes() == (out2 / "runs.csv").read_bytes()


def test_draws_come_from_the_seed_alone(tmp_path):
    a = load_study(write(tmp_path, SMALL))
    b = load_study(write(tmp_path, SMALL, "b.toml"))
    assert [r.overrides for r in a.runs] == [r.overrides for r in b.runs]
    more = load_study(write(tmp_path, SMALL.replace("samples = 3", "samples = 5"), "c.toml"))
    assert [r.overrides for r in more.runs[:6]] == [r.overrides for r in a.runs]
    other = load_study(write(tmp_path, SMALL.replace("seed = 7", "seed = 8"), "d.toml"))
    assert other.runs[0].values != a.runs[0].values


# -- failures are rows ---------------------------------------------------------------
def test_bad_draws_are_failed_rows(tmp_path, client):
    text = SMALL.replace('"components.plant.parameters.K1" = { normal = [7.2, 0.4] }',
                         '"components.plant.parameters.m_c" = { choice = [36.0, -5.0] }\n'
                         '"simulation.base_step" = { choice = [0.02, -0.02] }')
    text = text.replace('"components.plant.parameters.m_c" = { uniform = [25.2, 46.8] }\n', "")
    text = text.replace("samples = 3", "samples = 5").replace("seed = 7", "seed = 3")
    text = text.replace('[variants.lqr_soft]\n"components.controller.parameters.R" = [0.5, 0.5]\n',
                        "")
    study = load_study(write(tmp_path, text))
    summary = run_study(study, tmp_path / "out", client=client, progress=False)
    rows = read_rows(tmp_path / "out" / "runs.csv")
    assert len(rows) == 5 and summary["finished"] == 5
    for r in rows:
        bad_mass = r["components.plant.parameters.m_c"] == "-5.0"
        bad_step = r["simulation.base_step"] == "-0.02"
        assert (r["status"] == "failed") == (bad_mass or bad_step), r
        if bad_step:
            assert "the drawn scenario is invalid" in r["error"]
            assert "simulation.base_step" in r["error"]
        elif bad_mass:
            assert "m_c" in r["error"], r["error"]
    assert any(r["status"] == "ok" for r in rows)
    assert summary["failed"] == sum(r["status"] == "failed" for r in rows) > 0
    assert "## Failures" in (tmp_path / "out" / "summary.md").read_text()


def test_a_crashing_fmu_costs_only_its_run_with_either_isolation(tmp_path, test_fmu, client):
    fmu = test_fmu("Faults2")
    scenario = write(tmp_path, f'''name = "faults"
[simulation]
stop_time = 1.0
base_step = 0.1
[components.f]
fmu = "{fmu}"
step = 0.1
parameters = {{ mode = 1, fault_time = 0.5 }}
''', "faults.toml")
    study = write(tmp_path, f'''scenario = "{scenario.name}"
plots = false
samples = 4
seed = 2
[grid]
"components.f.isolation" = ["none", "process"]
[vary]
"components.f.parameters.fault_time" = {{ choice = [0.5, 5.0] }}
''')
    summary = run_study(study, tmp_path / "out", client=client, progress=False)
    client.wait_for_workers(2, timeout=60)  # the cluster survived: its nanny restarted
    rows = read_rows(tmp_path / "out" / "runs.csv")
    assert len(rows) == 8 and summary["complete"]
    crashed = [r for r in rows if r["components.f.parameters.fault_time"] == "0.5"]
    assert crashed and len(crashed) < 8
    for r in rows:
        if r["components.f.parameters.fault_time"] == "5.0":
            assert r["status"] == "ok", r
            assert float(r["end_time"]) == 1.0
        elif r["components.f.isolation"] == "none":
            assert r["status"] == "failed" and "KilledWorker" in r["error"], r
            assert "worker process running it died" in r["error"]
        else:
            assert r["status"] == "failed" and "SIGSEGV" in r["error"], r
            assert float(r["end_time"]) == 0.5  # the metrics up to the crash


# -- resume --------------------------------------------------------------------------
def test_resume_runs_only_the_missing_runs(tmp_path, client):
    study = write(tmp_path, SMALL.replace("samples = 3", "samples = 2"))
    out = tmp_path / "out"
    first = run_study(study, out, client=client, progress=False)
    assert first["executed"] == 4
    full = (out / "runs.csv").read_bytes()
    lines = full.decode().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:3]))  # header and runs 0, 1
    again = run_study(study, out, client=client, progress=False, resume=True)
    assert again["executed"] == 2 and again["finished"] == 4
    assert (out / "runs.csv").read_bytes() == full
    # all there: nothing to run
    assert run_study(study, out, client=client, progress=False, resume=True)["executed"] == 0
    # more samples: only the new ones run, the old draws stay
    bigger = write(tmp_path, SMALL, "bigger.toml")
    grown = run_study(bigger, out, client=client, progress=False, resume=True)
    assert grown["executed"] == 2 and grown["finished"] == 6
    assert (out / "runs.csv").read_bytes().startswith(full[:-1])


def test_resume_refuses_the_rows_of_another_study(tmp_path, capsys):
    study = write(tmp_path, SMALL.replace("samples = 3", "samples = 1"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text(
        "run,sample,variant,components.plant.parameters.m_c,components.plant.parameters.K1,"
        "components.plant.parameters.F_v_lin,status,error\n0,0,lqr,30.0,7.0,5.0,ok,\n")
    assert main(["sweep", str(study), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "runs.csv" in err and "components.plant.parameters.m_c" in err
    assert "another study" in err


# -- bad study files -----------------------------------------------------------------
BASE = 'scenario = "paper_case1"\nsamples = 2\n'
HOSTILE = 'components.e = { type = "os:system", step = 0.1 }'
NOT_ALLOWED = "module 'os' is not allowed"
BAD = {
    "unknown key": (BASE + "sample = 3\n", "sample: unknown key"),
    "no scenario": ("samples = 2\n", "scenario: missing"),
    "no such scenario": ('scenario = "nope.toml"\n', "scenario: 'nope.toml'"),
    "samples": ('scenario = "paper_case1"\nsamples = 0\n', "samples: expected a whole number"),
    "seed": (BASE + 'seed = "one"\n', "seed: expected a whole number"),
    "set": (BASE + 'set = ["simulation.stop_time"]\n', "set[0]: expected \"key=value\""),
    "stop_time": (BASE + "stop_time = -1.0\n", "stop_time: expected a time > 0"),
    "distribution": (BASE + '[vary]\n"components.plant.parameters.m_c" = { unifrom = [1, 2] }\n',
                     'vary."components.plant.parameters.m_c": expected one distribution'),
    "uniform bounds": (BASE + '[vary]\n"components.plant.parameters.m_c" = '
                       '{ uniform = [2.0, 1.0] }\n',
                       'vary."components.plant.parameters.m_c".uniform: expected low < high'),
    "normal spread": (BASE + '[vary]\n"components.plant.parameters.m_c" = '
                      '{ normal = [36.0, -1.0] }\n',
                      'vary."components.plant.parameters.m_c".normal: expected a spread'),
    "normal args": (BASE + '[vary]\n"components.plant.parameters.m_c" = { normal = [36.0] }\n',
                    'vary."components.plant.parameters.m_c".normal: expected two numbers'),
    "grid list": (BASE + '[grid]\n"simulation.algorithm" = "jacobi"\n',
                  'grid."simulation.algorithm": expected a non-empty list'),
    "grid invalid": (BASE + '[grid]\n"simulation.algorithm" = ["gauss-seidel", "sideways"]\n',
                     'grid."simulation.algorithm": grid point [algorithm=sideways]'),
    "not a scenario path": (BASE + '[grid]\n"plant.m_c" = [1.0]\n',
                            "grid.\"plant.m_c\": 'plant' is not a key of a scenario"),
    "FMU parameter": (BASE + '[vary]\n"components.plant.parameters.m_cc" = '
                      '{ uniform = [1.0, 2.0] }\n',
                      'vary."components.plant.parameters.m_cc": the FMU of component '
                      "'plant'"),
    "both": (BASE + '[grid]\n"components.plant.parameters.m_c" = [30.0]\n[vary]\n'
             '"components.plant.parameters.m_c" = { uniform = [1.0, 2.0] }\n',
             'vary."components.plant.parameters.m_c": is in [grid] too'),
    "bare variant key": (BASE + '[variants.a]\ncomponents.controller.type = "x:Y"\n',
                         'variants.a."components": would replace the whole [components]'),
    "variant invalid": (BASE + '[variants.a]\n"simulation.base_step" = -1.0\n',
                        'variants.a."simulation.base_step": grid point [a]'),
    "metrics_from": (BASE + 'metrics_from = { "on set" = 1.0 }\n',
                     'metrics_from."on set": a window name is a bare key'),
    "key_metrics": (BASE + 'key_metrics = ["mse_posture"]\n',
                    "key_metrics[0]: 'mse_posture' is not a metric"),
    "not TOML": ("scenario = \n", "is not valid TOML"),
    "lognormal overflow": (BASE + '[vary]\n"components.plant.parameters.m_c" = '
                           '{ lognormal = [1000.0, 1.0] }\n',
                           'vary."components.plant.parameters.m_c".lognormal: mu = 1000.0 '
                           "gives a median exp(mu) beyond the largest float"),
    "uniform overflow": (BASE + '[vary]\n"components.plant.parameters.m_c" = '
                         '{ uniform = [-1e308, 1e308] }\n',
                         'vary."components.plant.parameters.m_c".uniform: high - low overflows'),
    "too many runs": ('scenario = "paper_case1"\nsamples = 1000000\n',
                      "samples: 1 grid points x 1000000 samples = 1000000 runs; expected at "
                      "most 100000"),
    # components no run could build: refused before anything runs, whichever key adds them
    "set adds a type": (BASE + f"set = [{json.dumps(HOSTILE)}]\n",
                        ("set[0]: grid point [all]: ", NOT_ALLOWED)),
    "variant type": (BASE + '[variants.a]\n"components.controller.type" = "os:system"\n',
                     ('variants.a."components.controller.type": grid point [a]: ',
                      NOT_ALLOWED)),
    "grid type": (BASE + '[grid]\n"components.controller.type" = ["os:system"]\n',
                  ('grid."components.controller.type": grid point [', NOT_ALLOWED)),
    "vary choice type": (BASE + '[vary]\n"components.controller.type" = { choice = '
                         '["components.baseline:LQRBaseline", "os:system"] }\n',
                         ('vary."components.controller.type".choice[1]: grid point [',
                          NOT_ALLOWED)),
    "grid FMU path": (BASE + '[grid]\n"components.plant.fmu" = ["wmr", "nope.fmu"]\n',
                      ('grid."components.plant.fmu": grid point [fmu=nope.fmu]: ',
                       "no such FMU file")),
    "grid class": (BASE + '[grid]\n"components.controller.type" = '
                   '["components.baseline:NoSuchClass"]\n',
                   ('grid."components.controller.type": grid point [',
                    "has no 'NoSuchClass'")),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_study_files_are_refused_naming_the_key(tmp_path, capsys, case):
    text, expected = BAD[case]
    study = write(tmp_path, text)
    assert main(["sweep", str(study), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {study}: ") and err.count("\n") == 1, err
    for words in expected if isinstance(expected, tuple) else (expected,):
        assert words in err, err
    assert not (tmp_path / "out").exists()


def test_shipped_robustness_study_is_valid():
    study = load_study("robustness_case1")
    assert len(study.runs) == 600 and [p.label for p in study.points] == \
        ["adaptive", "non_adaptive", "lqr"]
    assert all(r.invalid is None for r in study.runs)
    plant = tomllib.loads(Path(study.scenario).read_text())["components"]["plant"]["parameters"]
    for key in study.vary_keys:
        name = key.split(".")[-1]
        vals = [r.values[key] for r in study.runs]
        assert 0.7 * plant[name] <= min(vals) and max(vals) <= 1.3 * plant[name], name


# -- the engine ------------------------------------------------------------------------
def test_each_worker_extracts_an_fmu_once_and_reuses_it(tmp_path, test_fmu, client1):
    fmu = test_fmu("Faults2")
    data = {"name": "f", "simulation": {"stop_time": 0.3, "base_step": 0.1},
            "components": {"f": {"fmu": str(fmu), "step": 0.1, "isolation": "none",
                                 "parameters": {"mode": 0}}}}
    tasks = [RunTask(key=i, data=data, source=str(tmp_path / "x.toml")) for i in range(5)]
    results = run_many(tasks, client=client1, progress=False)
    assert [r.key for r in results] == list(range(5)) and all(r.ok for r in results)
    assert len({r.worker for r in results}) == 1

    def extractions(name=fmu.name):
        from wmr_cosim.hosting.fmi import archive

        return sum(Path(k[0]).name == name for k in archive._cache)

    assert list(client1.run(extractions).values()) == [1]


def test_cluster_settings_contain_a_crash():
    assert CLUSTER_CONFIG["distributed.scheduler.allowed-failures"] == 0


def _worker_environment() -> dict:
    import os

    return {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")}


def test_workers_run_with_one_blas_thread_and_glibc_own_malloc_trimming(client1):
    """Dask's default MALLOC_TRIM_THRESHOLD_=65536 made every run slower in a worker
    than in a plain process; the engine's workers do without it."""
    assert list(client1.run(_worker_environment).values()) == [
        {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1"}]


def _worker_cores() -> int:
    from wmr_cosim.hosting.cores import usable_cores

    return usable_cores()


def test_each_worker_counts_its_share_of_the_cores(client):
    """Two workers on this machine: each counts half the cores (at least one), so that
    their masters' threads and isolated FMUs' spinning do not crowd each other."""
    from wmr_cosim.hosting.cores import usable_cores

    want = max(1, usable_cores() // 2)
    assert list(client.run(_worker_cores).values()) == [want, want]


@pytest.mark.parametrize("value", [0, -3, 1.5, 1e-300, float("inf"), "a \"quoted\"\nline\x7f",
                                   True, [1, "x", [2.5]], {"T": 0.1, "a b": [1, 2]}, {}])
def test_toml_value_reads_back(value):
    assert tomllib.loads(f"v = {toml_value(value)}")["v"] == value


def test_without_dask_the_sweep_is_refused_before_writing_anything(tmp_path, capsys,
                                                                   monkeypatch):
    """Dask missing (the base install): exit 2 naming the extra, and no output folder."""
    import wmr_experiments.engine as engine

    monkeypatch.setattr(engine, "dask_available", lambda: False)
    study = tmp_path / "s.toml"
    study.write_text(BASE)
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out)]) == 2
    assert 'pip install "wmr-cosim[studies]"' in capsys.readouterr().err
    assert not out.exists()


# -- the check of the drawn runs -------------------------------------------------------
def test_parameter_draws_are_checked_once_per_choice_and_grid_point(tmp_path, monkeypatch):
    """A drawn number cannot change a parameter's verdict: a study of parameter draws
    parses each choice value once per grid point, not each run; each run keeps only its
    draws and makes its scenario data when asked (the untouched tables shared)."""
    import wmr_experiments.study as study_module

    calls = []
    real = study_module.parse_scenario
    monkeypatch.setattr(study_module, "parse_scenario",
                        lambda data, source: calls.append(1) or real(data, source))
    study = load_study(write(tmp_path, SMALL.replace("samples = 3", "samples = 500")))
    assert len(study.runs) == 1000 and all(r.invalid is None for r in study.runs)
    points, choices = 2, 3
    assert len(calls) <= points * (2 + choices)  # the grid points' checks and the choices'
    run = study.runs[5]
    data = run.data
    assert data == run.data and data is not run.data
    assert data["components"]["plant"]["parameters"]["m_c"] == run.drawn[
        "components.plant.parameters.m_c"]
    point = study.points[run.point].data
    assert data["components"]["controller"] is point["components"]["controller"]


def test_a_long_check_of_drawn_runs_shows_progress(tmp_path, capsys):
    text = SMALL.replace("samples = 3", "samples = 50").replace(
        '"components.plant.parameters.F_v_lin" = { choice = [4.0, 5.0, 6.0] }',
        '"simulation.settle_time" = { uniform = [0.1, 0.3] }')
    study = load_study(write(tmp_path, text), progress=True)
    lines = capsys.readouterr().err.splitlines()
    assert lines[-2:] == ["small: checked 1 of 100 drawn runs",
                          "small: checked 100 drawn runs"], lines
    assert len(study.runs) == 100


def test_sigterm_during_the_check_is_an_interruption(tmp_path):
    """SIGTERM while a large study is checked: exit 130, as during its runs, and
    nothing written (the default action of SIGTERM gave 143)."""
    import queue
    import signal
    import threading

    from cli_runner import start_command

    text = ('scenario = "paper_case1"\nsamples = 100000\n[vary]\n'
            '"simulation.settle_time" = { uniform = [0.0, 5.0] }\n')
    study = write(tmp_path, text)
    out = tmp_path / "out"
    proc = start_command("sweep", str(study), "--out", str(out))
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stderr], daemon=True).start()
    try:
        first = lines.get(timeout=90)  # the check's first progress line
        assert "drawn runs" in first, first
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=60)
    finally:
        proc.kill()
    rest = []
    while not lines.empty():
        rest.append(lines.get())
    assert code == 130 and "interrupted" in "".join(rest), rest
    assert not out.exists()


# -- what the output files hold --------------------------------------------------------
FORMULAS = ['=HYPERLINK("http://x", "y")', "+cmd", "-x|y", "@SUM(A1)"]


def _tiny(tmp_path: Path) -> Path:
    """A scenario of one voltage schedule (runs in moments)."""
    from scenario_builder import schedule, write_scenario

    return write_scenario(tmp_path, {"components": {"s": schedule(u=[1.0])}}, name="tiny",
                          sim={"stop_time": 0.2, "base_step": 0.1})


def _formula_study(tmp_path: Path) -> Path:
    _tiny(tmp_path)
    variants = "".join(f"[variants.{json.dumps(v)}]\n" for v in FORMULAS)
    return write(tmp_path, 'scenario = "tiny.toml"\nplots = false\nkey_metrics = '
                 '["end_time"]\n' + variants + '[grid]\n"description" = ["=1+2", "-3"]\n')


def test_text_cells_never_reach_a_spreadsheet_as_formulas(tmp_path, client):
    study = _formula_study(tmp_path)
    out = tmp_path / "out"
    run_study(study, out, client=client, progress=False)
    rows = read_rows(out / "runs.csv")
    assert [r["variant"] for r in rows] == ["'" + v for v in FORMULAS for _ in range(2)]
    assert [r["description"] for r in rows] == ["'=1+2", "-3"] * len(FORMULAS)
    assert all(r["status"] == "ok" for r in rows)
    # A | in a name does not break summary.md's table: every row has its 6 columns.
    for line in (out / "summary.md").read_text().splitlines():
        if line.startswith("| ") and "description=" in line:
            assert line.replace("\\|", "").count("|") == 7, line
    assert "| -x\\|y, description=-3 |" in (out / "summary.md").read_text()
    # A formula planted in a row that --resume keeps is written back as text; the study's
    # own values read back as they were.
    text = (out / "runs.csv").read_text()
    head, first, *more = text.splitlines(keepends=True)
    first = first.replace(",ok,", ',failed,"=HYPERLINK(""http://evil"")"', 1)
    (out / "runs.csv").write_text(head + first + "".join(more))
    summary = run_study(study, out, client=client, progress=False, resume=True)
    assert summary["executed"] == 0
    rows = read_rows(out / "runs.csv")
    assert rows[0]["error"] == "'=HYPERLINK(\"http://evil\")" and rows[0]["status"] == "failed"
    assert rows[0]["variant"] == "'" + FORMULAS[0]


# -- bad input found while running: exit 2 naming the file or the address --------------
@pytest.mark.parametrize("field, words", [
    ("x" * 200_000, "runs.csv: line 2: cannot be read (field larger than field limit"),
    ("x" * 3_000_000, "runs.csv: line 2 is longer than 1,048,576 characters"),
], ids=["a field beyond csv's limit", "a line beyond the study's bound"])
def test_resume_refuses_a_runs_csv_no_study_wrote(tmp_path, capsys, field, words):
    study = write(tmp_path, SMALL.replace("samples = 3", "samples = 1"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text(
        "run,sample,variant,components.plant.parameters.m_c,components.plant.parameters.K1,"
        f'components.plant.parameters.F_v_lin,status,error\n0,0,lqr,30.0,7.0,5.0,ok,"{field}"\n')
    assert main(["sweep", str(study), "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1, err[:300]
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv"]  # nothing written


def test_a_scheduler_that_answers_garbage_is_bad_input(tmp_path, capsys):
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def answer():
        with server:
            while True:
                try:
                    conn, _ = server.accept()
                except OSError:
                    return
                with conn:
                    conn.sendall(b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\nnot dask")

    threading.Thread(target=answer, daemon=True).start()
    _tiny(tmp_path)
    study = write(tmp_path, 'scenario = "tiny.toml"\nplots = false\nkey_metrics = '
                  '["end_time"]\n')
    address = f"tcp://127.0.0.1:{port}"
    try:
        code = main(["sweep", str(study), "--out", str(tmp_path / "out"), "--scheduler",
                     address])
    finally:
        server.close()
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"error: --scheduler: {address}: cannot connect to the Dask "
                          "scheduler") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_a_long_check_of_grid_points_shows_progress_and_is_bounded(tmp_path, capsys):
    text = BASE + '[grid]\n"simulation.settle_time" = [0.1, 0.2, 0.3]\n'
    study = load_study(write(tmp_path, text), progress=True)
    assert len(study.points) == 3
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["study: checked 1 of 3 grid points", "study: checked 3 grid points"]
    many = write(tmp_path, BASE.replace("samples = 2", "samples = 1") + '[grid]\n'
                 f'"simulation.settle_time" = {list(range(101))}\n'
                 f'"components.plant.parameters.m_c" = {[30.0 + k for k in range(100)]}\n',
                 "many.toml")
    with pytest.raises(ScenarioError, match="grid: 10100 grid points; expected at most 10000"):
        load_study(many)
