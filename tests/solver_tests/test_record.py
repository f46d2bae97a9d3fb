"""solver.scene.record: a scene as data again, every key with its value."""

import dataclasses

import pytest

from solver.scene import keys, list_scenes, load_scene, scene_from_toml
from solver.scene.record import full_toml, scene_data, value_of
from solver.scene.toml_format import tomllib


def test_value_of_a_top_level_a_table_and_an_unwrapped_key():
    scene = load_scene("dam_break_2d")
    assert value_of(scene, "spacing") == scene.spacing
    assert value_of(scene, "fluid.c_s") == scene.fluid.c_s
    assert value_of(scene, "numerics.scheme") == "paper"
    assert value_of(scene, "gravity.g") == scene.gravity
    assert value_of(scene, "inlet.speed") is None  # no [inlet]
    assert value_of(scene, "numerics.dt") is None  # unset


@pytest.mark.parametrize("dotted", ["block.lower", "nosuch", "fluid.nosuch", "wall.layers"])
def test_value_of_refuses_what_is_not_one_value(dotted):
    with pytest.raises(ValueError, match=dotted):
        value_of(load_scene("dam_break_2d"), dotted)


@pytest.mark.parametrize("name", [name for name, _ in list_scenes()])
def test_the_full_toml_reads_back_to_the_same_scene(name):
    scene = load_scene(name)
    back = scene_from_toml(full_toml(scene), name=scene.name)
    for f in dataclasses.fields(scene):
        if f.name not in ("source", "toml_text"):
            assert getattr(back, f.name) == getattr(scene, f.name), (name, f.name)


def test_every_key_with_a_value_is_in_the_data_defaults_included():
    data = scene_data(load_scene("dam_break_2d"))
    assert set(data) <= set(keys.top_level_names())
    assert list(data["numerics"]) == [k for k in keys.TABLES["numerics"].keys if k not in
                                      ("dt", "max_steps")]  # unset: left out
    assert data["numerics"]["scheme"] == "paper" and data["output"]["layout"] == "compact"
    assert isinstance(data["block"], list) and set(data["block"][0]) == set(
        keys.ARRAYS["block"].keys)
    assert "inlet" not in data and tomllib.loads(full_toml(load_scene("dam_break_2d")))
