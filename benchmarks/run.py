"""Run every benchmark and write ``bench.json`` and ``bench.md``: ``wmr-cosim bench``.

Order: fuzzy model, QP solvers, master overhead, FMI types, Model Exchange, then paper
case 1 (the longest, and the one whose controller latency depends on everything before
it being warm), many FMUs against libcosim and the eight robots, the cost of isolating
the plant in a process of its own, then the interoperability section (case 1 in other
masters, the NMPC as an FMU), then parameter studies on Dask (1 and 2 worker processes
against a plain loop).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from . import (
    bench_case1,
    bench_fmi,
    bench_fuzzy,
    bench_interop,
    bench_isolation,
    bench_many,
    bench_master,
    bench_me,
    bench_qp,
    bench_study,
)
from .common import cpu_ticks, machine, steal_share

__all__ = ["run_benchmarks", "markdown"]

SECTIONS = (
    ("case1", "Paper case 1, end to end", bench_case1),
    ("master", "Master overhead (plant FMU alone)", bench_master),
    ("fmi", "FMI types (integer/boolean connections, Types2 pair)", bench_fmi),
    ("me", "Model Exchange and error-controlled communication steps", bench_me),
    ("many", "Many FMUs (N WMR plants vs libcosim) and eight robots", bench_many),
    ("isolation", "Isolation (the plant FMU in a process of its own)", bench_isolation),
    ("qp", "QP cost (NMPC QPs of case 1)", bench_qp),
    ("fuzzy", "Fuzzy model", bench_fuzzy),
    ("interop", "Interoperability (case 1 in other masters, NMPC as an FMU)", bench_interop),
    ("study", "Parameter studies (Dask, 1 and 2 workers)", bench_study),
)
RUN_ORDER = ("fuzzy", "qp", "master", "fmi", "me", "case1", "many", "isolation", "interop",
             "study")


def run_benchmarks(out_dir: str | Path, repeat: int = 5, quick: bool = False,
                   sections: list[str] | None = None) -> dict[str, Any]:
    """Run all measurements and write ``out_dir/bench.json`` and ``out_dir/bench.md``.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created).
    repeat : int
        Repetitions per measurement (figures are medians), >= 1.
    quick : bool
        Shorter runs and smaller problem sets (for tests and smoke checks); targets are
        still evaluated but mean less.
    sections : list of str, optional
        Measure only these (keys of :data:`SECTIONS`). The other sections of an
        ``out_dir/bench.json`` measured with the same ``repeat`` and ``quick`` are kept,
        and the notes say which sections were measured again, when.

    Returns
    -------
    dict
        What ``bench.json`` holds: ``machine``, ``settings``, one entry per section
        (those of :data:`SECTIONS`) with its ``figures``, ``targets``
        (every figure that has one, with PASS/MISS) and ``notes``.
    """
    repeat = max(1, int(repeat))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"repeat": repeat, "quick": bool(quick)}
    result: dict[str, Any] = {"machine": machine(), "settings": settings}
    order = [key for key in RUN_ORDER if sections is None or key in sections]
    kept = _kept(out / "bench.json", settings, order) if sections is not None else {}
    result.update(kept)
    modules = {key: mod for key, _, mod in SECTIONS}
    start = time.perf_counter()
    try:
        for key in order:
            t0, ticks0 = time.perf_counter(), cpu_ticks()
            print(f"bench: {key} ...", file=sys.stderr, flush=True)
            try:
                result[key] = modules[key].run(repeat=repeat, quick=quick)
            except Exception as exc:  # one broken section costs its figures, not the others'
                print(f"bench: {key} failed: {type(exc).__name__}: {exc}", file=sys.stderr)
                result[key] = {"figures": {}, "failed": f"{type(exc).__name__}: {exc}",
                               "notes": [f"{key}: the section failed ({type(exc).__name__}: "
                                         f"{exc}); its figures are missing"]}
            result[key]["elapsed_s"] = time.perf_counter() - t0
            result[key]["cpu_steal"] = steal_share(ticks0, cpu_ticks())
            if kept:  # measured after, and apart from, the sections kept
                result[key]["measured_again"] = time.strftime("%Y-%m-%d %H:%M UTC",
                                                              time.gmtime())
            if key != order[-1]:  # what is measured survives an interrupted run
                _write(out, _summarise(result, start, partial=True), markdown_too=False)
    except KeyboardInterrupt:
        _write(out, _summarise(result, start, partial=True))
        raise
    result = _summarise(result, start, partial=False)
    text = _write(out, result)
    print(text)
    return result


def _kept(path: Path, settings: dict[str, Any], order: list[str]) -> dict[str, Any]:
    """The sections of an earlier ``bench.json`` (same settings) not measured now."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(old, dict) or old.get("settings") != settings:
        return {}
    return {key: old[key] for key, _, _ in SECTIONS
            if key not in order and isinstance(old.get(key), dict)}


def _summarise(result: dict[str, Any], start: float, partial: bool) -> dict[str, Any]:
    """``result`` with its elapsed time, targets and notes over the sections measured."""
    done = [key for key, _, _ in SECTIONS if key in result]
    result["elapsed_s"] = time.perf_counter() - start
    result["partial"] = partial
    result["targets"] = [
        {"name": name, "value": f["value"], "unit": f["unit"], "op": f["target"]["op"],
         "target": f["target"]["value"], "status": f["status"]}
        for key in done for name, f in result[key]["figures"].items() if "target" in f]
    result["notes"] = [n for key in done for n in result[key].get("notes", [])]
    stolen = [f"{key} {100 * result[key]['cpu_steal']:.1f} %" for key in done
              if result[key].get("cpu_steal") is not None]
    if stolen:
        result["notes"].append(
            "CPU time stolen (time this virtual machine's CPUs were ready to run while "
            "the host ran something else; /proc/stat), per section: " + ", ".join(stolen)
            + ". Where it is more than a few per cent, every timing of that section is "
            "slower, most of all the waits between processes: a process woken on an idle "
            "virtual CPU waits for the host to run that CPU again")
    again = [f"{key} ({result[key]['measured_again']})" for key in done
             if "measured_again" in result[key]]
    if again:
        result["notes"].append("measured again alone, after the other sections: "
                               + ", ".join(again))
    return result


def _write(out: Path, result: dict[str, Any], markdown_too: bool = True) -> str:
    """Write ``bench.json`` (and ``bench.md``), each replaced whole; the Markdown text."""
    text = markdown(result) if markdown_too else ""
    files = [("bench.json", json.dumps(result, indent=2, default=float) + "\n")]
    if markdown_too:
        files.append(("bench.md", text))
    for name, body in files:
        tmp = out / f".{name}.tmp"
        tmp.write_text(body)
        os.replace(tmp, out / name)
    return text


def _fmt(v: float) -> str:
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1000 or a < 0.01:
        return f"{v:.3g}"
    return f"{v:.3g}" if a < 10 else f"{v:.1f}"


def markdown(result: dict[str, Any]) -> str:
    """The report as Markdown: machine, one table of every figure, the horizon scaling."""
    m = result["machine"]
    v = m["versions"]
    lines = ["# wmr-cosim benchmarks", ""]
    lines.append(f"Machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), "
                 f"load average {', '.join(f'{x:.2f}' for x in m['load_average'] or [])}; "
                 f"{m['platform']}")
    lines.append("")
    lines.append("Software: Python " + m["python"] + ", "
                 + ", ".join(f"{k} {val}" for k, val in v.items() if val is not None))
    lines.append("")
    s = result["settings"]
    again = any("measured_again" in result.get(key, {}) for key, _, _ in SECTIONS)
    lines.append(f"Median of {s['repeat']} repetition(s)"
                 + (" (quick mode: shortened runs)" if s["quick"] else "")
                 + f"; took {result.get('elapsed_s', 0):.0f} s"
                 + (" (the sections measured last; see the notes)." if again else "."))
    lines.append("")
    lines += ["| section | figure | value | unit | target | status |",
              "|---|---|---:|---|---|---|"]
    for key, title, _ in SECTIONS:
        for name, f in result.get(key, {}).get("figures", {}).items():
            tgt = f"{f['target']['op']} {_fmt(f['target']['value'])}" if "target" in f else ""
            lines.append(f"| {title} | {name} | {_fmt(f['value'])} | {f['unit']} | {tgt} | "
                         f"{f.get('status', '')} |")
    scaling = result.get("qp", {}).get("scaling") or []
    if scaling:
        names = list(scaling[0]["us"])
        lines += ["", "QP solve time (us, median) against the horizons:", "",
                  "| Np | Nc | variables | " + " | ".join(names) + " |",
                  "|---:|---:|---:|" + "---:|" * len(names)]
        for row in scaling:
            lines.append(f"| {row['Np']} | {row['Nc']} | {row['n_vars']} | "
                         + " | ".join(_fmt(row["us"][n]) for n in names) + " |")
    lines += ["", "Targets: " + ", ".join(f"{t['name']} {t['status']}"
                                           for t in result["targets"])]
    if result["notes"]:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in result["notes"]]
    return "\n".join(lines) + "\n"
