"""The value checks shared by the readers of scenarios, studies and SSPs
(wmr_cosim.scenario.checks): what each accepts, and that a refusal names file and key."""

from __future__ import annotations

import math

import pytest
from wmr_cosim.errors import ScenarioError
from wmr_cosim.scenario import checks


def refusal(call, *args, **kwargs) -> str:
    with pytest.raises(ScenarioError) as info:
        call("f.toml", "a.b", *args, **kwargs)
    assert info.value.source == "f.toml"
    return str(info.value)


@pytest.mark.parametrize("value, words", [
    (True, "expected a number, got True"), ("1", "expected a number, got '1'"),
    (math.nan, "expected a finite number"), (10**400, "an integer of 401 digits"),
    ("x" * 500, "..."),
])
def test_number_refuses_what_is_no_finite_number(value, words):
    err = refusal(checks.number, value)
    assert err.startswith("f.toml: a.b: ") and words in err and len(err) < 120, err


def test_number_bounds_and_whole_numbers():
    assert checks.number("f", "k", 3) == 3.0 and isinstance(checks.number("f", "k", 3), float)
    assert "expected a number > 0, got 0.0" in refusal(checks.number, 0, positive=True)
    assert "expected a number >= 0" in refusal(checks.number, -1.0, nonnegative=True)
    assert checks.whole("f", "k", 5, 1, 10) == 5
    assert "expected a whole number from 1 to 10, got 5.0" in refusal(checks.whole, 5.0, 1, 10)
    assert "expected a whole number >= 1, got True" in refusal(checks.whole, True, 1)


def test_number_text_reads_an_attribute():
    assert checks.number_text("f", "k", "2.5e-3", "factor") == 2.5e-3
    assert "factor = 'x' is not a number" in refusal(checks.number_text, "x", "factor")
    assert "factor = 'INF' is not finite" in refusal(checks.number_text, "INF", "factor")
    assert "factor = None is not a number" in refusal(checks.number_text, None, "factor")


def test_integers_beyond_64_bits_are_named_by_their_own_key():
    checks.fits_64_bits("f", "p", {"a": [2**63 - 1, -2**63, {"b": 2**64 - 1}], "c": 1.5e300})
    err = refusal(checks.fits_64_bits, {"a": [1, {"b c": 2**64}]})
    assert 'a.b.a[1]."b c": expected a number that fits in 64 bits' in err, err


def test_keys_and_names():
    assert checks.dotted("x", "a-b_1") == "x.a-b_1" and checks.dotted("x", "a.b") == 'x."a.b"'
    assert checks.dotted("", "line\nbreak") == '"line\\nbreak"'
    err = refusal(checks.unknown_keys, {"good": 1, "bad": 2}, {"good"},
                  lambda k: " (a hint)")
    assert "f.toml: a.b.bad: unknown key; expected one of ['good'] (a hint)" == err
    assert checks.bare_name("f", "k", "on-set_1", "a window name", "a suffix") == "on-set_1"
    assert "a window name is a bare key" in refusal(checks.bare_name, "on set", "a window name",
                                                    "a suffix")
    assert checks.one_of("f", "k", "jacobi", ("jacobi",)) == "jacobi"
    assert "expected one of [1, 'jacobi'], got True" in refusal(checks.one_of, True, (1, "jacobi"))
