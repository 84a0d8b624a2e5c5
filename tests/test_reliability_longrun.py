"""Long runs: a 1 h simulated run of paper case 1 keeps memory flat and streams its CSV.

The run goes through the console entry point in a subprocess, exactly as a user starts
it. While it runs, the test samples the child's resident memory (``VmRSS`` in
``/proc/<pid>/status``) and reads ``signals.csv`` as it grows: the rows must grow, every
complete line must parse, and the memory at simulated minute 5 (by the CSV's own time
column) and at the end may differ by at most 20 MB.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_runner import start_command

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "paper_case1.toml"
STOP = 3600.0
MINUTE_5 = 300.0
MAX_GROWTH_MB = 20.0


def rss_mb(pid: int) -> float | None:
    """Resident set size of process ``pid`` in MB (None once it has exited)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None  # a zombie has no VmRSS line


def read_growing_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Header and complete rows of a CSV that another process is still writing.

    Only lines ended by a newline count: the writer may be in the middle of the last one.
    Every complete row must parse as floats and have one value per column.
    """
    raw = path.read_bytes()
    complete = raw[: raw.rfind(b"\n") + 1].decode("utf-8")
    lines = complete.splitlines()
    if not lines:
        return [], np.zeros((0, 0))
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]]).reshape(
        -1, len(header))
    return header, rows


def last_time(path: Path) -> float | None:
    """Time column of the last complete row, reading only the file's tail."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - 65536))
        tail = f.read()
    lines = tail[: tail.rfind(b"\n") + 1].splitlines()
    for ln in reversed(lines):
        try:
            return float(ln.split(b",", 1)[0])
        except ValueError:
            continue  # the header, or a line cut by the seek
    return None


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_one_hour_run_memory_flat_and_csv_streams(tmp_path):
    out = tmp_path / "out"
    start = time.perf_counter()
    proc = start_command("run", str(CASE1), "--set", f"simulation.stop_time={STOP:g}",
                         "--no-plots", "--out", str(out), cwd=REPO)
    csv_path = out / "signals.csv"
    samples: list[tuple[float, float, float]] = []  # (wall s, simulated s, RSS MB)
    full_reads: list[int] = []
    next_full = 0.0
    try:
        while proc.poll() is None:
            time.sleep(0.25)
            rss = rss_mb(proc.pid)
            if rss is None or not csv_path.exists():
                continue
            t_sim = last_time(csv_path)
            if t_sim is None:
                continue
            wall = time.perf_counter() - start
            samples.append((wall, t_sim, rss))
            if wall >= next_full:  # a complete parse now and then, while it is written
                header, rows = read_growing_csv(csv_path)
                assert header[0] == "time" and "plant.x" in header
                assert np.all(np.diff(rows[:, 0]) > 0)
                full_reads.append(len(rows))
                next_full = wall + 10.0
            assert wall < 900, "the 1 h run takes far too long"
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    wall_total = time.perf_counter() - start
    assert proc.returncode == 0, stderr[-3000:]
    assert "Traceback" not in stderr

    # The CSV was readable while the run went on, and it grew between reads.
    assert len(full_reads) >= 2 and full_reads == sorted(full_reads), full_reads
    assert full_reads[-1] > full_reads[0]
    header, rows = read_growing_csv(csv_path)
    assert rows.shape[0] == round(STOP / 0.02) + 1 and rows[-1, 0] == STOP
    assert np.all(np.isfinite(rows))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is True and metrics["end_time"] == STOP

    # "During the run": samples whose CSV time is past minute 5 and before the stop time.
    # Once the last row is written the CLI reads the CSV back for the metrics (about
    # 45 MB of floats for 1 h): that peak is reported, and bounded separately.
    after5 = [s for s in samples if MINUTE_5 <= s[1] < STOP]
    assert len(after5) >= 10, f"too few memory samples after minute 5: {samples[-3:]}"
    rss5, rss_end = after5[0][2], after5[-1][2]
    rss_peak = max(s[2] for s in after5)
    final = [s[2] for s in samples if s[1] >= STOP]
    report = (f"1 h run: wall {wall_total:.1f} s; RSS at t = {after5[0][1]:.0f} s: "
              f"{rss5:.1f} MB, at t = {after5[-1][1]:.0f} s: {rss_end:.1f} MB (peak in "
              f"between {rss_peak:.1f} MB); while reading the results back: "
              f"{max(final, default=float('nan')):.1f} MB; {len(samples)} samples")
    print(report)
    assert rss_end - rss5 <= MAX_GROWTH_MB, report
    assert rss_peak - rss5 <= MAX_GROWTH_MB, report
    if final:  # the read-back holds the whole run once, not more
        assert max(final) - rss5 <= 3 * rows.nbytes / 2**20 + MAX_GROWTH_MB, report
