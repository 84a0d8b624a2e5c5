"""The FMI benchmark sections run in quick mode and report every figure (no timing
assertions: targets are the report's business, never the tests')."""

from __future__ import annotations

import math

import pytest
from wmr_benchmarks import bench_fmi, bench_me

FMI_FIGURES = ("fmi_types_steps", "fmi_types_orchestrator_us_per_step",
               "fmi_types_fmpy_bare_us_per_step", "fmi_types_ratio_vs_fmpy_bare",
               "fmi_types_max_abs_diff_vs_expected")
ME_FIGURES = ("me_simulated_s", "me_orchestrator_wall_s", "me_fmpy_wall_s", "me_ratio_vs_fmpy",
              "me_max_abs_diff_xy", "me_orchestrator_max_err_xy", "me_fmpy_max_err_xy",
              "me_orchestrator_rhs_evals", "me_fmpy_rhs_evals", "me_fmpy_tighter_wall_s",
              "me_fmpy_tighter_max_err_xy", "me_ratio_vs_fmpy_tighter")
STEPCTL_FIGURES = ("stepctl_fixed_wall_s", "stepctl_controlled_wall_s",
                   "stepctl_ratio_controlled_vs_fixed", "stepctl_rejected_steps",
                   "stepctl_fixed_max_err", "stepctl_controlled_max_err",
                   "stepctl_error_reduction", "stepctl_fixed_equal_error_step_s",
                   "stepctl_fixed_equal_error_wall_s")


def check(figures, names):
    for name in names:
        assert name in figures, name
    for name, f in figures.items():
        v = f["value"]
        assert math.isfinite(v), (name, v)
        # A difference between two correct results may be exactly zero.
        assert v >= 0 if "diff" in name else v > 0, (name, v)


@pytest.fixture(scope="module")
def kit_dir(tmp_path_factory):
    """One build folder for the kit FMUs of both sections."""
    return tmp_path_factory.mktemp("bench-kit")


def test_bench_fmi_quick(kit_dir):
    result = bench_fmi.run(repeat=1, quick=True, kit_dir=kit_dir)
    if not result["figures"]:
        pytest.skip("; ".join(result["notes"]))  # no C compiler or FMPy headers here
    check(result["figures"], FMI_FIGURES)
    assert result["figures"]["fmi_types_max_abs_diff_vs_expected"]["value"] == 0
    assert "target" not in result["figures"]["fmi_types_ratio_vs_fmpy_bare"]


def test_bench_me_quick(kit_dir):
    result = bench_me.run(repeat=1, quick=True, kit_dir=kit_dir)
    figures = result["figures"]
    check(figures, ME_FIGURES)
    assert figures["me_ratio_vs_fmpy"]["target"] == {"op": "<=", "value": 1.2}
    if any("Integrator2" in n for n in result["notes"]):
        pytest.skip("; ".join(result["notes"]))
    check(figures, STEPCTL_FIGURES)
    # The chosen loop must really exercise step control, and gain accuracy from it.
    assert figures["stepctl_rejected_steps"]["value"] > 0
    assert figures["stepctl_controlled_max_err"]["value"] < figures["stepctl_fixed_max_err"][
        "value"]
