"""Bad input of every kind is refused with exit status 2 and one line naming file and key.

A hypothesis property test generates malformed scenarios from a valid one (wrong types,
missing and unknown keys, bad numbers, NaN and infinities, zero and negative steps, steps
that do not divide, broken connections, random text, empty files) and ``--set``
overrides with bad paths and values. Each goes through ``wmr_cosim.cli.main.main``
in-process (fast); a few go through the console command in a subprocess to show that no
traceback reaches stderr. Files that are not usable FMUs are checked one by one.
"""

from __future__ import annotations

import copy
import math
import os
import re
import shutil
import sys
import zipfile
from pathlib import Path

import pytest
from cli_runner import run_command
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenario_builder import open_loop
from toml_writer import dumps
from wmr_cosim.cli.main import main

# The shared open loop (a voltage schedule driving the Python plant), every simulation
# key set.
BASE = open_loop(name="base")
BASE["simulation"].update(start_time=0.0, settle_time=0.0, algorithm="gauss-seidel",
                          order=["driver", "plant"])
BASE["metrics"] = {"plant": "plant"}

HYPOTHESIS = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                      suppress_health_check=[HealthCheck.function_scoped_fixture,
                                             HealthCheck.too_slow])
BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def run_cli(path: Path, capsys, *extra: str) -> tuple[int, str]:
    out = path.parent / "out"
    shutil.rmtree(out, ignore_errors=True)
    rc = main(["run", str(path), "--out", str(out), "--no-plots", *extra])
    captured = capsys.readouterr()
    assert not (out / "signals.csv").exists(), "refused input must not start a run"
    return rc, captured.err


def assert_refused(rc: int, err: str, source: str, key: str | None) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"error: {source}"), (source, err)
    if key is not None:
        assert f": {key}" in lines[0], (key, err)


# -- strategies ------------------------------------------------------------------------
def at(data: dict, dotted: str):
    *parents, last = dotted.split(".")
    node = data
    for p in parents:
        node = node[p]
    return node, last


NUMBER_KEYS = ["simulation.stop_time", "simulation.base_step", "simulation.start_time",
               "simulation.settle_time", "components.driver.step", "components.plant.step"]
POSITIVE_KEYS = ["simulation.stop_time", "simulation.base_step", "components.driver.step",
                 "components.plant.step"]
NONNEGATIVE_KEYS = ["simulation.start_time", "simulation.settle_time"]
TABLE_KEYS = ["simulation", "components", "components.driver", "components.plant",
              "components.plant.parameters", "components.driver.parameters", "metrics",
              "components.plant.map"]
STRING_KEYS = ["name", "description", "components.driver.type", "components.plant.type",
               "simulation.algorithm"]

scalars = st.one_of(st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=3)),
    max_leaves=8)
non_numbers = values.filter(lambda v: isinstance(v, (bool, str, list, dict)))
non_tables = values.filter(lambda v: not isinstance(v, dict))
non_strings = values.filter(lambda v: not isinstance(v, str))
bad_positive = st.one_of(st.sampled_from([0.0, 0, -0.0, math.nan, math.inf, -math.inf]),
                         st.floats(max_value=0.0, allow_nan=False),
                         st.integers(max_value=0))
bad_nonnegative = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf]),
                            st.floats(max_value=-1e-300, allow_nan=False),
                            st.integers(max_value=-1))
# Names for unknown keys: mostly plain identifiers, sometimes any text at all (dots,
# quotes, newlines: the message must still be one line).
key_names = st.one_of(st.from_regex(r"\A[a-z][a-z0-9_]{0,12}\Z"), st.text(min_size=1,
                                                                           max_size=12))


@st.composite
def wrong_type(draw):
    kind = draw(st.sampled_from(["number", "table", "string", "list"]))
    if kind == "number":
        key = draw(st.sampled_from(NUMBER_KEYS))
        value = draw(non_numbers)
    elif kind == "table":
        key = draw(st.sampled_from(TABLE_KEYS))
        value = draw(non_tables)
    elif kind == "string":
        key = draw(st.sampled_from(STRING_KEYS))
        value = draw(non_strings)
    else:
        key = draw(st.sampled_from(["connections", "simulation.order",
                                    "components.plant.record"]))
        value = draw(values.filter(lambda v: not isinstance(v, list)))
    data = copy.deepcopy(BASE)
    node, last = at(data, key)
    node[last] = value
    return data, key


@st.composite
def bad_number(draw):
    data = copy.deepcopy(BASE)
    if draw(st.booleans()):
        key = draw(st.sampled_from(POSITIVE_KEYS))
        value = draw(bad_positive)
    else:
        key = draw(st.sampled_from(NONNEGATIVE_KEYS))
        value = draw(bad_nonnegative)
    node, last = at(data, key)
    node[last] = value
    return data, key


@st.composite
def steps_that_do_not_divide(draw):
    data = copy.deepcopy(BASE)
    k = draw(st.integers(1, 50))
    frac = draw(st.floats(0.01, 0.99))
    key = draw(st.sampled_from(["components.driver.step", "components.plant.step",
                                "simulation.stop_time"]))
    node, last = at(data, key)
    node[last] = 0.02 * (k + frac)
    return data, key


@st.composite
def absurd_grid(draw):
    """Valid-looking numbers whose grid is absurd: far too many steps, or none at all."""
    data = copy.deepcopy(BASE)
    case = draw(st.sampled_from(["tiny_base", "huge_stop", "huge_base", "huge_step"]))
    sim = data["simulation"]
    if case == "tiny_base":
        sim["base_step"] = draw(st.sampled_from([1e-300, 1e-12, 5e-324]))
        key = None  # the base step, or the first component step, is named
    elif case == "huge_stop":
        sim["stop_time"] = draw(st.sampled_from([1e12, 1e300, 1.7976931348623157e308]))
        key = None
    elif case == "huge_base":
        sim["base_step"] = draw(st.sampled_from([2.0, 1e300, 1.7976931348623157e308]))
        key = "simulation.stop_time"
    else:
        data["components"]["plant"]["step"] = 1.7976931348623157e308
        key = "components.plant.step"
    return data, key


@st.composite
def missing_key(draw):
    data = copy.deepcopy(BASE)
    key, named = draw(st.sampled_from([
        ("simulation", "simulation"), ("components", "components"),
        ("simulation.stop_time", "simulation.stop_time"),
        ("simulation.base_step", "simulation.base_step"),
        ("components.driver.step", "components.driver.step"),
        ("components.plant.step", "components.plant.step"),
        ("components.plant.type", "components.plant"),
        ("components.driver.type", "components.driver"),
    ]))
    node, last = at(data, key)
    del node[last]
    return data, named


@st.composite
def unknown_key(draw):
    data = copy.deepcopy(BASE)
    where = draw(st.sampled_from(["", "simulation", "components.driver", "components.plant",
                                  "metrics"]))
    allowed = {"": ["name", "description", "simulation", "components", "connections",
                    "metrics"],
               "simulation": list(BASE["simulation"]),
               "components.driver": ["fmu", "type", "step", "parameters", "map", "record"],
               "components.plant": ["fmu", "type", "step", "parameters", "map", "record"],
               "metrics": ["plant", "reference", "controller"]}[where]
    name = draw(key_names.filter(lambda n: n not in allowed))
    table = data
    for p in where.split(".") if where else []:
        table = table[p]
    table[name] = draw(values)
    if not BARE.match(name):
        return data, None  # quoted in the message; one line is what is checked
    return data, f"{where}.{name}" if where else name


@st.composite
def bad_component(draw):
    """A new component whose name or table is wrong."""
    data = copy.deepcopy(BASE)
    name = draw(key_names.filter(lambda n: n not in BASE["components"]))
    if name.isidentifier():
        data["components"][name] = draw(st.one_of(
            non_tables,
            st.fixed_dictionaries({"step": st.just(0.1)}),  # neither fmu nor type
            st.fixed_dictionaries({"type": st.sampled_from(
                ["", "nocolon", "a:b:c", ":X", "x:", "components.nothere_xyz:X",
                 "components.sources:NoSuchClass"]), "step": st.just(0.1)}),
        ))
    else:
        data["components"][name] = copy.deepcopy(BASE["components"]["driver"])
    data["simulation"].pop("order")
    return data, (f"components.{name}" if BARE.match(name) else None)


@st.composite
def bad_parameters(draw):
    data = copy.deepcopy(BASE)
    params = data["components"]["plant"]["parameters"]
    case = draw(st.sampled_from(["value", "unknown", "driver"]))
    if case == "value":
        name = draw(st.sampled_from(["h_max", "r", "m_c", "R_a", "eps_sgn"]))
        params[name] = draw(st.one_of(non_numbers, bad_positive))
        key = "components.plant.parameters"
    elif case == "unknown":
        params[draw(key_names.filter(lambda n: n not in ("h_max", "r", "b", "d", "m_c", "m_w",
                                                         "I_c", "I_m", "K1", "K2", "R_a",
                                                         "L_a", "x0", "y0", "theta0", "v0",
                                                         "omega0", "eps_sgn", "F_v_lin",
                                                         "F_c_lin", "F_v_ang", "F_c_ang")))
               ] = 1.0
        key = "components.plant.parameters"
    else:
        p = data["components"]["driver"]["parameters"]
        which = draw(st.sampled_from(["times", "u_r"]))
        p[which] = draw(st.one_of(non_numbers.filter(lambda v: not _one_finite_number(v)),
                                  st.just([math.nan]), st.just([0.0, 0.0])))
        key = "components.driver.parameters"
    return data, key


def _one_finite_number(v) -> bool:
    """A list that a one-entry Schedule accepts, e.g. [5] or [true]."""
    return (isinstance(v, list) and len(v) == 1 and isinstance(v[0], (int, float))
            and math.isfinite(v[0]))


@st.composite
def bad_connections(draw):
    data = copy.deepcopy(BASE)
    ends = st.one_of(st.sampled_from(["driver.u_r", "plant.x", "plant.u_r", "driver.nope",
                                      "plant", "nobody.x", "driver.", ".x", "plant.u_l"]),
                     st.text(max_size=10))
    entry = st.one_of(values, st.lists(ends, max_size=3),
                      st.fixed_dictionaries({"from": ends}), st.fixed_dictionaries(
                          {"from": ends, "to": ends, "via": ends}))
    conns = draw(st.lists(entry, min_size=1, max_size=3))
    valid = {("driver.u_r", "plant.u_r"), ("driver.u_l", "plant.u_l"),
             ("driver.u_r", "plant.u_l"), ("driver.u_l", "plant.u_r")}
    if all(isinstance(c, list) and len(c) == 2 and all(isinstance(e, str) for e in c)
           and tuple(c) in valid for c in conns):
        conns.append(["plant.x", "driver.u_r"])  # would be valid: break it
    data["connections"] = conns
    return data, None  # "connections" or "connections[i]"


@st.composite
def bad_order_or_metrics(draw):
    data = copy.deepcopy(BASE)
    if draw(st.booleans()):
        order = draw(st.lists(st.one_of(st.sampled_from(["driver", "plant", "x"]), values),
                              max_size=4))
        if sorted(map(repr, order)) == sorted(map(repr, ["driver", "plant"])):
            order.append("plant")
        data["simulation"]["order"] = order
        return data, "simulation.order"
    role = draw(st.sampled_from(["plant", "reference", "controller"]))
    data["metrics"][role] = draw(values.filter(lambda v: v not in ("driver", "plant")))
    return data, f"metrics.{role}"


scenario_mutations = st.one_of(wrong_type(), bad_number(), steps_that_do_not_divide(),
                               absurd_grid(), missing_key(), unknown_key(), bad_component(),
                               bad_parameters(), bad_connections(), bad_order_or_metrics())


# -- the property tests ---------------------------------------------------------------
def test_the_base_scenario_is_valid(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(dumps(BASE))
    assert main(["run", str(path), "--out", str(tmp_path / "ok"), "--no-plots"]) == 0
    assert (tmp_path / "ok" / "signals.csv").exists()


@HYPOTHESIS
@given(mutation=scenario_mutations)
def test_malformed_scenarios_are_refused(tmp_path, capsys, mutation):
    data, key = mutation
    path = tmp_path / "bad.toml"
    path.write_text(dumps(data), encoding="utf-8")
    rc, err = run_cli(path, capsys)
    assert_refused(rc, err, str(path), key)


@HYPOTHESIS
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=100),
                      st.sampled_from(["", " ", "\n\n", "\t", "# only a comment\n"])),
       cut=st.integers(0, 2000), junk=st.sampled_from(["[", "= 1", "x = ", "[[a]", "\x00",
                                                       "a = 1\na = 2", "]"]))
def test_random_and_broken_files_are_refused(tmp_path, capsys, text, cut, junk):
    """Random text, random bytes, empty files and valid scenarios with junk inserted."""
    path = tmp_path / "bad.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    rc, err = run_cli(path, capsys)
    assert_refused(rc, err, str(path), None)
    good = dumps(BASE)
    pos = cut % (len(good) + 1)
    pos = good.rfind("\n", 0, pos) + 1  # at the start of a line: always a broken file
    path.write_text(good[:pos] + junk + "\n" + good[pos:], encoding="utf-8")
    rc, err = run_cli(path, capsys)
    assert_refused(rc, err, str(path), None)


set_keys = st.one_of(
    st.sampled_from(["simulation.stop_time", "simulation.base_step", "components.plant.step",
                     "simulation.order", "components.plant.parameters.h_max",
                     "components.plant", "simulation", "connections", "metrics.plant"]),
    st.lists(key_names, min_size=1, max_size=4).map(".".join),
    st.sampled_from(["", ".", "a..b", "simulation.", ".stop_time", "connections.0",
                     "simulation.stop_time.x", "name.first"]))
set_values = st.one_of(st.sampled_from(["", "abc", "nan", "inf", "-1", "0", "0.03", "[1,",
                                        "{a=1}", "true", '"x"', "1e400", "1\nname=2",
                                        "[]", "{}"]),
                       st.text(max_size=15))


@HYPOTHESIS
@given(key=set_keys, value=set_values, with_equals=st.booleans())
def test_bad_set_overrides_are_refused_or_run(tmp_path, capsys, key, value, with_equals):
    """Any ``--set`` is either refused (exit 2, one line) or applied to a valid scenario.

    Some generated overrides are valid (``simulation.stop_time=0.04``); those must run.
    """
    path = tmp_path / "s.toml"
    path.write_text(dumps(BASE), encoding="utf-8")
    override = f"{key}={value}" if with_equals else key
    if "=" in override and override.split("=", 1)[0].strip() in (
            "simulation.stop_time", "simulation.settle_time", "simulation.start_time"):
        # a valid time could make a long run; keep them short or make them invalid
        override = override.split("=", 1)[0] + "=" + (value if not _short_time(value)
                                                       else "0.04")
    rc, err = run_cli_set(path, capsys, override)
    if rc == 0:
        return
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"error: {path}") or lines[0].startswith("error: --set"), err


def _short_time(value: str) -> bool:
    try:
        return math.isfinite(float(value)) and float(value) > 0
    except ValueError:
        return False


def run_cli_set(path: Path, capsys, override: str) -> tuple[int, str]:
    out = path.parent / "out"
    shutil.rmtree(out, ignore_errors=True)
    rc = main(["run", str(path), "--out", str(out), "--no-plots", "--set", override])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("override, key", [
    ("simulation.stop_time=nan", "simulation.stop_time"),
    ("simulation.stop_time=1e400", "simulation.stop_time"),
    ("simulation.base_step=0", "simulation.base_step"),
    ("components.plant.step=0.03", "components.plant.step"),
    ("components.plant=5", "components.plant"),
    ("components.driver.parameters.times=abc", "components.driver.parameters"),
    ("simulation.stop_time=1\nname=2", "simulation.stop_time"),
    ("metrics.plant=[1]", "metrics.plant"),
    ("simulation.order=[1, 2]", "simulation.order"),
])
def test_set_with_bad_values_names_the_key(tmp_path, capsys, override, key):
    path = tmp_path / "s.toml"
    path.write_text(dumps(BASE), encoding="utf-8")
    rc, err = run_cli_set(path, capsys, override)
    assert_refused(rc, err, str(path), key)


def test_unknown_key_with_a_newline_gives_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(dumps(BASE) + '\n[components.plant.map]\n"a\\nb.c" = 3\n')
    rc, err = run_cli(path, capsys)
    assert_refused(rc, err, str(path), 'components.plant.map."a\\nb.c"')


# -- output folder ----------------------------------------------------------------------
def test_output_folder_that_is_a_file(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(dumps(BASE))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = main(["run", str(path), "--out", str(blocker / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "output folder" in err and str(blocker) in err


# -- files that are not usable FMUs ------------------------------------------------------
def _plant_fmu(tmp_path: Path, target: str) -> Path:
    data = copy.deepcopy(BASE)
    data["components"]["plant"] = {"fmu": target, "step": 0.02}
    path = tmp_path / "fmu.toml"
    path.write_text(dumps(data))
    return path


def _rewrite(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            res = edit(item.filename, zin.read(item.filename))
            if res is not None:
                zout.writestr(res[0], res[1])
    return dst


def _no_interface(name, data):
    if name == "modelDescription.xml":
        text = re.sub(r"\s*<(CoSimulation|ModelExchange)\b[^>]*[^/]>.*?</\1>", "",
                      data.decode(), flags=re.S)
        text = re.sub(r"\s*<(CoSimulation|ModelExchange)\b[^>]*/>", "", text)
        return name, text.encode()
    return name, data


FMU_CASES = {
    "directory": (lambda tmp, fmu: (tmp / "dir.fmu").mkdir() or tmp / "dir.fmu",
                  "is a folder"),
    "text file": (lambda tmp, fmu: (tmp / "t.fmu").write_text("hello") and tmp / "t.fmu",
                  "not an FMU"),
    "empty file": (lambda tmp, fmu: (tmp / "e.fmu").write_bytes(b"") or tmp / "e.fmu",
                   "not an FMU"),
    "zip without model description": (
        lambda tmp, fmu: _rewrite(fmu, tmp / "z.fmu", lambda n, d: None if
                                  n == "modelDescription.xml" else (n, d)),
        "no modelDescription.xml"),
    "broken model description": (
        lambda tmp, fmu: _rewrite(fmu, tmp / "b.fmu", lambda n, d: (n, b"<fmiModelDescr")
                                  if n == "modelDescription.xml" else (n, d)),
        "cannot read modelDescription.xml"),
    "another platform": (
        lambda tmp, fmu: _rewrite(fmu, tmp / "w.fmu", lambda n, d: (n.replace(
            "binaries/linux64/WMR.so", "binaries/darwin64/WMR.dylib"), d)),
        "no binary for this platform"),
    "no interface": (lambda tmp, fmu: _rewrite(fmu, tmp / "none.fmu", _no_interface),
                     "offers no interface"),
    "corrupt binary": (
        lambda tmp, fmu: _rewrite(fmu, tmp / "c.fmu", lambda n, d: (n, b"\x7fELF garbage")
                                  if n.endswith(".so") else (n, d)),
        "could not be initialised"),
}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux64 binaries")
@pytest.mark.parametrize("case", sorted(FMU_CASES))
def test_files_that_are_not_usable_fmus(tmp_path, capsys, wmr_fmu, case):
    make, needle = FMU_CASES[case]
    target = make(tmp_path, wmr_fmu)
    path = _plant_fmu(tmp_path, str(target))
    cwd = os.getcwd()
    rc, err = run_cli(path, capsys)
    assert_refused(rc, err, str(path), "components.plant")
    assert needle in err, err
    assert os.getcwd() == cwd  # FMPy's failed load does not strand the process


@pytest.mark.parametrize("params, key", [
    ({"m_c": "heavy"}, "components.plant.parameters.m_c"),
    ({"m_c": True}, "components.plant.parameters.m_c"),
    ({"m_c": -1.0}, "components.plant.parameters"),   # only the FMU itself knows
    ({"h_max": 0.0}, "components.plant.parameters"),
    ({"x": 1.0}, "components.plant.parameters.x"),    # an output, not a parameter
])
def test_fmu_parameters_of_the_wrong_type_or_range(tmp_path, capsys, wmr_fmu, params, key):
    data = copy.deepcopy(BASE)
    data["components"]["plant"] = {"fmu": str(wmr_fmu), "step": 0.02, "parameters": params}
    path = tmp_path / "p.toml"
    path.write_text(dumps(data))
    rc, err = run_cli(path, capsys)
    assert_refused(rc, err, str(path), key)


# -- the console command: no traceback reaches the user -------------------------------
SUBPROCESS_CASES = [
    ("broken toml", "[simulation\n", []),
    ("nan step", dumps(BASE).replace("step = 0.1", "step = nan"), []),
    ("bad --set", dumps(BASE), ["--set", "components.plant.parameters.h_max=[1,"]),
    ("unhashable metrics role", dumps(BASE).replace('plant = "plant"', "plant = [1]"), []),
]


@pytest.mark.parametrize("case", [c[0] for c in SUBPROCESS_CASES])
def test_console_command_prints_one_line_and_no_traceback(tmp_path, case):
    _, text, extra = next(c for c in SUBPROCESS_CASES if c[0] == case)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    proc = run_command("run", str(path), "--out", str(tmp_path / "out"), "--no-plots", *extra,
                       cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith(f"error: {path}")


def test_version_and_debug_keep_the_conventions(tmp_path, capsys):
    """``--version`` prints the installed version; ``--debug`` adds the traceback of a
    bad input and keeps its exit status 2 (it turned it into 1 before)."""
    from importlib import metadata

    from wmr_cosim.cli.main import main

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"wmr-cosim {metadata.version('wmr-cosim')}"
    missing = tmp_path / "missing.toml"
    assert main(["--debug", "run", str(missing), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "ScenarioError" in err
    assert err.strip().splitlines()[-1].startswith("error: ") and str(missing) in err
