"""solver.scene.checks: the checks across keys (boxes, blocks against the domain and the walls,
periodicity, fields that need gravity or a large enough c_s, the inlet and the tracers), each
refusal naming the key to change."""

from __future__ import annotations

import pytest

from _scene_texts import MINIMAL
from solver.scene import SceneError, load_scene, scene_from_toml

# Each key was valid alone (test_scene_values); together they describe no simulation.
BAD_VALUES = [
    # (scene, overrides, substrings the message must contain)
    ("dam_break_2d", {"gravity.g": [0, 0]}, ["'block.0.pressure'", "gravity"]),
    ("dam_break_2d", {"domain.upper": [-1, 6]}, ["'domain.upper'", "lower < upper"]),
    (
        "dam_break_2d",
        {"block.0.upper": [6.0, 2.0]},
        ["'block.0.upper'", "6.0", "outside the domain"],
    ),
    ("dam_break_2d", {"block.0.upper": [1.0, 0.01]}, ["'block.0'", "no particle"]),
    ("dam_break_2d", {"block.0.upper": [-0.2, 2.0]}, ["'block.0.upper'", "lower < upper"]),
    ("dam_break_2d", {"block.0.lower": [-0.04, 0.0]}, ["'block.0'", "wall.0", "'-x'"]),
    ("dam_break_2d", {"block.0.pressure": "taylor_green"}, ["'block.0.pressure'"]),
    ("taylor_green_3d", {"fluid.c_s": 1.5}, ["'fluid.c_s'", "Taylor-Green", "1.62"]),
    ("dam_break_2d", {"wall.0.layers": 30}, ["'wall.0'", "outside the domain"]),
    ("dam_break_2d", {"spacing": 0.2}, ["'wall.0'", "'-x'", "outside the domain"]),
    ("dam_break_2d", {"wall.0.upper": [5.0, -1.0]}, ["'wall.0.upper'"]),
    ("taylor_green_2d", {"spacing": 0.3}, ["'domain.periodic'", "3 x (kernel support 2h + skin"]),
    ("taylor_green_2d", {"spacing": 0.03}, ["'spacing'", "periodic"]),
    ("taylor_green_2d", {"fluid.c_s": 1.0}, ["'fluid.c_s'", "Taylor-Green"]),
    ("taylor_green_2d", {"block.0.velocity_field": "uniform"}, ["'block.0.pressure'"]),
    (
        "taylor_green_2d",
        {"wall": [{"lower": [0.2, 0.2], "upper": [0.8, 0.8], "faces": ["-x"]}]},
        ["'wall.0.faces'", "periodic"],
    ),
    # Added with this file: the remaining checks.
    ("dam_break_2d", {"numerics.gravity_ramp_time": 0.5},
     ["'block.0.pressure'", "'hydrostatic' is the pressure under full gravity"]),
    ("taylor_green_2d", {"numerics.gravity_ramp_time": 0.5},
     ["'numerics.gravity_ramp_time'", "0.5 ramps gravity, but the scene has none"]),
    ("dam_break_2d", {"block": [{"lower": [0.0, 0.0], "upper": [1.0, 2.0]},
                                {"lower": [0.5, 0.5], "upper": [1.5, 1.0]}]},
     ["'block.1'", "overlaps block.0"]),
    ("dam_break_2d", {"wall.0.upper": [5.0, 0.01]}, ["'wall.0'", "narrower than the spacing"]),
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


INLET = """
[inlet]
centre = [0.5, 0.9]
direction = [0.0, -2.0]
diameter = 0.2
speed = 1.0
"""

TRACERS = """
[tracers]
radius = 0.2
core = [0.5, 0.25]
"""


@pytest.mark.parametrize("extra, expected", [
    ("close_level = 0.5\nclose_time = 0.5\n", "'inlet': expected at most one of"),
    ("close_level = 1.5\n", "'inlet.close_level': 1.5 is above the top of the vessel"),
])
def test_inlet_checks(extra, expected):
    with pytest.raises(SceneError, match=expected):
        scene_from_toml(MINIMAL + INLET + extra)


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace("diameter = 0.2", "diameter = 0.05"),
     "'inlet.diameter': 0.05 is narrower than the spacing 0.1"),
    (lambda t: t.replace("centre = [0.5, 0.9]", "centre = [0.5, 2.5]"),
     r"'inlet.centre': \[0.5, 2.5\] lies outside the domain"),
])
def test_inlet_geometry_checks(edit, expected):
    with pytest.raises(SceneError, match=expected):
        scene_from_toml(MINIMAL + edit(INLET))
    # The direction is normalised once the table is read.
    assert scene_from_toml(MINIMAL + INLET).inlet.direction == (0.0, -1.0)


def test_tracer_checks():
    assert scene_from_toml(MINIMAL + TRACERS).tracers.core == (0.5, 0.25)
    with pytest.raises(SceneError, match="'tracers': expected exactly one of tracers.core"):
        scene_from_toml(MINIMAL + TRACERS + "core_particle = 3\n")
    with pytest.raises(SceneError, match="'tracers': expected exactly one"):
        scene_from_toml(MINIMAL + TRACERS.replace("core = [0.5, 0.25]\n", ""))
    with pytest.raises(SceneError, match="'tracers.start': 1.0 is not before end_time 1.0"):
        scene_from_toml(MINIMAL + TRACERS + "start = 1.0\n")
