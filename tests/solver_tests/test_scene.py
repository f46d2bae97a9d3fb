"""Scenes end to end: every bundled scene loads, takes the usual overrides, reads back from
its effective TOML and builds its particles. The modules' own tests are in
test_scene_<module>.py (solver/scene/) and test_geometry.py."""

from __future__ import annotations

import dataclasses

import pytest

from _scene_texts import BUNDLED, COARSE, check_particles
from solver.geometry import build_particles
from solver.scene import Scene, list_scenes, load_scene, parse_override, scene_from_toml

#: Every bundled scene, those added since BUNDLED included (at their own spacing).
ALL = sorted(set(BUNDLED) | {name for name, _ in list_scenes()})


@pytest.mark.parametrize("name", ALL)
def test_bundled_scene_loads_and_builds(name):
    scene = load_scene(name, {"spacing": COARSE[name]} if name in COARSE else {})
    assert isinstance(scene, Scene)
    assert scene.name == name and scene.source == f"bundled:{name}"
    assert scene.description
    assert scene.smoothing_length > scene.spacing
    parts = build_particles(scene)
    check_particles(scene, parts)


@pytest.mark.parametrize("name", ALL)
def test_bundled_scene_accepts_the_usual_overrides(name):
    text = ["spacing=0.1", "end_time=0.1", "output_interval=0.01", "neighbours=30"]
    if name == "taylor_green_2d":
        text[0] = "spacing=0.05"  # must divide the periodic box; 0.1 is too coarse for 3x2h
    if name == "taylor_green_3d":
        text[0] = "spacing=0.7853981633974483"  # 2 pi / 8: must divide the periodic box
    scene = load_scene(name, dict(parse_override(t) for t in text))
    assert scene.end_time == 0.1 and scene.output_interval == 0.01
    assert scene.neighbours == 30.0 and isinstance(scene.neighbours, float)
    # The effective TOML reproduces the scene.
    again = scene_from_toml(scene.toml_text, name=scene.name, source=scene.source)
    assert dataclasses.replace(again, toml_text="") == dataclasses.replace(scene, toml_text="")
