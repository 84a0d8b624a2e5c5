"""A model description with more variables than the user allows is refused before FMPy
builds its tree (a million variables took minutes and gigabytes to read)."""

from __future__ import annotations

import zipfile

import pytest
from wmr_cosim.hosting.fmi.description import VARIABLES_ENV, FmuFileError, count_variables, read_fmu

HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" '
        'modelName="Many" guid="{0}"><CoSimulation modelIdentifier="Many"/><ModelVariables>')


def _many(folder, n: int):
    rows = "".join(f'<ScalarVariable name="v{i}" valueReference="{i}" causality="output">'
                   '<Real/></ScalarVariable>' for i in range(n))
    path = folder / "Many.fmu"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", HEAD + rows + "</ModelVariables><ModelStructure>"
                    "</ModelStructure></fmiModelDescription>")
    return path


def test_variables_are_counted_without_the_tree(tmp_path):
    assert count_variables(_many(tmp_path, 250), limit=1000) == 250


def test_more_variables_than_the_limit_are_refused_naming_the_variable(tmp_path, monkeypatch):
    path = _many(tmp_path, 300)
    monkeypatch.setenv(VARIABLES_ENV, "200")
    with pytest.raises(FmuFileError, match=f"more than 200 model variables.*{VARIABLES_ENV}"):
        read_fmu(path)


def test_a_bad_limit_names_the_variable(tmp_path, monkeypatch):
    monkeypatch.setenv(VARIABLES_ENV, "many")
    with pytest.raises(FmuFileError, match=f"{VARIABLES_ENV}='many'"):
        read_fmu(_many(tmp_path, 3))


def test_the_refusal_is_exit_2_through_the_command(tmp_path, monkeypatch, capsys):
    from wmr_cosim.cli.main import main

    monkeypatch.setenv(VARIABLES_ENV, "10")
    code = main(["validate", str(_many(tmp_path, 50))])
    assert code == 2 and "more than 10 model variables" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["wmr", "wmr3"])
def test_the_count_is_fmpys_for_fmi_2_and_3(name):
    from fmpy import read_model_description
    from wmr_cosim.hosting.fmi.builtins import builtin_fmu

    path = builtin_fmu(name)
    assert count_variables(path, 10**6) == len(read_model_description(str(path)).modelVariables)
