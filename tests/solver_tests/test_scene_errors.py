"""solver.scene.errors: the messages name the file, the dotted key, the override that set
it, the value as TOML and what was expected; a misspelled key gets a suggestion."""

from __future__ import annotations

from solver.scene import SceneError
from solver.scene.errors import Context, show, suggest


def test_invalid_names_the_file_the_key_the_value_and_the_expectation():
    err = Context("tank.toml").invalid("fluid.c_s", "fast", "a number > 0")
    assert isinstance(err, SceneError)
    assert str(err) == "tank.toml: invalid value \"fast\" for 'fluid.c_s': expected a number > 0"


def test_the_override_that_set_a_key_is_named():
    ctx = Context("tank.toml", {"fluid.c_s": "fluid.c_s=0", "block.0": "block.0={ }",
                                "wall.1.lower": "wall.1.lower=[0, 0]"})
    assert str(ctx.invalid("fluid.c_s", 0, "x")).endswith(
        "for 'fluid.c_s' (set by override 'fluid.c_s=0'): expected x")
    # An override of a whole array item covers its keys ...
    assert "(set by override 'block.0={ }')" in str(ctx.problem("block.0.upper", "m"))
    # ... and a check of the item as a whole concerns an override of one of its keys.
    assert str(ctx.problem("wall.1", "too thin")) == \
        "tank.toml: 'wall.1' (set by override 'wall.1.lower=[0, 0]'): too thin"
    assert str(ctx.problem("fluid.rho0", "m")) == "tank.toml: 'fluid.rho0': m"  # not overridden
    assert "override" not in str(ctx.problem("wall.10", "m"))  # 'wall.1' is no prefix of it


def test_missing_and_unknown():
    ctx = Context("tank.toml", {"fluid.c_s": "fluid.c_s=0"})
    assert str(ctx.missing("fluid.c_s", "a number > 0")) == \
        "tank.toml: missing required key 'fluid.c_s': expected a number > 0"
    assert str(ctx.unknown("fluid.cs", ["rho0", "c_s"], "fluid.")) == \
        "unknown key 'fluid.cs' in tank.toml; did you mean 'fluid.c_s'?"
    assert str(ctx.unknown("fluid.cs", ["rho0", "c_s"], "fluid.", override="fluid.cs=1")) == \
        "unknown key 'fluid.cs' in override 'fluid.cs=1' for tank.toml; did you mean 'fluid.c_s'?"


def test_suggest_looks_in_the_table_then_everywhere_then_lists():
    assert suggest("numerics.alfa", ["alpha", "beta"], "numerics.") == \
        "did you mean 'numerics.alpha'?"
    # The right name in the wrong table.
    assert suggest("c_s", ["spacing", "dimension"], "") == "did you mean 'fluid.c_s'?"
    assert suggest("block.0.zzz", ["lower", "upper"], "block.0.") == \
        "valid keys here: 'block.0.lower', 'block.0.upper'"


def test_show_writes_toml_and_falls_back_to_repr():
    assert show(0.1) == "0.1" and show(True) == "true" and show("a\"b") == '"a\\"b"'
    assert show([1, 2.5]) == "[1, 2.5]" and show({"a": 1}) == "{ a = 1 }"
    assert show(None) == "None" and show(b"x") == "b'x'"
