"""solver.scene.build: parsed TOML -> a validated Scene (every key as the key table reads
it, the dimension first, the defaults left to the dataclasses, then the checks)."""

from __future__ import annotations

import pytest

from _scene_texts import MINIMAL, without
from solver.core.kernels import DEFAULT_NEIGHBOURS
from solver.scene import Numerics, Output, Scene, SceneError, load_scene
from solver.scene.build import build_scene
from solver.scene.errors import Context
from solver.scene.toml_format import tomllib

BAD_FILES = [
    # (edit of MINIMAL, expected substrings)
    (lambda t: without(t, "spacing = 0.1"), ["missing required key 'spacing'"]),
    (lambda t: without(t, "end_time = 1.0"), ["missing required key 'end_time'"]),
    (lambda t: without(t, "output_interval = 0.1"), ["'output_interval'"]),
    (lambda t: without(t, "dimension = 2"), ["missing required key 'dimension'"]),
    (lambda t: without(t, "c_s = 10.0"), ["missing required key 'fluid.c_s'"]),
    (lambda t: without(t, "lower = [-1.0, -1.0]"), ["missing required key 'domain.lower'"]),
    (lambda t: without(t, "upper = [2.0, 2.0]"), ["missing required key 'domain.upper'"]),
    (lambda t: t.replace("c_s = 10.0", "cs = 10.0"), ["'fluid.cs'", "did you mean 'fluid.c_s'"]),
    (lambda t: t.replace("[[block]]", "[block]"), ["'block'", "[[block]]"]),
    (lambda t: t.split("[[block]]")[0], ["missing required key 'block'"]),
    (lambda t: t.replace("upper = [1.0, 0.5]", "uper = [1.0, 0.5]"), ["'block.0.upper'"]),
    (lambda t: t.replace("[gravity]\ng = [0.0, -9.81]\n", ""), ["'block.0.pressure'"]),
    (lambda t: t.replace("[gravity]\ng", "[gravity]\ngx"), ["'gravity.gx'", "'gravity.g'"]),
    (lambda t: t.replace("spacing = 0.1", "spacing = '0.1'"), ["'spacing'", "a number"]),
    (lambda t: t.replace("spacing = 0.1", "spacing = 0.1 m"), ["not valid TOML"]),
    (lambda t: t.replace("[fluid]", "fluid = 3\n[fluids]"), ["'fluid'"]),
    # Added with this file.
    (lambda t: t.split("[fluid]")[0] + "[domain]" + t.split("[domain]")[1],
     ["missing required key 'fluid.c_s'"]),  # a missing table: its first required key
    (lambda t: t.replace("[0.0, -9.81]", "[0.0, -9.81, 0.0]"), ["'gravity.g'", "2 values"]),
]


@pytest.mark.parametrize("edit, expected", BAD_FILES)
def test_bad_files_are_refused(tmp_path, edit, expected):
    path = tmp_path / "bad.toml"
    path.write_text(edit(MINIMAL))
    with pytest.raises(SceneError) as err:
        load_scene(path)
    message = str(err.value)
    assert str(path) in message
    for part in expected:
        assert part in message, message


def _build(data):
    return build_scene(data, name="n", source="s", toml_text="t", ctx=Context("w"))


def test_build_scene_fills_the_scene_and_leaves_defaults_to_the_dataclasses():
    scene = _build(tomllib.loads(MINIMAL))
    assert isinstance(scene, Scene)
    assert (scene.name, scene.source, scene.toml_text) == ("n", "s", "t")
    assert scene.gravity == (0.0, -9.81)  # [gravity] stores its g itself
    assert scene.numerics == Numerics() and scene.output == Output()
    assert scene.inlet is None and scene.tracers is None
    assert len(scene.blocks) == 1 and len(scene.walls) == 1
    assert scene.blocks[0].pressure == "hydrostatic"
    assert scene.walls[0].faces == ("-x", "+x", "-y")


@pytest.mark.parametrize("dimension", [2, 3])
def test_neighbours_default_by_dimension(dimension):
    data = tomllib.loads(MINIMAL)
    if dimension == 3:
        data.update(dimension=3, gravity={"g": [0.0, 0.0, -9.81]},
                    domain={"lower": [-1.0] * 3, "upper": [2.0] * 3},
                    block=[{"lower": [0.0] * 3, "upper": [1.0, 1.0, 0.5],
                            "pressure": "hydrostatic"}],
                    wall=[{"lower": [0.0] * 3, "upper": [1.0] * 3}])
    scene = _build(data)
    assert scene.neighbours == float(DEFAULT_NEIGHBOURS[dimension])
    assert isinstance(scene.neighbours, float)
    if dimension == 3:  # a wall without faces: every face of its box
        assert scene.walls[0].faces == ("-x", "+x", "-y", "+y", "-z", "+z")


def test_the_dimension_is_read_first():
    data = tomllib.loads(MINIMAL)
    data["dimension"] = "two"
    with pytest.raises(SceneError, match="^w: invalid value \"two\" for 'dimension'"):
        _build(data)
    data["dimension"] = 3  # every 2-vector is now refused, the first one read named
    with pytest.raises(SceneError, match=r"'gravity.g'.*3 values for dimension 3"):
        _build(data)
