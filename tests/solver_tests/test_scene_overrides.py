"""solver.scene.overrides: ``KEY=VALUE`` parsed as TOML, dotted keys applied to the parsed
file, unknown keys refused with a message naming the key and the override."""

from __future__ import annotations

import numpy as np
import pytest

from solver.scene import SceneError, load_scene, parse_override
from solver.scene.errors import Context
from solver.scene.overrides import apply_overrides, flatten


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("gravity.g=[0, -9.81]", "gravity.g", [0, -9.81]),
        ("numerics.dt=1e-3", "numerics.dt", 1e-3),
        ("fluid.clamp_negative_pressure=true", "fluid.clamp_negative_pressure", True),
        ("block.0.pressure=hydrostatic", "block.0.pressure", "hydrostatic"),
        ('kernel="cubic_spline"', "kernel", "cubic_spline"),
        ("neighbours = 80", "neighbours", 80),
        ("description=a b = c", "description", "a b = c"),
    ],
)
def test_parse_override_types(text, key, value):
    assert parse_override(text) == (key, value)
    assert type(parse_override(text)[1]) is type(value)


@pytest.mark.parametrize("text", ["spacing", "=0.1", ""])
def test_parse_override_needs_key_and_value(text):
    with pytest.raises(SceneError, match="KEY=VALUE"):
        parse_override(text)


def test_parse_override_refuses_a_value_nested_too_deeply():
    with pytest.raises(SceneError, match="'x=...': value nested too deeply"):
        parse_override("x=" + "[" * 20000 + "]" * 20000)


def test_overrides_dotted_kw_and_nested():
    base = load_scene("dam_break_2d")
    scene = load_scene(
        "dam_break_2d",
        {"fluid.c_s": 20, "numerics.alpha": 0.2, "block[0].upper": (0.5, 1.0)},
        spacing=0.05,
        numerics__dt=1e-4,
        gravity__g=np.array([0.0, -1.0]),
    )
    assert scene.spacing == 0.05 and scene.fluid.c_s == 20.0
    assert isinstance(scene.fluid.c_s, float)
    assert scene.numerics.alpha == 0.2 and scene.numerics.dt == 1e-4
    assert scene.gravity == (0.0, -1.0) and scene.blocks[0].upper == (0.5, 1.0)
    assert scene.fluid.gamma == base.fluid.gamma  # untouched keys stay
    assert scene.toml_text.startswith("# bundled:dam_break_2d with overrides:")
    nested = load_scene("dam_break_2d", {"fluid": {"c_s": 20}})
    assert nested.fluid.c_s == 20.0


def test_override_adds_a_table():
    scene = load_scene("taylor_green_2d", {"gravity.g": [0.0, -1.0]})
    assert scene.gravity == (0.0, -1.0)
    assert load_scene("taylor_green_2d").gravity is None


def test_flatten_dots_nested_tables_and_bracket_indices():
    assert flatten({"fluid": {"c_s": 20, "rho0": 1}, "block[1].upper": [1, 2], "spacing": 0.1,
                    "wall": {"lower": [0, 0]}}) == [
        ("fluid.c_s", 20), ("fluid.rho0", 1), ("block.1.upper", [1, 2]), ("spacing", 0.1),
        ("wall", {"lower": [0, 0]})]  # an array is not a table: kept whole


def test_apply_overrides_edits_the_data_and_records_each_text():
    data = {"spacing": 0.1, "fluid": {"c_s": 10.0}, "block": [{"lower": [0, 0]}, {}]}
    origins = apply_overrides(data, [
        ("spacing", np.float64(0.05)), ("fluid.gamma", 7), ("numerics.alpha", 0.1),
        ("block.1", {"upper": (1, 2)}), ("block.0.upper", np.array([3, 4]))], Context("f.toml"))
    assert data == {"spacing": 0.05, "fluid": {"c_s": 10.0, "gamma": 7},
                    "numerics": {"alpha": 0.1},  # a table the file lacks is created
                    "block": [{"lower": [0, 0], "upper": [3, 4]}, {"upper": [1, 2]}]}
    assert type(data["spacing"]) is float and type(data["block"][0]["upper"][0]) is int
    assert origins == {"spacing": "spacing=0.05", "fluid.gamma": "fluid.gamma=7",
                       "numerics.alpha": "numerics.alpha=0.1",
                       "block.1": "block.1={ upper = [1, 2] }",
                       "block.0.upper": "block.0.upper=[3, 4]"}
    whole = {"block": [{}]}
    apply_overrides(whole, [("block", [{"lower": [1, 1]}])], Context("f.toml"))
    assert whole == {"block": [{"lower": [1, 1]}]}


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ({"fluid.cs": 20}, "unknown key 'fluid.cs' in override 'fluid.cs=20'"),
        ({"fluid.cs": 20}, "did you mean 'fluid.c_s'?"),
        ({"numerics.alfa": 0.1}, "did you mean 'numerics.alpha'?"),
        ({"spaceing": 0.1}, "did you mean 'spacing'?"),
        ({"c_s": 20}, "did you mean 'fluid.c_s'?"),
        ({"block.0.uper": [1, 1]}, "did you mean 'block.0.upper'?"),
        ({"block.upper": [1, 1]}, "e.g. 'block.0.upper'"),
        ({"block.3.upper": [1, 1]}, "has index 3, but the scene has 1 [[block]]"),
        ({"fluid": 3}, "'fluid' is a table"),
        ({"gravity": [0, -9.81]}, "'gravity.g'"),
        ({"spacing.x": 1}, "unknown key 'spacing.x' in override 'spacing.x=1'"),
        ({"fluid.c_s.x": 1}, "is a table; set one of its keys, e.g. 'fluid."),
        ({"zzzz": 1}, "unknown key 'zzzz' in override 'zzzz=1' for "),
    ],
)
def test_bad_override_keys(overrides, expected):
    with pytest.raises(SceneError) as err:
        load_scene("dam_break_2d", overrides)
    assert expected in str(err.value)
    assert "dam_break_2d.toml" in str(err.value)


def test_an_override_into_a_value_that_is_not_a_table():
    data = {"fluid": 3}
    with pytest.raises(SceneError, match=r"^override 'fluid.c_s=1' for f.toml: 'fluid.c_s' "
                                         r"cannot be set: 'fluid' is not a table in the file"):
        apply_overrides(data, [("fluid.c_s", 1)], Context("f.toml"))


def test_kw_override_unknown_key():
    with pytest.raises(SceneError, match="did you mean 'numerics.alpha'"):
        load_scene("dam_break_2d", numerics__alfa=0.1)
