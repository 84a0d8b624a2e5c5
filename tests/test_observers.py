"""Observers: the CSV writer, the in-memory rows, the plot buffer and the metrics
accumulator, each on its own and against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wmr_cosim.output.observers import CsvWriter, MemoryRecorder, PlotBuffer, read_signals_csv

from wmr_experiments.tracking import TrackingMetrics

ODD = ["c.pos[1,1]", 'c.say "hi"', "c.x,y", "c. lead", "c.ünï"]


def test_csv_round_trip_of_odd_names_and_every_kind(tmp_path):
    signals = [*ODD, "c.n", "c.flag", "c.label"]
    kinds = ["real"] * len(ODD) + ["integer", "boolean", "string"]
    w = CsvWriter(tmp_path / "s.csv")
    w.start(signals, kinds, 0.0)
    rows = []
    for n in range(5):
        vals = [0.1 * n + k / 3 for k in range(len(ODD))] + [n - 2, n % 2 == 0,
                                                             f'a, "b" {n}']
        rows.append(vals)
        w.record(n, 0.02 * n, vals)
    w.close()
    t, sig = read_signals_csv(tmp_path / "s.csv")
    assert list(sig) == signals
    assert t.tolist() == [0.02 * n for n in range(5)]
    for j, name in enumerate(ODD):
        assert sig[name].tolist() == [r[j] for r in rows]  # bit-exact through repr
    assert sig["c.n"].tolist() == [-2, -1, 0, 1, 2]
    assert sig["c.flag"].tolist() == [1, 0, 1, 0, 1]
    assert sig["c.label"].tolist() == [r[-1] for r in rows]


def test_csv_rows_are_on_disk_as_soon_as_recorded(tmp_path):
    w = CsvWriter(tmp_path / "s.csv", columns=["a"])
    w.start(["a", "b"], ["real", "real"], 0.0)
    w.record(0, 0.0, [1.5, 2.5])
    # Not closed: a reader (or a crash of this process) sees the row already.
    t, sig = read_signals_csv(tmp_path / "s.csv")
    assert t.tolist() == [0.0] and sig == {"a": pytest.approx(np.array([1.5]))}
    w.close()
    w.close()


def test_memory_recorder_keeps_types_and_refuses_overflow():
    m = MemoryRecorder(3, columns=["r", "i", "b", "s"])
    m.start(["r", "i", "b", "s", "unused"], ["real", "integer", "boolean", "string", "real"],
            0.0)
    big = 2**64 - 1
    for n, (i, s) in enumerate([(1, "x"), (big, "y"), (-3, "z")]):
        m.record(n, float(n), [n * 0.5, i, n == 1, s, 9.0])
    with pytest.raises(RuntimeError, match="3 rows"):
        m.record(3, 3.0, [0.0, 0, False, "", 0.0])
    t, sig = m.arrays()
    assert list(sig) == ["r", "i", "b", "s"]
    assert sig["r"].dtype == float and sig["b"].dtype == bool
    assert sig["i"].tolist() == [1, big, -3]  # exact, beyond int64
    assert sig["s"].tolist() == ["x", "y", "z"]


def test_plot_buffer_is_bounded_and_evenly_spaced():
    b = PlotBuffer(["a", "missing", "s"], max_rows=64)
    b.start(["a", "s"], ["real", "string"], 0.0)
    n_rows = 10_001
    for n in range(n_rows):
        b.record(n, n * 0.01, [math.sin(n), "text"])
    t, sig = b.arrays()
    assert list(sig) == ["a"]  # missing and non-real signals are left out
    assert len(t) <= 65
    assert t[0] == 0.0 and t[-1] == pytest.approx((n_rows - 1) * 0.01)
    steps = np.diff(t[:-1])
    assert np.allclose(steps, steps[0])
    assert sig["a"] == pytest.approx(np.sin(np.round(t / 0.01)))


def test_tracking_metrics_against_arrays():
    """The accumulator against the definitions evaluated on whole arrays."""
    rng = np.random.default_rng(3)
    names = [f"plant.{v}" for v in ("x", "y", "theta", "v", "omega")] + \
            [f"ref.{v}" for v in ("x", "y", "theta", "v", "omega")] + ["ctl.u_r", "ctl.u_l"]
    n = 501
    data = rng.normal(size=(n, len(names)))
    data[:, 10:] *= 10
    time = np.arange(n) * 0.02
    m = TrackingMetrics("plant", "ref", "ctl", sample_ticks=5, sample_step=0.1,
                        settle_time=2.0, windows={"late": 6.0}, u_limit=12.0)
    m.start(names, ["real"] * len(names), 0.0)
    for k in range(n):
        m.record(k, time[k], list(data[k]))
    r = m.result()
    col = {name: data[:, j] for j, name in enumerate(names)}
    for suffix, start in (("", 2.0), ("_late", 6.0)):
        mask = (np.arange(n) % 5 == 0) & (time >= start - 1e-12)
        ex = col["plant.x"][mask] - col["ref.x"][mask]
        ey = col["plant.y"][mask] - col["ref.y"][mask]
        e = np.hypot(ex, ey)
        dth = (col["plant.theta"] - col["ref.theta"])[mask]
        dth = np.angle(np.exp(1j * dth))
        u = np.stack([col["ctl.u_r"][mask], col["ctl.u_l"][mask]], axis=1)
        assert r[f"mse_position{suffix}"] == np.mean(ex**2 + ey**2)
        assert r[f"mse_velocity{suffix}"] == pytest.approx(np.mean(
            (col["plant.v"] - col["ref.v"])[mask] ** 2
            + (col["plant.omega"] - col["ref.omega"])[mask] ** 2), rel=1e-14)
        assert r[f"mse_heading{suffix}"] == pytest.approx(np.mean(dth**2), rel=1e-12)
        assert r[f"max_position_error{suffix}"] == pytest.approx(e.max(), rel=1e-14)
        assert r[f"p95_position_error{suffix}"] == pytest.approx(np.percentile(e, 95), rel=1e-14)
        assert r[f"iae_position{suffix}"] == pytest.approx(e.sum() * 0.1, rel=1e-12)
        assert r[f"control_effort{suffix}"] == pytest.approx((u**2).sum() * 0.1, rel=1e-12)
        assert r[f"saturation_fraction{suffix}"] == pytest.approx(
            np.mean(np.any(np.abs(u) >= 12.0 * (1 - 1e-9), axis=1)))
        assert r[f"reverse_fraction{suffix}"] == pytest.approx(
            np.mean(col["plant.v"][mask] * col["ref.v"][mask] < 0))
        assert r[f"n_samples{suffix}"] == mask.sum()
    assert r["max_abs_u"] == np.abs(data[:, 10:]).max()


def test_tracking_metrics_missing_signals_are_none():
    m = TrackingMetrics("plant", "reference", "controller", sample_ticks=1, sample_step=0.1)
    m.start(["plant.x", "reference.x"], ["real", "real"], 0.0)
    m.record(0, 0.0, [1.0, 2.0])
    r = m.result()
    assert r["mse_position"] is None and r["mse_velocity"] is None and r["max_abs_u"] is None
    assert r["n_samples"] == 1


def _naive_csv_row(t, values, idx):
    """A row as the plain formula writes it."""
    return ",".join([repr(t), *[repr(values[i]) for i in idx]]) + "\n"


def test_csv_rows_are_the_picked_columns_in_order(tmp_path):
    """The columns picked in the order asked for, each as its repr: a held float, signed
    zeros, a mutable number changed in place, numpy scalars, ints and booleans."""
    held = 0.1 + 0.2
    box = np.array(1.5)  # a 0-d array: mutable, so never reused
    rows = [[held, 0.0, box, np.float64(2.5)],
            [held, -0.0, box, np.float64(2.5)],
            [held, 0.0, box, 7],
            [1e-310, float("1e300") * 10, box, True]]
    w = CsvWriter(tmp_path / "s.csv", columns=["b", "a", "c", "d"])
    signals = ["a", "b", "c", "d"]
    w.start(signals, ["real"] * 4, 0.0)
    want = "time,b,a,c,d\n"
    for n, row in enumerate(rows):
        if n == 2:
            box[()] = -3.25
        values = [row[1], row[0], row[2], row[3]]
        want += _naive_csv_row(0.02 * n, values, [1, 0, 2, 3])
        w.record(n, 0.02 * n, values)
    w.close()
    assert (tmp_path / "s.csv").read_text() == want


def _naive_memory_row(arr, k, values, idx):
    arr[k] = [values[i] for i in idx]


@pytest.mark.parametrize("columns", [None, ["b"], ["c", "a"]])
def test_memory_recorder_stores_the_bits_of_a_numpy_row_assignment(columns):
    """The packed rows are what ``array[k] = [values...]`` stored, bit for bit, for the
    numbers a real signal may hold (floats, ints, bools, numpy scalars)."""
    signals = ["a", "b", "c"]
    rows = [[0.1, -0.0, 5e-324], [np.float64(1 / 3), 7, True], [np.float32(0.1), 2**60 + 1,
                                                                   -1e308]]
    m = MemoryRecorder(len(rows), columns)
    m.start(signals, ["real"] * 3, 0.0)
    idx = list(range(3)) if columns is None else [signals.index(c) for c in columns]
    want = np.empty((len(rows), len(idx)))
    for k, row in enumerate(rows):
        m.record(k, 0.5 * k, row)
        _naive_memory_row(want, k, row, idx)
    t, sig = m.arrays()
    assert t.tobytes() == np.array([0.0, 0.5, 1.0]).tobytes()
    for j, name in enumerate(m.names):
        assert sig[name].tobytes() == want[:, j].tobytes(), name


def test_tracking_metrics_sums_are_the_sequential_formulas_bit_for_bit():
    """The per-window sums in the order the rows come: effort ``(0 + u_r^2 + u_l^2) T``
    added row by row, saturation ``any |u| >= limit`` (ties with the limit included)."""
    rng = np.random.default_rng(7)
    names = [f"plant.{v}" for v in ("x", "y", "theta", "v", "omega")] + \
            [f"ref.{v}" for v in ("x", "y", "theta", "v", "omega")] + ["ctl.u_r", "ctl.u_l"]
    n = 400
    data = rng.normal(size=(n, len(names))).tolist()
    lim = 12.0 * (1.0 - 1e-9)
    for k in range(0, n, 7):
        data[k][10 + k % 2] = -lim if k % 3 else lim  # exactly at the limit
    m = TrackingMetrics("plant", "ref", "ctl", sample_ticks=3, sample_step=0.1,
                        settle_time=1.0, windows={"late": 4.0}, u_limit=12.0)
    m.start(names, ["real"] * len(names), 0.0)
    effort = {"": 0.0, "_late": 0.0}
    saturated = {"": 0, "_late": 0}
    biggest = None
    for k, row in enumerate(data):
        t = 0.02 * k
        m.record(k, t, row)
        u = row[10:]
        big = max(abs(v) for v in u)
        biggest = big if biggest is None or big > biggest else biggest
        if k % 3:
            continue
        for suffix, start in (("", 1.0), ("_late", 4.0)):
            if t >= start - 1e-12:
                effort[suffix] += sum(v * v for v in u) * 0.1
                saturated[suffix] += any(abs(v) >= lim for v in u)
    r = m.result()
    for suffix in effort:
        assert r[f"control_effort{suffix}"] == effort[suffix]
        assert r[f"saturation_fraction{suffix}"] == saturated[suffix] / r[f"n_samples{suffix}"]
    assert saturated[""] > 0 and r["max_abs_u"] == biggest
