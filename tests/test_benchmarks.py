"""The benchmark suite runs and writes its report (no timing assertions: figures are
checked against their targets by the report itself, never by tests)."""

from __future__ import annotations

import importlib.util
import json
import math

import pytest
from wmr_benchmarks.run import run_benchmarks

EXPECTED = {
    "case1": ("case1_wall_s", "case1_realtime_factor", "controller_step_ms_median",
              "controller_step_ms_p99"),
    "master": ("master_orchestrator_us_per_step", "master_fmpy_bare_us_per_step",
               "master_ratio_vs_fmpy_bare"),
    "qp": ("qp_qpsolvers_clarabel_us", "qp_clarabel_persistent_us", "qp_clarabel_fresh_us",
           "qp_ratio_clarabel_persistent_vs_qpsolvers_clarabel",
           "qp_maxdiff_clarabel_persistent"),
    "fuzzy": ("fuzzy_eval_grad_us", "fuzzy_step_derivatives_us", "fuzzy_adapt_us",
              "fuzzy_observe_us", "fuzzy_predict_jac_us", "fuzzy_steady_us",
              "fuzzy_observe_numpy_us", "fuzzy_predict_jac_numpy_us",
              "fuzzy_steady_numpy_us", "fuzzy_ratio_native_vs_numpy"),
    "me": ("me_orchestrator_wall_s", "me_fmpy_wall_s", "me_ratio_vs_fmpy"),
    "many": ("many_N32_ours_us_per_plant_step", "many_N32_setup_s", "robots8_rtf_workers1",
             "robots8_rtf_workers2"),
}
TARGETS = {"case1_realtime_factor", "controller_step_ms_p99", "master_ratio_vs_fmpy_bare",
           "me_ratio_vs_fmpy", "isolation_overhead_us_per_step",
           "isolation_case1_realtime_factor", "study_scaling_efficiency",
           "study_time_ratio_vs_loop"}
if importlib.util.find_spec("libcosimpy") is not None:  # the many-FMU peer
    TARGETS |= {"many_N32_ratio_vs_libcosim", "many_N1_setup_ratio_vs_libcosim",
                "many_N8_setup_ratio_vs_libcosim", "many_N32_setup_ratio_vs_libcosim"}


@pytest.mark.slow  # every section, quick mode: a few minutes on two cores
def test_quick_benchmark_writes_json_and_markdown(tmp_path):
    result = run_benchmarks(tmp_path, repeat=1, quick=True)
    data = json.loads((tmp_path / "bench.json").read_text())
    assert data["settings"] == {"repeat": 1, "quick": True}
    assert data.keys() == result.keys()
    m = data["machine"]
    assert m["cpu"] and m["cores"] >= 1 and m["python"]
    for dist in ("numpy", "fmpy", "clarabel", "qpsolvers"):
        assert m["versions"][dist]
    for section, names in EXPECTED.items():
        figures = data[section]["figures"]
        for name in names:
            assert name in figures, (section, name)
        for name, f in figures.items():
            v = f["value"]
            assert math.isfinite(v), (name, v)
            # Differences between solutions may be exactly zero, and an overhead measured
            # as a difference of two timings may come out below zero; the rest is > 0.
            if "overhead" not in name:
                assert v >= 0 if "diff" in name else v > 0, (name, v)
    assert {t["name"] for t in data["targets"]} == TARGETS
    assert all(t["status"] in ("PASS", "MISS") for t in data["targets"])
    scaling = data["qp"]["scaling"]
    assert scaling and all(r["us"]["clarabel_persistent"] > 0 for r in scaling)
    md = (tmp_path / "bench.md").read_text()
    assert "| section | figure | value | unit | target | status |" in md
    assert m["cpu"] in md
    for name in TARGETS:
        assert name in md


def test_a_failing_section_costs_only_its_own_figures(tmp_path, monkeypatch):
    """A section that raises is reported (its error in the notes and under ``failed``);
    the sections before and after it keep their figures and the files are written."""
    import types

    from wmr_benchmarks import run as bench_run
    from wmr_benchmarks.common import figure

    def good(repeat, quick):
        return {"figures": {"good_s": figure(1.5, "s", ("<=", 2.0))}, "notes": []}

    def bad(repeat, quick):
        raise RuntimeError("the peer library is broken")

    sections = (("a", "A", types.SimpleNamespace(run=good)),
                ("b", "B", types.SimpleNamespace(run=bad)),
                ("c", "C", types.SimpleNamespace(run=good)))
    monkeypatch.setattr(bench_run, "SECTIONS", sections)
    monkeypatch.setattr(bench_run, "RUN_ORDER", ("a", "b", "c"))
    result = run_benchmarks(tmp_path, repeat=1, quick=True)
    assert result["a"]["figures"] and result["c"]["figures"]
    assert result["b"]["figures"] == {}
    assert "the peer library is broken" in result["b"]["failed"]
    assert any("b: the section failed" in n for n in result["notes"])
    assert [t["status"] for t in result["targets"]] == ["PASS", "PASS"]
    assert json.loads((tmp_path / "bench.json").read_text())["b"]["failed"]


def test_an_interrupted_benchmark_keeps_the_sections_measured(tmp_path, monkeypatch):
    """Ctrl-C during a section: bench.json and bench.md hold the sections before it,
    marked partial, and the interrupt goes on to the caller."""
    import types

    from wmr_benchmarks import run as bench_run
    from wmr_benchmarks.common import figure

    def good(repeat, quick):
        return {"figures": {"good_s": figure(1.5, "s")}, "notes": ["measured"]}

    def interrupted(repeat, quick):
        raise KeyboardInterrupt

    monkeypatch.setattr(bench_run, "SECTIONS", (("a", "A", types.SimpleNamespace(run=good)),
                                                ("b", "B", types.SimpleNamespace(
                                                    run=interrupted))))
    monkeypatch.setattr(bench_run, "RUN_ORDER", ("a", "b"))
    with pytest.raises(KeyboardInterrupt):
        run_benchmarks(tmp_path, repeat=1, quick=True)
    data = json.loads((tmp_path / "bench.json").read_text())
    assert data["partial"] is True and data["a"]["figures"]["good_s"]["value"] == 1.5
    assert "b" not in data and data["notes"][0] == "measured"
    assert not any(n.startswith("b") or " b " in n for n in data["notes"])
    assert "good_s" in (tmp_path / "bench.md").read_text()


def test_sections_measured_again_keep_the_others(tmp_path, monkeypatch, capsys):
    """``--sections``: only those run; the other sections of a bench.json with the same
    settings are kept (of one with other settings, none), and the notes say which were
    measured again. An unknown section is refused (exit 2) before anything runs."""
    import types

    from wmr_benchmarks import run as bench_run
    from wmr_benchmarks.common import figure
    from wmr_cosim.cli.main import main

    calls = []

    def section(value):
        def run(repeat, quick):
            calls.append(value)
            return {"figures": {f"f{value}": figure(float(value), "s")}, "notes": []}
        return types.SimpleNamespace(run=run)

    monkeypatch.setattr(bench_run, "SECTIONS", (("a", "A", section(1)), ("b", "B", section(2))))
    monkeypatch.setattr(bench_run, "RUN_ORDER", ("a", "b"))
    run_benchmarks(tmp_path, repeat=1, quick=True)
    monkeypatch.setattr(bench_run, "SECTIONS", (("a", "A", section(10)), ("b", "B", section(20))))
    calls.clear()
    result = run_benchmarks(tmp_path, repeat=1, quick=True, sections=["b"])
    assert calls == [20]
    assert result["a"]["figures"]["f1"]["value"] == 1.0 and "measured_again" not in result["a"]
    assert result["b"]["figures"]["f20"]["value"] == 20.0 and result["b"]["measured_again"]
    assert any(n.startswith("measured again alone") and "b (" in n for n in result["notes"])
    md = (tmp_path / "bench.md").read_text()
    assert "| B | f20 |" in md and "(the sections measured last; see the notes)" in md
    other = run_benchmarks(tmp_path, repeat=2, quick=True, sections=["a"])
    assert "b" not in other
    # Nothing kept (other settings): nothing was measured apart from the rest.
    assert "measured_again" not in other["a"]
    assert not any(n.startswith("measured again") for n in other["notes"])
    calls.clear()
    assert main(["bench", "--out", str(tmp_path), "--sections", "a,nope"]) == 2
    assert "--sections" in capsys.readouterr().err and calls == []


def test_stolen_cpu_time_is_read_and_shared_out(tmp_path):
    """/proc/stat's first line gives (steal, total) ticks; the share between two readings
    is their difference, and unknown where a reading is missing or no time passed."""
    from wmr_benchmarks.common import cpu_ticks, steal_share

    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 800 10 0 5 35 0 0\ncpu0 1 2 3\n")
    assert cpu_ticks(str(stat)) == (35, 1000)
    assert steal_share((35, 1000), (85, 1500)) == pytest.approx(0.1)
    assert steal_share(None, (85, 1500)) is None
    assert steal_share((35, 1000), (35, 1000)) is None
    assert cpu_ticks(str(tmp_path / "missing")) is None
    stat.write_text("intr 5 6\n")
    assert cpu_ticks(str(stat)) is None
    stat.write_text("cpu  1 2 x 4 5 6 7 8\n")
    assert cpu_ticks(str(stat)) is None


def test_each_section_reports_the_cpu_time_stolen_meanwhile(tmp_path, monkeypatch):
    """The share stolen during each section is kept with it and named in the notes."""
    import types

    from wmr_benchmarks import run as bench_run
    from wmr_benchmarks.common import figure

    readings = iter([(0, 0), (10, 1000), (10, 1000), (310, 2000)])
    monkeypatch.setattr(bench_run, "cpu_ticks", lambda: next(readings))

    def good(repeat, quick):
        return {"figures": {"good_s": figure(1.5, "s")}, "notes": []}

    monkeypatch.setattr(bench_run, "SECTIONS", (("a", "A", types.SimpleNamespace(run=good)),
                                                ("b", "B", types.SimpleNamespace(run=good))))
    monkeypatch.setattr(bench_run, "RUN_ORDER", ("a", "b"))
    result = run_benchmarks(tmp_path, repeat=1, quick=True)
    assert result["a"]["cpu_steal"] == pytest.approx(0.01)
    assert result["b"]["cpu_steal"] == pytest.approx(0.3)
    note = next(n for n in result["notes"] if n.startswith("CPU time stolen"))
    assert "a 1.0 %, b 30.0 %" in note
    assert "a 1.0 %, b 30.0 %" in (tmp_path / "bench.md").read_text()


def test_isolation_notes_set_each_repetition_beside_its_stolen_share():
    """Overhead and case 1 per repetition beside the share stolen; the medians over the
    quiet repetitions (under 5 %), or a plain statement that there were none."""
    from wmr_benchmarks.bench_isolation import _steal_notes

    (text,) = _steal_notes([0.01, 0.20, 0.03], [5.0, 150.0, 9.0], [120.0, 40.0, 110.0])
    assert "5.0 us, 120x at 1.0 %; 150.0 us, 40x at 20.0 %; 9.0 us, 110x at 3.0 %" in text
    assert "2 of 3 repetitions with under 5 % stolen: overhead 7.0 us" in text
    assert "case 1 isolated 115x" in text
    (text,) = _steal_notes([0.2], [150.0], [40.0])
    assert "No repetition had under 5 % stolen" in text
    assert _steal_notes([None], [1.0], [1.0]) == ["CPU time stolen: not known here (no /proc/stat)"]
