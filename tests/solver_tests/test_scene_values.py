"""solver.scene.values: each key's type and range, as the key table states it; unknown keys
and mistyped tables refused before any value is read."""

from __future__ import annotations

import math

import pytest

from solver.scene import Numerics, SceneError, load_scene
from solver.scene.errors import Context
from solver.scene.keys import ARRAYS, TABLES, TOP
from solver.scene.values import check_keys, convert, read_table

CTX = Context("f.toml")

# Refusals of one key's type or range (values.convert); those across keys: test_scene_checks.
BAD_VALUES = [
    # (scene, overrides, substrings the message must contain)
    ("dam_break_2d", {"spacing": 0}, ["'spacing'", "0", "> 0"]),
    ("dam_break_2d", {"spacing": -0.1}, ["'spacing'", "-0.1"]),
    ("dam_break_2d", {"spacing": "fine"}, ["'spacing'", '"fine"', "a number"]),
    ("dam_break_2d", {"spacing": True}, ["'spacing'"]),
    ("dam_break_2d", {"spacing": float("nan")}, ["'spacing'"]),
    ("dam_break_2d", {"dimension": 4}, ["'dimension'", "2 or 3"]),
    ("dam_break_2d", {"end_time": 0}, ["'end_time'"]),
    ("dam_break_2d", {"output_interval": -1}, ["'output_interval'"]),
    ("dam_break_2d", {"neighbours": 3}, ["'neighbours'", "[4, 1000]"]),
    ("dam_break_2d", {"neighbours": 5000}, ["'neighbours'"]),
    ("dam_break_2d", {"kernel": "gaussian"}, ["'kernel'", "'wendland_c2'"]),
    ("dam_break_2d", {"kernel": "wendland"}, ["did you mean 'wendland_c2'"]),
    ("dam_break_2d", {"description": 3}, ["'description'"]),
    ("dam_break_2d", {"fluid.c_s": 0}, ["'fluid.c_s'", "set by override 'fluid.c_s=0'"]),
    ("dam_break_2d", {"fluid.c_s": "fast"}, ["'fluid.c_s'", "a number"]),
    ("dam_break_2d", {"fluid.rho0": -1000}, ["'fluid.rho0'"]),
    ("dam_break_2d", {"fluid.gamma": 0}, ["'fluid.gamma'"]),
    ("dam_break_2d", {"fluid.viscosity": -1e-3}, ["'fluid.viscosity'", ">= 0"]),
    ("dam_break_2d", {"fluid.clamp_negative_pressure": "yes"}, ["'fluid.clamp_negative"]),
    ("dam_break_2d", {"numerics.alpha": -0.1}, ["'numerics.alpha'"]),
    ("dam_break_2d", {"numerics.beta": -1}, ["'numerics.beta'"]),
    ("dam_break_2d", {"numerics.xsph_eps": -0.5}, ["'numerics.xsph_eps'"]),
    ("dam_break_2d", {"numerics.cfl": 0}, ["'numerics.cfl'", "(0, 1]"]),
    ("dam_break_2d", {"numerics.cfl": 1.5}, ["'numerics.cfl'"]),
    ("dam_break_2d", {"numerics.dt": 0}, ["'numerics.dt'"]),
    ("dam_break_2d", {"numerics.precision": "float16"}, ["'numerics.precision'", "'float32'"]),
    ("dam_break_2d", {"numerics.max_steps": 1.5}, ["'numerics.max_steps'", "integer"]),
    ("dam_break_2d", {"gravity.g": [0, 0, -9.81]}, ["'gravity.g'", "2 values"]),
    ("dam_break_2d", {"domain.lower": [0, 0, 0]}, ["'domain.lower'", "2 values"]),
    ("dam_break_2d", {"domain.periodic": [1, 0]}, ["'domain.periodic'"]),
    ("dam_break_2d", {"block.0.velocity": [1.0]}, ["'block.0.velocity'"]),
    ("dam_break_2d", {"block.0.velocity_field": "vortex"}, ["'block.0.velocity_field'"]),
    ("dam_break_2d", {"block.0.pressure": "hot"}, ["'block.0.pressure'", "'hydrostatic'"]),
    ("dam_break_2d", {"wall.0.layers": 0}, ["'wall.0.layers'"]),
    ("dam_break_2d", {"wall.0.faces": ["-x", "+q"]}, ["'wall.0.faces'", "'+y'"]),
    ("dam_break_2d", {"wall.0.faces": ["-x", "-x"]}, ["'wall.0.faces'", "distinct"]),
    ("dam_break_2d", {"wall.0.faces": ["-z"]}, ["'wall.0.faces'"]),
    ("dam_break_2d", {"block": {"lower": [0, 0]}}, ["'block'", "[[block]]"]),
]


@pytest.mark.parametrize(
    "name, overrides, expected", BAD_VALUES, ids=[str(o) for _, o, _ in BAD_VALUES]
)
def test_impossible_values_are_refused(name, overrides, expected):
    with pytest.raises(SceneError) as err:
        load_scene(name, overrides)
    message = str(err.value)
    assert f"{name}.toml" in message
    for part in expected:
        assert part in message, message


def test_max_density_deviation_defaults_to_the_model_and_accepts_inf():
    # The default is the dataclass's (a quarter when this was written: docs of Numerics).
    assert load_scene("dam_break_2d").numerics.max_density_deviation == \
        Numerics().max_density_deviation
    scene = load_scene("dam_break_2d", overrides={"numerics.max_density_deviation":
                                                         float("inf")})
    assert scene.numerics.max_density_deviation == float("inf")
    with pytest.raises(SceneError, match="max_density_deviation"):
        load_scene("dam_break_2d", overrides={"numerics.max_density_deviation": -1.0})
    with pytest.raises(SceneError, match="'spacing'"):  # inf stays refused elsewhere
        load_scene("dam_break_2d", spacing=float("inf"))


def test_convert_returns_what_the_scene_stores():
    assert convert("spacing", 1, TOP["spacing"], 2, CTX) == 1.0
    assert type(convert("spacing", 1, TOP["spacing"], 2, CTX)) is float
    assert convert("dimension", 3, TOP["dimension"], 0, CTX) == 3
    assert convert("domain.lower", [0, 1], TABLES["domain"].keys["lower"], 2, CTX) == (0.0, 1.0)
    assert convert("domain.periodic", [True, False, True], TABLES["domain"].keys["periodic"], 3,
                   CTX) == (True, False, True)
    faces = ARRAYS["wall"].keys["faces"]
    assert convert("wall.0.faces", ["+z", "-x"], faces, 3, CTX) == ("+z", "-x")
    with pytest.raises(SceneError, match=r"'wall.0.faces'.*out of '-x', '\+x', '-y', '\+y'$"):
        convert("wall.0.faces", ["+z"], faces, 2, CTX)  # no z faces in 2D
    with pytest.raises(SceneError, match=r"invalid value \[\] for 'wall.0.faces'"):
        convert("wall.0.faces", [], faces, 2, CTX)


@pytest.mark.parametrize("key, table, value", [
    ("wall.0.layers", ARRAYS["wall"].keys["layers"], True),  # a bool is not an integer
    ("wall.0.layers", ARRAYS["wall"].keys["layers"], 2.0),
    ("gravity.g", TABLES["gravity"].keys["g"], [0.0, math.inf]),  # vectors are finite
    ("gravity.g", TABLES["gravity"].keys["g"], [0.0, True]),
    ("gravity.g", TABLES["gravity"].keys["g"], "0, -9.81"),
    ("domain.periodic", TABLES["domain"].keys["periodic"], [0, 1]),
    ("description", TOP["description"], None),
])
def test_convert_refuses_the_wrong_type(key, table, value):
    with pytest.raises(SceneError, match=rf"^f.toml: invalid value .* for '{key}'"):
        convert(key, value, table, 2, CTX)


def test_read_table_leaves_defaults_to_the_dataclass():
    keys = TABLES["fluid"].keys
    assert read_table({"c_s": 20}, keys, "fluid.", 2, CTX) == {"c_s": 20.0}
    with pytest.raises(SceneError, match="f.toml: missing required key 'fluid.c_s': expected a "
                                         "number > 0"):
        read_table({"rho0": 1000.0}, keys, "fluid.", 2, CTX)


def test_check_keys_refuses_unknown_keys_before_reading_values():
    check_keys({"spacing": "not even a number", "fluid": {"c_s": 1}}, CTX)  # types: later
    with pytest.raises(SceneError, match=r"unknown key 'block.1.lowr' in f.toml; did you mean "
                                         r"'block.1.lower'\?"):
        check_keys({"block": [{"lower": 0}, {"lowr": 0}]}, CTX)
    with pytest.raises(SceneError, match=r"invalid value 3 for 'fluid': expected a table "
                                         r"\[fluid\]"):
        check_keys({"fluid": 3}, CTX)
    with pytest.raises(SceneError, match=r"expected a table \[gravity\] with key g"):
        check_keys({"gravity": [0, -9.81]}, CTX)
