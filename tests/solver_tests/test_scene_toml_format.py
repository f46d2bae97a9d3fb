"""solver.scene.toml_format: the TOML writer of scene data reads back, through tomllib, to
exactly what it wrote (floats bit for bit, strings character for character)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from solver.scene import load_scene, scene_from_toml
from solver.scene.toml_format import dump_toml, toml_value, tomllib


def _read(text: str):
    return tomllib.loads(f"v = {text}")["v"]


FLOATS = [0.0, -0.0, 0.02, 0.1 + 0.2, 1e-05, 1e20, -9.81, 1 / 3, 5e-324, sys.float_info.max,
          2.0**-1074 * 3, 123456789.125]


@pytest.mark.parametrize("value", FLOATS)
def test_floats_round_trip_bit_for_bit(value):
    back = _read(toml_value(value))
    assert type(back) is float
    assert back.hex() == value.hex()  # the sign of -0.0 too
    assert toml_value(np.float32(0.1)) == repr(float(np.float32(0.1)))


def test_special_floats_bools_and_integers():
    assert [toml_value(v) for v in (math.inf, -math.inf, math.nan)] == ["inf", "-inf", "nan"]
    assert math.isnan(_read("nan")) and _read(toml_value(-math.inf)) == -math.inf
    # bool before int: True is an int in Python, but "true" in TOML.
    assert (toml_value(True), toml_value(False)) == ("true", "false")
    assert toml_value(np.int64(2**62)) == str(2**62) and _read(toml_value(-7)) == -7
    assert type(_read(toml_value(3))) is int and type(_read(toml_value(3.0))) is float


STRINGS = ["", "plain", 'quote " backslash \\', "newline \n tab \t cr \r", "unicode é ✓ 𝄞",
           "control \x01 \x1f del \x7f", "# not a comment", "'single'", "[not, a, list]"]


@pytest.mark.parametrize("text", STRINGS)
def test_strings_round_trip_exactly(text):
    assert _read(toml_value(text)) == text


def test_lists_and_inline_tables():
    value = [1, 2.5, "x", [True, False], {"a b": 1, "c": [0.1]}]
    assert toml_value(value) == '[1, 2.5, "x", [true, false], { "a b" = 1, c = [0.1] }]'
    assert _read(toml_value(value)) == value
    assert toml_value((0.0, -9.81)) == "[0.0, -9.81]" and toml_value({}) == "{}"


@pytest.mark.parametrize("value", [None, object(), b"bytes", 1j])
def test_what_toml_cannot_hold_is_a_type_error(value):
    with pytest.raises(TypeError, match="cannot write .* as TOML"):
        toml_value(value)


def test_dump_toml_writes_scalars_then_tables_then_arrays_and_reads_back():
    data = {"fluid": {"c_s": 10.0, "inner": {"deep": 1}}, "spacing": 0.02,
            "block": [{"lower": [0.0, 0.0]}, {"upper": [1.0, 1.0]}], "name.with dot": "x",
            "flags": [], "mixed": [1, {"a": 1}]}
    text = dump_toml(data)
    assert text == (
        'spacing = 0.02\n"name.with dot" = "x"\nflags = []\nmixed = [1, { a = 1 }]\n'
        "\n[fluid]\nc_s = 10.0\n\n[fluid.inner]\ndeep = 1\n"
        "\n[[block]]\nlower = [0.0, 0.0]\n\n[[block]]\nupper = [1.0, 1.0]\n")
    assert tomllib.loads(text) == data
    assert dump_toml({}) == "\n"


def test_override_text_round_trips_odd_strings():
    desc = 'quote " backslash \\ newline \n tab \t unicode é'
    scene = load_scene("still_water_2d", description=desc)
    assert scene.description == desc
    assert scene_from_toml(scene.toml_text).description == desc
