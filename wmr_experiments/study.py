"""Parameter studies: ``wmr-cosim sweep STUDY.toml``, many runs of one scenario.

A study file (TOML, read as data) names a base scenario and what changes between runs::

    name = "robustness_case1"          # optional; default: the file name without .toml
    description = "..."                # optional
    scenario = "../scenarios/paper_case1.toml"  # required: relative to the study file,
                                       # or a shipped scenario's name ("paper_case1")
    samples = 200                      # random draws per grid point (default 1)
    seed = 1                           # of numpy's Generator(PCG64(seed)) (default 0)
    stop_time = 20.0                   # optional: shorten every run (s)
    set = ["simulation.settle_time=5"] # optional: --set overrides for every run
    keep_signals = false               # true: every run writes runs/<run>/signals.csv
                                       #   and metrics.json below the output folder
    metrics_from = { onset = 5.0 }     # optional: extra metric windows from these times
                                       #   (s): mse_position_onset, ... (the engine's
                                       #   [metrics] windows, merged with the scenario's)
    key_metrics = ["mse_position", "mse_velocity"]   # optional: the metrics that
                                       #   summary.md tabulates and the plots show
                                       #   (default: mse_position, mse_velocity,
                                       #   max_position_error, control_effort, and
                                       #   mse_position_<window> of each metrics_from)
    plots = true                       # optional: false writes no PNG

    [variants.adaptive]                # optional: named sets of overrides, one grid axis
    [variants.non_adaptive]            #   (column "variant"); an empty table is the
    "components.controller.parameters.predictor" = "fuzzy-fixed"   # base scenario
    [variants.lqr]                     # a table value replaces the table it names whole
    "components.controller.type" = "components.baseline:LQRBaseline"
    "components.controller.parameters" = { T = 0.1, u_min = -12.0, u_max = 12.0 }

    [grid]                             # optional: Cartesian product over lists
    "simulation.algorithm" = ["gauss-seidel", "jacobi"]

    [vary]                             # optional: random draws, one per sample
    "components.plant.parameters.m_c" = { uniform = [25.2, 46.8] }   # low, high
    "components.plant.parameters.K1" = { normal = [7.2, 0.4] }       # mean, sd
    "components.plant.parameters.I_c" = { lognormal = [2.75, 0.1] }  # mu, sigma of log
    "components.plant.parameters.F_v_lin" = { choice = [4.0, 5.0, 6.0] }

Every key of ``[variants.*]``, ``[grid]`` and ``[vary]`` is a dotted ``--set`` path of
the engine (:func:`wmr_cosim.scenario.schema.apply_overrides`), its value a TOML value; write
dotted keys in quotes (bare dotted keys in ``[grid]`` and ``[vary]`` are nested tables,
read the same way). A run is the base scenario with, in this order, ``set``,
``stop_time``, ``metrics_from``, its variant, its grid values and its draws applied; its
``--set`` list is in ``study.json``, so ``wmr-cosim run SCENARIO --set ...`` repeats it.

Draws. All samples are drawn before anything runs, from one
``numpy.random.Generator(PCG64(seed))``, sample by sample and, within a sample, key by
key in file order; ``lognormal = [mu, sigma]`` is exp of a normal (numpy's convention:
the median is exp(mu)); ``choice`` picks one of its values with equal chances. Sample
``s`` has the same values at every grid point (common random numbers: the variants are
compared on the same plants). Raising ``samples`` keeps the earlier draws, so ``--resume``
then runs only the new samples. Run numbers: ``run = sample * n_grid_points + point``.

Checks. Everything in the study file is checked before anything runs, and refused with
the file and the key named (exit status 2): unknown keys, distributions, lists, paths
that do not fit the scenario; every grid point with each varied key at the centre of its
distribution must pass the scenario check; every component a run can have (from the
base scenario, ``set``, a variant, a grid value or a ``choice``) must be one the engine
could build: a ``type`` naming an allowed class, an ``fmu`` an FMU file; and FMU
parameters that are varied or gridded must exist in the FMU. A study has at most
100,000 runs (:data:`MAX_RUNS`) and 10,000 grid points (:data:`MAX_POINTS`); split a
larger one into several. Each drawn run is checked like a scenario too (parsed, nothing
built; a number drawn for a component parameter cannot change the verdict, so those
draws are not parsed run by run); a check that takes more than a few seconds reports
its progress on stderr. A draw that makes its run invalid is not an error of the study:
that run is a failed row with its reason, like a run an FMU refuses (a negative mass)
or one that fails part-way.

Output (``--out``, default ``results/<study name>``):

- ``runs.csv`` and ``runs.parquet``: one row per run: ``run``, ``sample``, ``variant``
  (with variants), each gridded and varied key under its dotted name, ``status`` (``ok``
  or ``failed``), ``error``, then every number of the run's ``metrics.json`` (a failed
  run keeps the metrics up to its failure) except the wall-clock ones, which depend on
  the machine and go to ``timings.csv`` (``run``, ``worker``, ``seconds``,
  ``wall_time_s``, ``real_time_factor``, ``controller_step_ms_*``): so ``runs.csv`` is
  the same, byte for byte, whatever the number of workers. A text cell that would start
  a spreadsheet formula (``=``, ``+``, ``-``, ``@``; not a number) is written with a
  ``'`` in front, and errors are cut at 4000 characters;
- ``summary.json`` and ``summary.md``: per grid point, runs, failures, and the median,
  90th percentile and maximum of each metric over its ``ok`` runs; the failure reasons;
- ``distributions.png`` (box plots of the key metrics per grid point) and
  ``scatter_<metric>.png`` (each key metric against each varied parameter, coloured by
  grid point);
- ``study.json``: the resolved study: grid points and every run's ``--set`` list;
- ``runs/<run>/`` with ``keep_signals = true``.

``runs.csv`` is rewritten as runs finish (every few seconds), so an interrupted study
keeps its finished runs; ``--resume`` skips the runs already in ``runs.csv`` (by run
number, after checking that their parameter values are this study's).
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import math
import os
import re
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from wmr_cosim.errors import ScenarioError, one_line
from wmr_cosim.output.metrics import jsonable
from wmr_cosim.output.outdir import csv_read, csv_text, markdown_cell
from wmr_cosim.scenario.checks import (
    bare_name,
    boolean,
    dotted,
    number,
    short,
    strings,
    text,
    unknown_keys,
    whole,
)
from wmr_cosim.scenario.schema import TOP_KEYS, apply_overrides, find_scenario, parse_scenario

from .engine import RunResult, RunTask, run_many
from .tracking import TRACKING_KEYS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

__all__ = ["DISTRIBUTIONS", "Study", "StudyRun", "find_study", "load_study", "run_study",
           "shipped_studies", "toml_key", "toml_value"]

STUDY_KEYS = {"name", "description", "scenario", "samples", "seed", "stop_time", "set",
              "keep_signals", "metrics_from", "key_metrics", "plots", "grid", "vary",
              "variants"}
DISTRIBUTIONS = ("uniform", "normal", "lognormal", "choice")
#: Metrics that depend on the machine, not on the run: timings.csv, not runs.csv.
TIMING_METRICS = ("wall_time_s", "real_time_factor", "controller_step_ms_median",
                  "controller_step_ms_p99")
DEFAULT_KEY_METRICS = ("mse_position", "mse_velocity", "max_position_error", "control_effort")
#: Most runs a study may define: each is held in memory, listed in study.json and a row
#: of runs.csv (rewritten as runs finish); a larger study is split into several.
MAX_RUNS = 100_000
#: Most grid points (variants times grid values): each is a scenario checked and kept.
MAX_POINTS = 10_000
#: Seconds between rewrites of runs.csv while a study runs.
CSV_INTERVAL = 5.0
#: Longest error kept in a run's row (characters; the rest is cut).
MAX_ERROR_CHARS = 4000
#: Longest line of runs.csv or timings.csv that --resume reads (characters): a study's
#: rows are far shorter, so a longer one is no study's (and is not read into memory).
MAX_CSV_LINE = 2**20
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")
_FIXED = ("run", "sample")


# -- TOML values -------------------------------------------------------------------
def toml_key(key: str) -> str:
    """A key as TOML writes it: bare when it can be, else a quoted string."""
    return key if _BARE.match(key) else toml_value(key)


def toml_value(value: Any) -> str:
    """``value`` as TOML text that ``tomllib`` reads back as the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = [f"{toml_key(str(k))} = {toml_value(v)}" for k, v in value.items()]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    if hasattr(value, "isoformat"):  # TOML dates and times
        return value.isoformat()
    raise TypeError(f"no TOML form for {type(value).__name__} {value!r}")


def _cell(value: Any) -> str:
    """A parameter value as a CSV cell (strings as they are, the rest as TOML)."""
    if value is None:
        return ""
    return value if isinstance(value, str) else toml_value(value)


def _short(value: Any, n: int = 24) -> str:
    if isinstance(value, float):
        text = f"{value:.6g}"
    elif isinstance(value, str):
        text = value
    else:
        text = toml_value(value)
    return text if len(text) <= n else text[: n - 3] + "..."


# -- the study -------------------------------------------------------------------------
@dataclass
class Distribution:
    """One ``[vary]`` entry."""

    kind: str
    args: list[Any]

    def centre(self) -> Any:
        """A representative value, for the checks before the draws."""
        a = self.args
        if self.kind == "uniform":
            return 0.5 * (a[0] + a[1])
        if self.kind == "normal":
            return float(a[0])
        if self.kind == "lognormal":
            return float(math.exp(a[0]))
        return a[0]

    def draw(self, rng: np.random.Generator) -> Any:
        """One value from ``rng``."""
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "lognormal":
            return float(rng.lognormal(a[0], a[1]))
        return a[int(rng.integers(0, len(a)))]


@dataclass
class GridPoint:
    """One combination of the variant and the grid values."""

    index: int
    label: str
    values: dict[str, Any]          # column -> value (variant name under "variant")
    overrides: list[str]            # --set strings of the variant and the grid
    data: dict[str, Any] | None = None   # the scenario data of this point (no draws)
    #: Times the scenario leaves to its FMU's DefaultExperiment, as resolved here (the
    #: check of each drawn run then reads no FMU; see _resolved).
    resolved: dict[str, Any] = field(default_factory=dict)


@dataclass
class StudyRun:
    """One run of the study."""

    run: int
    sample: int
    point: int
    values: dict[str, Any]          # column -> value (grid and draws)
    overrides: list[str]            # every --set string, in the order applied
    base: dict[str, Any] | None = None   # its grid point's scenario data (shared)
    drawn: dict[str, Any] = field(default_factory=dict)   # varied key -> drawn value
    invalid: str | None = None      # why the drawn scenario does not pass the check

    @property
    def data(self) -> dict[str, Any] | None:
        """The run's scenario data (None for an invalid run), made when asked for: its
        grid point's with the drawn values set (:func:`_with_values`)."""
        if self.invalid is not None or self.base is None:
            return None
        return _with_values(self.base, self.drawn)


@dataclass
class Study:
    """A checked study (see the module docstring): its runs are drawn and checked."""

    name: str
    source: str
    scenario: str
    samples: int
    seed: int
    keep_signals: bool
    plots: bool
    key_metrics: list[str]
    common: list[str]               # --set strings of set, stop_time and metrics_from
    columns: list[str]              # the variant, grid and vary columns
    vary_keys: list[str]
    points: list[GridPoint]
    runs: list[StudyRun] = field(default_factory=list)
    description: str = ""

    @property
    def grid_columns(self) -> list[str]:
        """Columns that tell the grid points apart."""
        return [c for c in self.columns if c not in self.vary_keys]


def shipped_studies() -> dict[str, Path]:
    """Studies this package ships: name (file stem) -> file."""
    from importlib import resources

    try:
        folder = resources.files("wmr_experiments.studies")
    except (ImportError, TypeError):
        return {}
    return {item.name[:-5]: Path(str(item)) for item in folder.iterdir()
            if item.name.endswith(".toml")}


def find_study(target: str | Path) -> Path:
    """The study file ``target`` names: a path, or else a shipped study's name."""
    path = Path(target)
    if path.exists() or len(path.parts) != 1:
        return path
    name = path.name[:-5] if path.name.endswith(".toml") else path.name
    return shipped_studies().get(name, path)


def _read(path: Path) -> dict[str, Any]:
    source = str(path)
    if not path.is_file():
        known = sorted(shipped_studies())
        raise ScenarioError(source, "", "no such study file (nor a shipped study of that "
                            f"name; shipped: {', '.join(known) or 'none'})")
    try:
        text = path.read_text(encoding="utf-8").removeprefix("\ufeff")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, "", f"cannot be read as UTF-8 text ({exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"is not valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(source, "", "nests too deeply to be read") from None


def _qkey(prefix: str, key: str) -> str:
    """``prefix."a.b"``: a study key as the file writes it, for messages."""
    return f"{prefix}.{json.dumps(key)}" if prefix else json.dumps(key)


def _check_path(source: str, where: str, key: str) -> list[str]:
    parts = key.split(".")
    if not key or any(not p.strip() for p in parts):
        raise ScenarioError(source, where, "expected a dotted path into the scenario such "
                            "as \"components.plant.parameters.m_c\"")
    if parts[0] not in TOP_KEYS:
        raise ScenarioError(source, where, f"{parts[0]!r} is not a key of a scenario; "
                            f"expected a dotted path starting with one of {sorted(TOP_KEYS)}")
    return parts


def _flatten(source: str, prefix: str, table: dict[str, Any], is_leaf, path: str = ""
             ) -> dict[str, Any]:
    """``{dotted key: leaf}`` of a table whose bare dotted keys made nested tables."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{path}.{k}" if path else str(k)
        if is_leaf(v):
            out[key] = v
        elif isinstance(v, dict) and v:
            out.update(_flatten(source, prefix, v, is_leaf, key))
        else:
            return {key: v}  # not a leaf: the caller's check names it
    return out


#: Largest ``mu`` of a lognormal: its median exp(mu) must be a finite float.
MAX_LOG_MEDIAN = math.log(sys.float_info.max)


def _distribution(source: str, where: str, spec: Any) -> Distribution:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise ScenarioError(source, where, "expected one distribution as an inline table: "
                            "{ uniform = [low, high] }, { normal = [mean, sd] }, "
                            "{ lognormal = [mu, sigma] } or { choice = [values...] }, got "
                            f"{short(spec)}")
    kind, args = next(iter(spec.items()))
    key = f"{where}.{kind}"
    if not isinstance(args, list) or not args:
        raise ScenarioError(source, key, f"expected a list, got {short(args)}")
    if kind == "choice":
        return Distribution(kind, list(args))
    if len(args) != 2:
        raise ScenarioError(source, key, f"expected two numbers, got {len(args)} values")
    a, b = (number(source, key, x) for x in args)
    if kind == "uniform" and not a < b:
        raise ScenarioError(source, key, f"expected low < high, got [{a}, {b}]")
    if kind == "uniform" and not math.isfinite(b - a):
        raise ScenarioError(source, key, f"high - low overflows, got [{a}, {b}]; expected "
                            "a range whose width is a finite number")
    if kind in ("normal", "lognormal") and b < 0:
        raise ScenarioError(source, key, f"expected a spread >= 0, got {b}")
    if kind == "lognormal" and a > MAX_LOG_MEDIAN:
        raise ScenarioError(source, key, f"mu = {a} gives a median exp(mu) beyond the "
                            f"largest float; expected mu <= {MAX_LOG_MEDIAN:.1f}")
    return Distribution(kind, [a, b])


def _blame(exc: ScenarioError, parts: list[tuple[str, str]]) -> str:
    """The study key whose override the scenario error ``exc`` is about."""
    k = exc.key or ""
    for study_key, path in parts:
        if k == path or k.startswith(path + ".") or path.startswith(k + ".") and k:
            return study_key
    return "scenario"


#: An axis of grid points: its column and, per value, (value, --set strings, blame).
Axis = tuple[str, list[tuple[Any, list[str], list[tuple[str, str]]]]]


def load_study(path: str | Path, progress: bool | None = None) -> Study:
    """Read and check a study file, draw its samples and check every run.

    Parameters
    ----------
    path : str or Path
        The study file, or a shipped study's name.
    progress : bool, optional
        Report the check of the drawn runs on stderr: True always, False never, None
        (default) when it takes more than a few seconds.

    Raises
    ------
    ScenarioError
        Naming the study file (or the base scenario) and the key, for anything that
        stops the study from running as written.
    """
    path = find_study(path)
    source = str(path)
    raw = _read(path)
    unknown_keys(source, "", raw, STUDY_KEYS)
    name, description = _names(source, raw, path)
    sc_source, base = _base_scenario(source, raw, path)
    samples = whole(source, "samples", raw.get("samples", 1), 1)
    seed = whole(source, "seed", raw.get("seed", 0), 0, 2**63 - 1)
    keep = boolean(source, "keep_signals", raw.get("keep_signals", False))
    plots = boolean(source, "plots", raw.get("plots", True))
    common, blame, windows = _common_overrides(source, raw)
    axes = _variant_axis(source, raw) + _grid_axes(source, raw)
    grid_keys = [col for col, _ in axes if col != "variant"]
    vary = _vary(source, raw, grid_keys)
    _check_size(source, axes, samples)
    study = Study(name=name, source=source, scenario=sc_source, samples=samples, seed=seed,
                  keep_signals=keep, plots=plots,
                  key_metrics=_key_metrics(source, raw, windows, base), common=common,
                  columns=[c for c, _ in axes] + list(vary), vary_keys=list(vary), points=[],
                  description=description)
    blames = _grid_points(study, base, axes, vary, blame, progress)
    infos = _check_components(study, vary, blames)
    _check_fmu_parameters(study, grid_keys + list(vary), infos)
    study.runs = _draw_runs(study, vary, progress)
    return study


def _names(source: str, raw: dict[str, Any], path: Path) -> tuple[str, str]:
    """``name`` (default: the file name) and ``description``."""
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(source, "name", f"expected a non-empty string, got {short(name)}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(source, "description", "expected a string")
    return name, description


def _base_scenario(source: str, raw: dict[str, Any], path: Path) -> tuple[str, dict[str, Any]]:
    """The base scenario: its file (absolute) and its data, checked as a scenario."""
    from wmr_cosim.scenario.schema import load_scenario

    if "scenario" not in raw:
        raise ScenarioError(source, "scenario", "missing; expected the base scenario's file "
                            "(relative to the study file) or a shipped scenario's name")
    target = text(source, "scenario", raw["scenario"], "a file name")
    sc_path = path.parent / target
    if not sc_path.exists():
        sc_path = find_scenario(target)
    if not sc_path.is_file():
        raise ScenarioError(source, "scenario", f"{target!r}: no such scenario file next to "
                            "the study, nor a shipped scenario of that name")
    sc_source = str(sc_path.resolve())
    return sc_source, load_scenario(sc_source).data  # a bad one: its own file and key


def _common_overrides(source: str, raw: dict[str, Any]
                      ) -> tuple[list[str], list[tuple[str, str]], list[str]]:
    """``set``, ``stop_time`` and ``metrics_from`` as one ``--set`` list for every run;
    with the study key of each (for messages) and the window names."""
    common: list[str] = []
    blame: list[tuple[str, str]] = []
    sets = strings(source, "set", raw.get("set", []), "a list of \"key=value\" strings")
    for i, item in enumerate(sets):
        if "=" not in item:
            raise ScenarioError(source, f"set[{i}]", f"expected \"key=value\", got {item!r}")
        key = item.split("=", 1)[0].strip()
        _check_path(source, f"set[{i}]", key)
        common.append(item)
        blame.append((f"set[{i}]", key))
    if "stop_time" in raw:
        st = number(source, "stop_time", raw["stop_time"])
        if st <= 0:
            raise ScenarioError(source, "stop_time", f"expected a time > 0, got {st}")
        common.append(f"simulation.stop_time={toml_value(float(st))}")
        blame.append(("stop_time", "simulation.stop_time"))
    windows = raw.get("metrics_from", {})
    if not isinstance(windows, dict):
        raise ScenarioError(source, "metrics_from", "expected a table of window name = "
                            "start time (s), e.g. { onset = 5.0 }")
    for w, t in windows.items():
        wkey = dotted("metrics_from", w)
        bare_name(source, wkey, w, "a window name", "a suffix of the metric names")
        t = number(source, wkey, t)
        if t < 0:
            raise ScenarioError(source, wkey, f"expected a time >= 0, got {t}")
        common.append(f"metrics.windows.{w}={toml_value(float(t))}")
        blame.append((wkey, f"metrics.windows.{w}"))
    return common, blame, list(windows)


def _variant_axis(source: str, raw: dict[str, Any]) -> list[Axis]:
    """``[variants.NAME]``: one axis of named sets of overrides (none without them)."""
    variants = raw.get("variants")
    if variants is None:
        return []
    if not isinstance(variants, dict) or not variants:
        raise ScenarioError(source, "variants", "expected [variants.NAME] tables of "
                            "\"dotted.key\" = value overrides")
    axis = []
    for vname, overrides in variants.items():
        vkey = dotted("variants", vname)
        if not isinstance(overrides, dict):
            raise ScenarioError(source, vkey, "expected a table of \"dotted.key\" = value")
        ovs, bl = [], []
        for k, v in overrides.items():
            where = _qkey(vkey, k)
            parts = _check_path(source, where, k)
            if len(parts) == 1 and isinstance(v, dict):
                raise ScenarioError(source, where, f"would replace the whole [{k}] table; "
                                    "write the dotted path in quotes, e.g. "
                                    "\"components.controller.type\" = ...")
            ovs.append(_override(source, where, k, v))
            bl.append((where, k))
        axis.append((vname, ovs, bl))
    return [("variant", axis)]


def _grid_axes(source: str, raw: dict[str, Any]) -> list[Axis]:
    """``[grid]``: one axis per key, a grid point per value."""
    grid_raw = raw.get("grid", {})
    if not isinstance(grid_raw, dict):
        raise ScenarioError(source, "grid", "expected a table of \"dotted.key\" = [values]")
    axes = []
    for k, values in _flatten(source, "grid", grid_raw, lambda v: isinstance(v, list)).items():
        where = _qkey("grid", k)
        _check_path(source, where, k)
        if not isinstance(values, list) or not values:
            raise ScenarioError(source, where, f"expected a non-empty list of values, got "
                                f"{short(values)}")
        axes.append((k, [(v, [_override(source, f"{where}[{j}]", k, v)], [(where, k)])
                         for j, v in enumerate(values)]))
    return axes


def _vary(source: str, raw: dict[str, Any], grid_keys: list[str]) -> dict[str, Distribution]:
    """``[vary]``: a distribution per key, in file order."""
    vary_raw = raw.get("vary", {})
    if not isinstance(vary_raw, dict):
        raise ScenarioError(source, "vary", "expected a table of \"dotted.key\" = "
                            "{ distribution = [...] }")
    vary_flat = _flatten(source, "vary", vary_raw, lambda v: isinstance(v, dict) and bool(v)
                         and not any(isinstance(x, dict) for x in v.values()))
    vary: dict[str, Distribution] = {}
    for k, spec in vary_flat.items():
        where = _qkey("vary", k)
        _check_path(source, where, k)
        if k in grid_keys:
            raise ScenarioError(source, where, "is in [grid] too; a key is gridded or varied, "
                                "not both")
        vary[k] = _distribution(source, where, spec)
        if vary[k].kind == "choice":
            for j, v in enumerate(vary[k].args):
                _override(source, f"{where}.choice[{j}]", k, v)
    return vary


def _check_size(source: str, axes: list[Axis], samples: int) -> None:
    """At most :data:`MAX_POINTS` grid points and :data:`MAX_RUNS` runs."""
    n_points = math.prod(len(axis) for _, axis in axes)
    if n_points > MAX_POINTS:
        raise ScenarioError(source, "grid" if any(c != "variant" for c, _ in axes)
                            else "variants", f"{n_points} grid points; expected at most "
                            f"{MAX_POINTS} (split the study into several)")
    if n_points * samples > MAX_RUNS:
        raise ScenarioError(source, "samples", f"{n_points} grid points x {samples} samples "
                            f"= {n_points * samples} runs; expected at most {MAX_RUNS} (split "
                            "the study into several)")


def _key_metrics(source: str, raw: dict[str, Any], windows: list[str],
                 base: dict[str, Any]) -> list[str]:
    """``key_metrics``: metrics these runs have (default: :data:`DEFAULT_KEY_METRICS`
    and the position MSE of each window)."""
    key_metrics = raw.get("key_metrics")
    known = {f"{k}{s}" for k in TRACKING_KEYS
             for s in [""] + [f"_{w}" for w in windows]
             + [f"_{w}" for w in _scenario_windows(base)]}
    known |= {"max_abs_u", "end_time", "simulated_time_s", "rejected_steps"}
    if key_metrics is None:
        return list(DEFAULT_KEY_METRICS) + [f"mse_position_{w}" for w in windows]
    if not isinstance(key_metrics, list) or not key_metrics or \
            not all(isinstance(m, str) for m in key_metrics):
        raise ScenarioError(source, "key_metrics", "expected a non-empty list of metric names")
    for i, m in enumerate(key_metrics):
        if m not in known:
            raise ScenarioError(source, f"key_metrics[{i}]", f"{m!r} is not a metric of these "
                                f"runs; expected one of {sorted(known)}")
    return list(key_metrics)


def _grid_points(study: Study, base: dict[str, Any], axes: list[Axis],
                 vary: dict[str, Distribution], blame: list[tuple[str, str]],
                 progress: bool | None) -> list[list[tuple[str, str]]]:
    """Make ``study.points``, each checked as a scenario with the varied keys at the
    centres of their distributions; the study keys behind each point's overrides."""
    centres = [f"{k}={toml_value(d.centre())}" for k, d in vary.items()]
    centre_blame = [(_qkey("vary", k), k) for k in vary]
    blames = []
    shown = _Progress(study.name, "grid points", math.prod(len(a) for _, a in axes), progress)
    for index, combo in enumerate(itertools.product(*(axis for _, axis in axes))):
        shown.step()
        values, ovs, bl = {}, [], []
        label = []
        for (col, _), (v, o, b) in zip(axes, combo):
            values[col] = v
            ovs += o
            bl += b
            label.append(str(v) if col == "variant" else f"{col.split('.')[-1]}={_short(v)}")
        point = GridPoint(index=index, label=", ".join(label) or "all", values=values,
                          overrides=ovs)
        data = _apply(study.source, base, study.common + ovs, blame + bl)
        _check(study.source, data, study.scenario, centres, blame + bl + centre_blame,
               point.label)
        point.data = data
        point.resolved = _resolved(data, study.scenario, vary)
        study.points.append(point)
        blames.append(blame + bl + centre_blame)
    shown.done()
    return blames


def _is_parameter(key: str) -> bool:
    """Whether ``key`` is a component parameter's (``components.NAME.parameters.P...``):
    the scenario check reads a parameter's value only for integers beyond 64 bits, so a
    drawn number cannot change its verdict."""
    parts = key.split(".")
    return len(parts) >= 4 and parts[0] == "components" and parts[2] == "parameters"


def _draw_runs(study: Study, vary: dict[str, Distribution], progress: bool | None
               ) -> list[StudyRun]:
    """Draw every sample (from one generator, sample by sample, key by key, before
    anything runs) and check each run's scenario (see :class:`_RunCheck`)."""
    rng = np.random.Generator(np.random.PCG64(study.seed))
    draws = [[d.draw(rng) for d in vary.values()] for _ in range(study.samples)]
    check = _RunCheck(study, vary, progress)
    runs = []
    for s, sample in enumerate(draws):
        drawn = dict(zip(vary, sample))
        dov = [f"{k}={toml_value(v)}" for k, v in drawn.items()]
        for p in study.points:
            runs.append(StudyRun(run=s * len(study.points) + p.index, sample=s,
                                 point=p.index, values={**p.values, **drawn},
                                 overrides=study.common + p.overrides + dov, base=p.data,
                                 drawn=drawn, invalid=check.verdict(p, drawn)))
    check.done()
    return runs


class _RunCheck:
    """Why a drawn run's scenario is invalid (None: it is valid).

    A run is its grid point with the drawn values; the grid point passed the check with
    the varied keys at their centres. When a varied key is not a component parameter,
    each run is checked as a scenario. Otherwise a number drawn for a parameter cannot
    change the verdict (:func:`_is_parameter`), and the values a ``choice`` can draw
    are each checked once per grid point: so a study of many parameter draws is
    checked in moments, and in memory a run holds only its draws.
    """

    def __init__(self, study: Study, vary: dict[str, Distribution], progress: bool | None
                 ) -> None:
        self.study = study
        self.each_run = not all(_is_parameter(k) for k in vary)
        self.choices = {k: d.args for k, d in vary.items() if d.kind == "choice"}
        self.known: dict[tuple[int, str, int], str | None] = {}
        self.progress = _Progress(study.name, "drawn runs",
                                  study.samples * len(study.points),
                                  progress if self.each_run else False)

    def verdict(self, point: GridPoint, drawn: dict[str, Any]) -> str | None:
        """Why the run of ``point`` with the ``drawn`` values is invalid, or None."""
        if self.each_run:
            self.progress.step()
            return self._parse(point, drawn)
        for key, args in self.choices.items():
            j = next(i for i, a in enumerate(args) if a is drawn[key])
            if (point.index, key, j) not in self.known:
                self.known[point.index, key, j] = self._parse(point, {key: args[j]})
            why = self.known[point.index, key, j]
            if why is not None:
                return why
        return None

    def _parse(self, point: GridPoint, values: dict[str, Any]) -> str | None:
        data = _with_resolved(_with_values(point.data, values), point.resolved)
        try:
            parse_scenario(data, self.study.scenario)
        except ScenarioError as exc:
            return f"the drawn scenario is invalid: {exc}"
        return None

    def done(self) -> None:
        """The last progress line (when there were others)."""
        self.progress.done()


class _Progress:
    """Progress lines on stderr of a long check of ``total`` items (``what``): with
    ``show`` None, none in its first :data:`QUIET_S` seconds, then one every
    :data:`EVERY_S`; True: from the first item on; False: none."""

    #: Seconds of checking before the first progress line (``show`` None).
    QUIET_S = 2.0
    #: Seconds between progress lines.
    EVERY_S = 5.0

    def __init__(self, name: str, what: str, total: int, show: bool | None) -> None:
        self.name, self.what, self.total, self.show = name, what, total, show
        self.count = 0
        self.start = self.last = time.monotonic()
        self.shown = False

    def step(self) -> None:
        """One more item checked."""
        self.count += 1
        if self.show is False:
            return
        now = time.monotonic()
        if (self.show or now - self.start > self.QUIET_S) and \
                (not self.shown or now - self.last > self.EVERY_S):
            print(f"{self.name}: checked {self.count:,} of {self.total:,} {self.what}",
                  file=sys.stderr, flush=True)
            self.shown, self.last = True, now

    def done(self) -> None:
        """The last line, when there were others."""
        if self.shown:
            print(f"{self.name}: checked {self.total:,} {self.what}", file=sys.stderr,
                  flush=True)


def _with_values(data: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """``data`` with each dotted key of ``values`` set to its value (as
    :func:`~wmr_cosim.scenario.schema.apply_overrides` would set it): the tables on the way
    are new, everything else is shared with ``data``."""
    out = dict(data)
    for key, value in values.items():
        node = out
        *path, last = key.split(".")
        for part in path:
            child = node.get(part)
            node[part] = dict(child) if isinstance(child, dict) else {}
            node = node[part]
        node[last] = value
    return out


def _resolved(data: dict[str, Any], sc_source: str, vary: dict[str, Any]) -> dict[str, Any]:
    """``simulation`` times that ``data`` leaves to an FMU's DefaultExperiment, with the
    values the scenario check resolves them to, unless a varied key could change them.

    The check of a scenario reads the FMU's model description for each such time; with
    these values stated, the check of each drawn run gives the same verdict without it.
    """
    if any(_changes_times(k) for k in vary):
        return {}
    sim = data.get("simulation")
    if not isinstance(sim, dict) or all(k in sim for k in ("start_time", "stop_time",
                                                           "base_step")):
        return {}
    sc = parse_scenario(data, sc_source)
    return {k: v for k, v in (("start_time", sc.start_time), ("stop_time", sc.stop_time),
                              ("base_step", sc.base_step)) if k not in sim}


def _changes_times(key: str) -> bool:
    """Whether a value drawn for ``key`` can change what the scenario leaves to an FMU's
    DefaultExperiment: a time, the simulation table, a component's FMU."""
    parts = key.split(".")
    if parts[0] == "simulation":
        return len(parts) == 1 or parts[1] in ("start_time", "stop_time", "base_step")
    if parts[0] == "components":
        return len(parts) <= 2 or parts[2] == "fmu"
    return False


def _with_resolved(data: dict[str, Any], resolved: dict[str, Any]) -> dict[str, Any]:
    if not resolved or not isinstance(data.get("simulation"), dict):
        return data
    return {**data, "simulation": {**data["simulation"], **resolved}}


def _scenario_windows(data: dict[str, Any]) -> list[str]:
    m = data.get("metrics")
    w = m.get("windows") if isinstance(m, dict) else None
    return [str(k) for k in w] if isinstance(w, dict) else []


def _override(source: str, where: str, key: str, value: Any) -> str:
    """``key=value`` as ``--set`` text; refuses values TOML cannot write back."""
    try:
        text = toml_value(value)
        back = tomllib.loads(f"v = {text}")["v"]
    except (TypeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(source, where, f"cannot pass {value!r} on ({exc})") from None
    if back != value and not (isinstance(value, float) and math.isnan(value)):
        raise ScenarioError(source, where, f"cannot pass {value!r} on as a TOML value")
    return f"{key}={text}"


def _apply(source: str, base: dict[str, Any], overrides: list[str],
           blame: list[tuple[str, str]]) -> dict[str, Any]:
    try:
        return apply_overrides(base, overrides)
    except ScenarioError as exc:
        study_key = _blame(exc, blame)
        raise ScenarioError(source, study_key, exc.message) from None


def _check(source: str, data: dict[str, Any], sc_source: str, extra: list[str],
           blame: list[tuple[str, str]], label: str) -> None:
    """A grid point (with ``extra`` overrides) must pass the scenario check."""
    full = _apply(source, data, extra, blame)
    try:
        parse_scenario(full, sc_source)
    except ScenarioError as exc:
        study_key = _blame(exc, blame)
        raise ScenarioError(source, study_key, f"grid point [{label}] with the varied keys "
                            f"at their centres is not a valid scenario: {exc}") from None


def _check_components(study: Study, vary: dict[str, Distribution],
                      blames: list[list[tuple[str, str]]]) -> dict[str, Any]:
    """Refuse a component that no run could build: a Python component's ``type`` must
    name a class the engine would load (an allowed module, a class with the component
    interface; resolved, not called), an FMU must be an FMU file (its archive and model
    description; nothing of it runs). Checked for each grid point and each value a
    ``choice`` can draw into a component, so that a ``set`` item, a variant, a grid
    value or a choice naming something that cannot run is refused before anything runs,
    as the base scenario's own components are.

    Returns
    -------
    dict
        The model description of each FMU, by the scenario's ``fmu`` value.
    """
    choices = [(k, d.args) for k, d in vary.items()
               if d.kind == "choice" and k.startswith("components.")]
    infos: dict[str, Any] = {}
    problems: dict[tuple[str, str, str], ScenarioError | None] = {}
    for point, blame in zip(study.points, blames):
        cases = [(point.data, blame)]
        for key, args in choices:
            cases += [(_with_values(point.data, {key: v}),
                       [(f"{_qkey('vary', key)}.choice[{j}]", key)] + blame)
                      for j, v in enumerate(args)]
        for data, why in cases:
            for cname, comp in data.get("components", {}).items():
                for kind in ("type", "fmu"):
                    target = comp.get(kind) if isinstance(comp, dict) else None
                    if not isinstance(target, str):
                        continue
                    if (kind, target, cname) not in problems:
                        problems[kind, target, cname] = _component_problem(
                            study, data, kind, target, cname, infos)
                    exc = problems[kind, target, cname]
                    if exc is not None:
                        raise ScenarioError(study.source, _blame(exc, why), f"grid point "
                                            f"[{point.label}]: {exc}") from None
    return infos


def _component_problem(study: Study, data: dict[str, Any], kind: str, target: str,
                       cname: str, infos: dict[str, Any]) -> ScenarioError | None:
    """Why component ``cname`` (``type`` or ``fmu`` ``target``) cannot be built, or None."""
    if kind == "type":
        from wmr_cosim.hosting.python_component import resolve_class

        try:
            resolve_class(target, cname, study.scenario)
        except ScenarioError as exc:
            return exc
        return None
    from wmr_cosim.hosting.fmi.builtins import resolve_fmu
    from wmr_cosim.hosting.fmi.description import FmuFileError, read_fmu

    limit = (data.get("limits") or {}).get("fmu_extract_mb")
    try:
        infos[target] = read_fmu(resolve_fmu(target, Path(study.scenario).parent),
                                 None if limit is None else int(limit * 2**20))
    except (FmuFileError, OSError, RuntimeError) as exc:
        return ScenarioError(study.scenario, f"components.{cname}.fmu", one_line(exc))
    return None


def _check_fmu_parameters(study: Study, keys: list[str], infos: dict[str, Any]) -> None:
    """Varied or gridded FMU parameters must be variables of the FMU (checked on the
    model descriptions ``infos`` that :func:`_check_components` read)."""
    for key in keys:
        parts = key.split(".")
        if len(parts) != 4 or parts[0] != "components" or parts[2] != "parameters":
            continue
        cname, pname = parts[1], parts[3]
        for p in study.points:
            comp = p.data.get("components", {}).get(cname)
            if not isinstance(comp, dict) or not isinstance(comp.get("fmu"), str):
                continue
            target = comp["fmu"]
            info = infos.get(target)
            if info is None:
                continue
            own = (comp.get("map") or {}).get(pname, pname)
            if own not in info.variables and own.split("[")[0] not in info.variables:
                prefix = "grid" if key not in study.vary_keys else "vary"
                raise ScenarioError(study.source, _qkey(prefix, key), f"the FMU of component "
                                    f"{cname!r} ({target}) has no variable {own!r}")


# -- running -----------------------------------------------------------------------
def _row(study: Study, run: StudyRun, res: RunResult | None) -> dict[str, Any]:
    row: dict[str, Any] = {"run": run.run, "sample": run.sample}
    for c in study.columns:
        row[c] = run.values.get(c)
    if res is None:
        row["status"], row["error"] = "failed", _capped(run.invalid)
        return row
    row["status"], row["error"] = res.status, _capped(res.error)
    for k, v in res.metrics.items():
        if k in TIMING_METRICS or k in row:
            continue
        num = _number(v)
        if num is not None or v is None and k in _NUMERIC_OR_NONE:
            row[k] = num
    return row


def _capped(error: str | None) -> str | None:
    """An error for its runs.csv cell: at most :data:`MAX_ERROR_CHARS` characters."""
    if error is None or len(error) <= MAX_ERROR_CHARS:
        return error
    return error[:MAX_ERROR_CHARS - 3] + "..."


#: Metrics that may be None (no samples in the window) yet are columns of numbers.
_NUMERIC_OR_NONE = set(TRACKING_KEYS) | {"max_abs_u"}


def _number(v: Any) -> float | int | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, str) and v in ("inf", "-inf", "nan"):
        return float(v)
    return None


def _timing(res: RunResult | None, run: StudyRun) -> dict[str, Any]:
    t: dict[str, Any] = {"run": run.run, "worker": res.worker if res else "",
                         "seconds": res.seconds if res else 0.0}
    for k in TIMING_METRICS:
        t[k] = _number(res.metrics.get(k)) if res else None
    return t


def run_study(study: Study | str | Path, out: str | Path | None = None,
              workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, progress: bool | None = None,
              client: Any = None) -> dict[str, Any]:
    """Run a study and write its results (see the module docstring).

    Parameters
    ----------
    study : Study or path
        A loaded study, or a study file (or a shipped study's name).
    out : path, optional
        Output folder (default ``results/<study name>``).
    workers : int, optional
        Worker processes of a local Dask cluster (default: the CPUs usable here).
    scheduler : str, optional
        Address of an existing Dask scheduler to use instead.
    resume : bool
        Skip the runs already in ``out/runs.csv``.
    progress : bool, optional
        True: a progress bar; False: nothing; None (default): a bar on terminals, a
        line per tenth of the runs elsewhere (see :func:`~.engine.run_many`).
    client : distributed.Client, optional
        An open client to run on (tests, benchmarks).

    Returns
    -------
    dict
        What ``summary.json`` holds, plus ``executed`` (runs made now) and ``out_dir``.
    """
    from wmr_cosim.output.outdir import OutputLock, default_out_dir, prepare_out_dir

    if not isinstance(study, Study):
        study = load_study(study)
    out = Path(out) if out is not None else default_out_dir(study.name)
    made = prepare_out_dir(out)
    lock = OutputLock(out)
    lock.acquire()
    try:
        return _run_locked(study, out, workers, scheduler, resume, progress, client)
    except ScenarioError:  # refused before anything was written: no folder left either
        lock.release()
        if made:
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    finally:
        lock.release()


def _run_locked(study: Study, out: Path, workers, scheduler, resume, progress,
                client) -> dict[str, Any]:
    rows: dict[int, dict[str, Any]] = {}
    timings: dict[int, dict[str, Any]] = {}
    if resume:
        rows, timings = _read_previous(study, out)
    for r in study.runs:  # runs whose drawn scenario is invalid: failed rows, not run
        if r.invalid is not None and r.run not in rows:
            rows[r.run] = _row(study, r, None)
            timings[r.run] = _timing(None, r)
    todo = [r for r in study.runs if r.run not in rows]
    with contextlib.ExitStack() as stack:
        if todo:
            _build_fmus(study)
            if client is None:
                from .engine import cluster

                # A scheduler that cannot be used is refused before anything is written.
                client = stack.enter_context(cluster(workers, scheduler))
        if not resume:
            _clear(out)
        _write_study_json(study, out)
        return _run_todo(study, out, todo, rows, timings, progress, client)


def _run_todo(study: Study, out: Path, todo: list[StudyRun], rows: dict[int, dict],
              timings: dict[int, dict], progress, client) -> dict[str, Any]:
    """Run ``todo`` on ``client``, adding to ``rows`` and ``timings``; write everything."""
    by_run = {r.run: r for r in study.runs}
    tasks = []
    for r in todo:
        run_dir = str((out / "runs" / str(r.run)).resolve()) if study.keep_signals else None
        tasks.append(RunTask(key=r.run, data=r.data, source=study.scenario, out_dir=run_dir))
    state = {"last": time.monotonic(), "executed": 0}

    def on_result(res: RunResult) -> None:
        state["executed"] += 1
        run = by_run[res.key]
        rows[run.run] = _row(study, run, res)
        timings[run.run] = _timing(res, run)
        if time.monotonic() - state["last"] > CSV_INTERVAL:
            _write_csv(out / "runs.csv", _ordered(rows))
            state["last"] = time.monotonic()

    start = time.perf_counter()
    n_workers = len(client.nthreads()) if tasks else None
    try:
        if tasks:
            run_many(tasks, client=client, progress=progress, desc=study.name,
                     on_result=on_result)
    except BaseException:
        if rows:  # the runs that finished are written all the same
            _write_outputs(study, out, rows, timings, elapsed=time.perf_counter() - start,
                           executed=state["executed"], workers=n_workers, complete=False)
        raise
    summary = _write_outputs(study, out, rows, timings, elapsed=time.perf_counter() - start,
                             executed=state["executed"], workers=n_workers, complete=True)
    summary["out_dir"] = str(out)
    return summary


def _ordered(rows: dict[int, dict[str, Any]]) -> list[dict[str, Any]]:
    return [rows[k] for k in sorted(rows)]


def _clear(out: Path) -> None:
    """Remove the files of an earlier study in ``out`` (a fresh start)."""
    for name in ("runs.csv", "runs.parquet", "timings.csv", "summary.json", "summary.md",
                 "distributions.png"):
        (out / name).unlink(missing_ok=True)
    for png in out.glob("scatter_*.png"):
        png.unlink()
    if (out / "study.json").is_file() and (out / "runs").is_dir():
        shutil.rmtree(out / "runs", ignore_errors=True)
    (out / "study.json").unlink(missing_ok=True)


def _read_previous(study: Study, out: Path) -> tuple[dict[int, dict], dict[int, dict]]:
    """Rows of ``out/runs.csv`` (and their timings) that belong to this study.

    Raises
    ------
    ScenarioError
        Naming the file, when it is not one this study wrote (another study's, or a
        file that is not a study's runs.csv at all).
    """
    path = out / "runs.csv"
    if not path.is_file():
        return {}, {}
    by_run = {r.run: r for r in study.runs}
    rows = {}
    lines = _csv_rows(path)
    header = next(lines)
    missing = [c for c in (*_FIXED, *study.columns, "status", "error") if c not in header]
    if missing:
        raise ScenarioError(str(path), "", f"was written by another study (no column "
                            f"{missing[0]!r}); run without --resume or choose another "
                            "--out")
    metric_cols = header[header.index("error") + 1:]
    for line in lines:
        try:
            run_id = int(line["run"])
        except (TypeError, ValueError):
            continue
        run = by_run.get(run_id)
        if run is None:
            continue  # not a run of this study (fewer samples now): dropped
        for c in study.columns:
            if csv_read(line[c] or "") != _cell(run.values.get(c)):
                raise ScenarioError(str(path), c, f"run {run_id} has {short(line[c])} here "
                                    f"and {_cell(run.values.get(c))!r} in the study; it was "
                                    "written by another study (or seed): run without "
                                    "--resume or choose another --out")
        row = _row(study, run, RunResult(key=run_id, ok=line["status"] == "ok",
                                         error=csv_read(line["error"] or "") or None))
        for c in metric_cols:
            row[c] = _parse_number(line.get(c))
        rows[run_id] = row
    return rows, _read_timings(out / "timings.csv", rows)


def _read_timings(path: Path, rows: dict[int, dict]) -> dict[int, dict]:
    """The rows of ``timings.csv`` of the runs in ``rows``."""
    timings = {}
    if path.is_file():
        lines = _csv_rows(path)
        next(lines)
        for line in lines:
            try:
                run_id = int(line["run"])
            except (TypeError, ValueError, KeyError):
                continue
            if run_id in rows:
                timings[run_id] = {k: (csv_read(v or "") if k == "worker"
                                       else _float_or_none(v)) for k, v in line.items()}
                timings[run_id]["run"] = run_id
    for run_id in rows:
        timings.setdefault(run_id, {"run": run_id, "worker": "", "seconds": None})
    return timings


def _csv_rows(path: Path) -> Iterator[Any]:
    """The header of a CSV file this module wrote (first), then its rows one by one,
    each line read with a bound (:data:`MAX_CSV_LINE`).

    Raises
    ------
    ScenarioError
        Naming the file and the line, when a line is too long or is not CSV.
    """
    def bounded(f):
        while True:
            line = f.readline(MAX_CSV_LINE + 1)
            if not line:
                return
            if len(line) > MAX_CSV_LINE:
                raise ScenarioError(str(path), "", f"line {reader.line_num + 1} is longer "
                                    f"than {MAX_CSV_LINE:,} characters; expected a file a "
                                    "study wrote: run without --resume or choose another "
                                    "--out")
            yield line

    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(bounded(f))
        try:
            yield list(reader.fieldnames or [])
            yield from reader
        except (csv.Error, UnicodeDecodeError) as exc:
            raise ScenarioError(str(path), "", f"line {reader.line_num + 1}: cannot be read "
                                f"({one_line(exc)}); expected a file a study wrote: run "
                                "without --resume or choose another --out") from None


def _parse_number(v: str | None) -> float | int | None:
    """A metric cell back as written: ints without a point, floats with one."""
    if v in ("", None):
        return None
    if re.fullmatch(r"-?[0-9]+", v):
        return int(v)
    return _float_or_none(v)


def _build_fmus(study: Study) -> None:
    """Build the built-in FMUs the runs use, once here, not in each worker at once."""
    from wmr_cosim.hosting.fmi.builtins import builtin_fmu, is_builtin

    names = {c.get("fmu").lower() for p in study.points
             for c in p.data.get("components", {}).values()
             if isinstance(c, dict) and isinstance(c.get("fmu"), str)}
    for n in sorted(n for n in names if is_builtin(n)):
        builtin_fmu(n)


def _float_or_none(v: str | None) -> float | None:
    try:
        return float(v) if v not in ("", None) else None
    except ValueError:
        return None


# -- writing -------------------------------------------------------------------------
def _columns(rows: list[dict[str, Any]]) -> list[str]:
    cols: list[str] = []
    seen = set()
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def _csv_text(v: Any) -> str:
    """A value as its CSV cell: numbers as Python writes them, texts as
    :func:`~wmr_cosim.output.outdir.csv_text` (never a formula)."""
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return csv_text(_cell(v))


def _write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str] | None = None
               ) -> None:
    cols = columns or _columns(rows)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_csv_text(r.get(c)) for c in cols])
    os.replace(tmp, path)


def _write_parquet(path: Path, rows: list[dict[str, Any]], study: Study) -> str | None:
    """``runs.parquet``; returns why it was not written, or None."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return "pyarrow is not installed (pip install \"wmr-cosim[studies]\"): no runs.parquet"
    cols = _columns(rows)
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        present = [v for v in vals if v is not None]
        if c in _FIXED:
            arrays[c] = pa.array(vals, type=pa.int64())
        elif present and all(isinstance(v, bool) for v in present):
            arrays[c] = pa.array(vals, type=pa.bool_())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                             for v in present):
            arrays[c] = pa.array([None if v is None else float(v) for v in vals],
                                 type=pa.float64())
        elif c in study.columns or c in ("status", "error"):
            arrays[c] = pa.array([None if v is None else _cell(v) for v in vals],
                                 type=pa.string())
        else:
            arrays[c] = pa.array([None if v is None else float(v) for v in vals],
                                 type=pa.float64())
    table = pa.table(arrays)
    table = table.replace_schema_metadata({"study": study.name, "seed": str(study.seed)})
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return None


def _write_study_json(study: Study, out: Path) -> None:
    from wmr_cosim.output.outdir import write_json_atomic

    write_json_atomic(out / "study.json", jsonable({
        "name": study.name, "source": study.source, "scenario": study.scenario,
        "samples": study.samples, "seed": study.seed, "columns": study.columns,
        "varied": study.vary_keys, "common_overrides": study.common,
        "grid_points": [{"point": p.index, "label": p.label, "values": p.values,
                         "overrides": p.overrides} for p in study.points],
        "runs": [{"run": r.run, "sample": r.sample, "point": r.point,
                  "overrides": r.overrides} for r in study.runs],
    }))


def _stats(values: list[float]) -> dict[str, Any]:
    a = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=float)
    if a.size == 0:
        return {"n": 0, "median": None, "p90": None, "max": None}
    return {"n": int(a.size), "median": float(np.median(a)),
            "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def summarise(study: Study, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per grid point: runs, failures, and median, p90 and max of each metric (ok runs)."""
    cols = _columns(rows)
    metric_cols = [c for c in cols if c not in (*_FIXED, *study.columns, "status", "error")]
    point_of = {r.run: r.point for r in study.runs}
    out = []
    for p in study.points:
        mine = [r for r in rows if point_of.get(r["run"]) == p.index]
        ok = [r for r in mine if r["status"] == "ok"]
        out.append({
            "point": p.index, "label": p.label, "values": p.values, "runs": len(mine),
            "failures": len(mine) - len(ok),
            "metrics": {m: _stats([r.get(m) for r in ok]) for m in metric_cols
                        if any(r.get(m) is not None for r in ok)},
        })
    return out


def _write_outputs(study: Study, out: Path, rows_by_run: dict[int, dict[str, Any]],
                   timings: dict[int, dict[str, Any]], elapsed: float, executed: int,
                   workers: int | None, complete: bool) -> dict[str, Any]:
    from wmr_cosim.output.outdir import write_json_atomic

    rows = _ordered(rows_by_run)
    if rows:
        _write_csv(out / "runs.csv", rows)
    t_rows = [timings[k] for k in sorted(timings)]
    if t_rows:
        _write_csv(out / "timings.csv", t_rows,
                   ["run", "worker", "seconds", *TIMING_METRICS])
    notes = []
    if rows:
        why = _write_parquet(out / "runs.parquet", rows, study)
        if why:
            notes.append(why)
    points = summarise(study, rows)
    errors: dict[str, int] = {}
    for r in rows:
        if r["status"] != "ok":
            e = (r.get("error") or "unknown")
            e = e if len(e) <= 200 else e[:197] + "..."
            errors[e] = errors.get(e, 0) + 1
    summary = {
        "study": study.name, "description": study.description, "scenario": study.scenario,
        "samples": study.samples, "seed": study.seed, "runs": len(study.runs),
        "finished": len(rows), "failed": sum(r["status"] != "ok" for r in rows),
        "complete": complete and len(rows) == len(study.runs), "executed": executed,
        "workers": workers, "elapsed_s": elapsed,
        "run_seconds": sum(t.get("seconds") or 0.0 for t in t_rows),
        "key_metrics": study.key_metrics,
        "columns": study.columns, "grid_points": points,
        "failure_reasons": [{"error": e, "count": n}
                            for e, n in sorted(errors.items(), key=lambda x: -x[1])],
        "notes": notes,
    }
    summary = jsonable(summary)
    write_json_atomic(out / "summary.json", summary)
    (out / "summary.md").write_text(markdown(summary), encoding="utf-8")
    if study.plots and rows:
        try:
            summary["plots"] = [p.name for p in write_plots(study, rows, out)]
        except Exception as exc:  # a plot is not worth the study's results
            notes.append(f"plots failed: {type(exc).__name__}: {exc}")
        write_json_atomic(out / "summary.json", summary)
    return summary


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, str):
        return v
    return f"{v:.3g}"


def markdown(summary: dict[str, Any]) -> str:
    """``summary.md``: per key metric a table of the grid points; the failure reasons."""
    lines = [f"# Study {markdown_cell(summary['study'])}", ""]
    if summary.get("description"):
        lines += [summary["description"], ""]
    lines.append(f"{summary['finished']} of {summary['runs']} runs finished, "
                 f"{summary['failed']} failed; {summary['samples']} samples per grid point, "
                 f"seed {summary['seed']}. Statistics over the runs with status ok.")
    lines.append("")
    for m in summary["key_metrics"]:
        lines += [f"## {m}", "", "| grid point | runs | failed | median | p90 | max |",
                  "|---|---:|---:|---:|---:|---:|"]
        for p in summary["grid_points"]:
            s = p["metrics"].get(m, {})
            lines.append(f"| {markdown_cell(p['label'])} | {p['runs']} | {p['failures']} | "
                         f"{_fmt(s.get('median'))} | {_fmt(s.get('p90'))} | "
                         f"{_fmt(s.get('max'))} |")
        lines.append("")
    if summary["failure_reasons"]:
        lines += ["## Failures", "", "| runs | reason |", "|---:|---|"]
        for f in summary["failure_reasons"][:20]:
            lines.append(f"| {f['count']} | {markdown_cell(f['error'])} |")
        lines.append("")
    for n in summary.get("notes", []):
        lines.append(f"Note: {n}")
    return "\n".join(lines).rstrip() + "\n"


def _log_scale(values: np.ndarray) -> bool:
    v = values[np.isfinite(values)]
    return v.size > 0 and bool(np.all(v > 0)) and v.max() / v.min() > 100.0


def write_plots(study: Study, rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """``distributions.png`` and one ``scatter_<metric>.png`` per key metric."""
    from wmr_cosim.output.plots import pyplot

    plt = pyplot()
    point_of = {r.run: r.point for r in study.runs}
    ok = [r for r in rows if r["status"] == "ok"]
    labels = [p.label for p in study.points]
    written = []
    metrics = [m for m in study.key_metrics if any(r.get(m) is not None for r in ok)]
    if not metrics:
        return written
    n = len(metrics)
    ncol = min(2, n)
    nrow = math.ceil(n / ncol)
    height = 3.2 * nrow + 0.6
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, height), squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        groups = []
        for p in study.points:
            vals = [r[m] for r in ok if point_of[r["run"]] == p.index and r.get(m) is not None]
            groups.append(np.asarray(vals, dtype=float))
        allv = np.concatenate([g for g in groups if g.size]) if any(g.size for g in groups) \
            else np.zeros(0)
        ax.boxplot([g[np.isfinite(g)] if g.size else [np.nan] for g in groups],
                   tick_labels=labels, showfliers=True)
        if _log_scale(allv):
            ax.set_yscale("log")
        ax.set_title(m, fontsize=10)
        ax.tick_params(axis="x", labelrotation=20 if len(labels) > 2 else 0, labelsize=8)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{study.name}: distribution per grid point ({len(ok)} ok runs)",
                 fontsize=11)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.6 / height, top=1 - 0.65 / height,
                        wspace=0.22, hspace=0.6)
    written.append(_save(fig, out / "distributions.png", plt))

    params = [k for k in study.vary_keys]
    if not params:
        return written
    for m in metrics:
        ncol = min(4, len(params))
        nrow = math.ceil(len(params) / ncol)
        height = 2.7 * nrow + 0.7
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.3 * ncol, height), squeeze=False,
                                 sharey=True)
        yall = np.asarray([r[m] for r in ok if r.get(m) is not None], dtype=float)
        for ax, k in zip(axes.flat, params):
            xs_all = [r.get(k) for r in ok]
            numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool)
                          for x in xs_all)
            cats = sorted({_cell(x) for x in xs_all}) if not numeric else []
            for p in study.points:
                pr = [r for r in ok if point_of[r["run"]] == p.index and r.get(m) is not None]
                if not pr:
                    continue
                x = [r[k] if numeric else cats.index(_cell(r[k])) for r in pr]
                ax.scatter(x, [r[m] for r in pr], s=9, alpha=0.6, label=p.label,
                           color=f"C{p.index % 10}")
            if not numeric:
                ax.set_xticks(range(len(cats)), cats, fontsize=7)
            ax.set_xlabel(k.split(".")[-1], fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
        if _log_scale(yall):
            axes.flat[0].set_yscale("log")
        for row in axes:
            row[0].set_ylabel(m, fontsize=9)
        for ax in list(axes.flat)[len(params):]:
            ax.set_visible(False)
        handles, lab = axes.flat[0].get_legend_handles_labels()
        if handles:
            fig.legend(handles, lab, loc="upper right", bbox_to_anchor=(0.985, 0.995),
                       fontsize=8, markerscale=1.5, ncol=min(len(handles), 4),
                       frameon=False)
        fig.suptitle(f"{study.name}: {m} against the varied parameters", fontsize=11,
                     x=0.02, ha="left")
        fig.subplots_adjust(left=0.07, right=0.985, bottom=0.5 / height,
                            top=1 - 0.6 / height, wspace=0.08, hspace=0.5)
        written.append(_save(fig, out / f"scatter_{_safe(m)}.png", plt))
    return written


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def _save(fig, path: Path, plt) -> Path:
    """Write ``fig`` as a small PNG: 72 dpi, fixed margins (tight_layout would draw
    every figure twice), 256 colours."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, dpi=72, format="png")
    plt.close(fig)
    try:
        from PIL import Image

        buf.seek(0)
        with Image.open(buf) as im:
            im.convert("RGB").quantize(256).save(path, optimize=True)
    except ImportError:  # matplotlib depends on Pillow; without it, the plain PNG
        path.write_bytes(buf.getvalue())
    return path
