"""Scenes (TOML -> validated objects, overrides) and the particle geometry built from them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from solver.core.kernels import lattice_volume
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID
from solver.geometry import ParticleSet, build_particles, density_from_pressure
from solver.scene import (
    Scene,
    SceneError,
    list_scenes,
    load_scene,
    parse_override,
    scene_from_toml,
)

BUNDLED = ["dam_break_2d", "dam_break_3d", "still_water_2d", "still_water_3d", "taylor_green_2d",
           "test_case_1", "test_case_2_3"]

# Coarse spacings keep the 3D scenes fast; every one of them must accept a spacing override.
COARSE = {
    "dam_break_2d": 0.05,
    "dam_break_3d": 0.1,
    "still_water_2d": 0.05,
    "still_water_3d": 0.05,
    "taylor_green_2d": 0.05,
    "test_case_1": 0.1,
    "test_case_2_3": 0.1,
}

MINIMAL = """\
description = "a minimal test scene"
dimension = 2
spacing = 0.1
end_time = 1.0
output_interval = 0.1

[fluid]
c_s = 10.0

[gravity]
g = [0.0, -9.81]

[domain]
lower = [-1.0, -1.0]
upper = [2.0, 2.0]

[[block]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]
pressure = "hydrostatic"

[[wall]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
faces = ["-x", "+x", "-y"]
"""


def _without(text: str, line: str) -> str:
    assert line in text
    return text.replace(line + "\n", "")


# --------------------------------------------------------------------------- loading


def test_list_scenes_lists_all_bundled_scenes():
    scenes = dict(list_scenes())
    assert sorted(scenes) == BUNDLED
    assert all(desc for desc in scenes.values())


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scene_loads_and_builds(name):
    scene = load_scene(name, spacing=COARSE[name])
    assert isinstance(scene, Scene)
    assert scene.name == name and scene.source == f"bundled:{name}"
    assert scene.description
    assert scene.smoothing_length > scene.spacing
    parts = build_particles(scene)
    _check_particles(scene, parts)


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scene_accepts_the_usual_overrides(name):
    text = ["spacing=0.1", "end_time=0.1", "output_interval=0.01", "neighbours=30"]
    if name == "taylor_green_2d":
        text[0] = "spacing=0.05"  # must divide the periodic box; 0.1 is too coarse for 3x2h
    scene = load_scene(name, dict(parse_override(t) for t in text))
    assert scene.end_time == 0.1 and scene.output_interval == 0.01
    assert scene.neighbours == 30.0 and isinstance(scene.neighbours, float)
    # The effective TOML reproduces the scene.
    again = scene_from_toml(scene.toml_text, name=scene.name, source=scene.source)
    assert dataclasses.replace(again, toml_text="") == dataclasses.replace(scene, toml_text="")


def test_default_scene_keeps_its_file_text():
    scene = load_scene("still_water_2d")
    assert scene.toml_text.startswith("# Still water")
    assert scene.spacing == 0.02 and scene.gravity == (0.0, -9.81)
    assert scene.walls[0].faces == ("-x", "+x", "-y")
    assert scene.domain.periodic == (False, False)
    assert scene.fluid.clamp_negative_pressure is False  # docs/method.md, "no pressure clamp"


def test_load_scene_from_path(tmp_path):
    path = tmp_path / "my_tank.toml"
    path.write_text(MINIMAL)
    scene = load_scene(path)
    assert scene.name == "my_tank" and scene.source == str(path)
    # Defaults from the dataclasses and the dimension.
    assert scene.neighbours == 24.0 and scene.kernel == "wendland_c2"
    assert scene.fluid.rho0 == 1000.0 and scene.numerics.alpha == 0.3
    assert scene.numerics.dt is None and scene.numerics.max_steps is None
    assert scene.blocks[0].velocity == (0.0, 0.0) and scene.walls[0].layers == 3
    assert load_scene(str(path)) == scene


def test_unknown_scene_name_suggests():
    with pytest.raises(SceneError, match="did you mean 'dam_break_2d'"):
        load_scene("dam_brake_2d")


def test_missing_file():
    with pytest.raises(SceneError, match="no_such.toml"):
        load_scene("/nonexistent/no_such.toml")


# --------------------------------------------------------------------------- overrides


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


def test_override_text_round_trips_odd_strings():
    desc = 'quote " backslash \\ newline \n tab \t unicode é'
    scene = load_scene("still_water_2d", description=desc)
    assert scene.description == desc
    assert scene_from_toml(scene.toml_text).description == desc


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
    ],
)
def test_bad_override_keys(overrides, expected):
    with pytest.raises(SceneError) as err:
        load_scene("dam_break_2d", overrides)
    assert expected in str(err.value)
    assert "dam_break_2d.toml" in str(err.value)


def test_kw_override_unknown_key():
    with pytest.raises(SceneError, match="did you mean 'numerics.alpha'"):
        load_scene("dam_break_2d", numerics__alfa=0.1)


# --------------------------------------------------------------------------- refusals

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
    ("dam_break_2d", {"gravity.g": [0, 0]}, ["'block.0.pressure'", "gravity"]),
    ("dam_break_2d", {"domain.lower": [0, 0, 0]}, ["'domain.lower'", "2 values"]),
    ("dam_break_2d", {"domain.upper": [-1, 6]}, ["'domain.upper'", "lower < upper"]),
    ("dam_break_2d", {"domain.periodic": [1, 0]}, ["'domain.periodic'"]),
    (
        "dam_break_2d",
        {"block.0.upper": [6.0, 2.0]},
        ["'block.0.upper'", "6.0", "outside the domain"],
    ),
    ("dam_break_2d", {"block.0.upper": [1.0, 0.01]}, ["'block.0'", "no particle"]),
    ("dam_break_2d", {"block.0.upper": [-0.2, 2.0]}, ["'block.0.upper'", "lower < upper"]),
    ("dam_break_2d", {"block.0.lower": [-0.04, 0.0]}, ["'block.0'", "wall.0", "'-x'"]),
    ("dam_break_2d", {"block.0.velocity": [1.0]}, ["'block.0.velocity'"]),
    ("dam_break_2d", {"block.0.velocity_field": "vortex"}, ["'block.0.velocity_field'"]),
    ("dam_break_2d", {"block.0.pressure": "hot"}, ["'block.0.pressure'", "'hydrostatic'"]),
    ("dam_break_2d", {"block.0.pressure": "taylor_green"}, ["'block.0.pressure'"]),
    ("dam_break_3d", {"block.0.velocity_field": "taylor_green"}, ["dimension 2 only"]),
    ("dam_break_2d", {"wall.0.layers": 0}, ["'wall.0.layers'"]),
    ("dam_break_2d", {"wall.0.layers": 30}, ["'wall.0'", "outside the domain"]),
    ("dam_break_2d", {"spacing": 0.2}, ["'wall.0'", "'-x'", "outside the domain"]),
    ("dam_break_2d", {"wall.0.faces": ["-x", "+q"]}, ["'wall.0.faces'", "'+y'"]),
    ("dam_break_2d", {"wall.0.faces": ["-x", "-x"]}, ["'wall.0.faces'", "distinct"]),
    ("dam_break_2d", {"wall.0.faces": ["-z"]}, ["'wall.0.faces'"]),
    ("dam_break_2d", {"wall.0.upper": [5.0, -1.0]}, ["'wall.0.upper'"]),
    ("dam_break_2d", {"block": {"lower": [0, 0]}}, ["'block'", "[[block]]"]),
    ("taylor_green_2d", {"spacing": 0.3}, ["'domain.periodic'", "3 x (kernel support 2h + skin"]),
    ("taylor_green_2d", {"spacing": 0.03}, ["'spacing'", "periodic"]),
    ("taylor_green_2d", {"fluid.c_s": 1.0}, ["'fluid.c_s'", "Taylor-Green"]),
    ("taylor_green_2d", {"block.0.velocity_field": "uniform"}, ["'block.0.pressure'"]),
    (
        "taylor_green_2d",
        {"wall": [{"lower": [0.2, 0.2], "upper": [0.8, 0.8], "faces": ["-x"]}]},
        ["'wall.0.faces'", "periodic"],
    ),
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


BAD_FILES = [
    # (edit of MINIMAL, expected substrings)
    (lambda t: _without(t, "spacing = 0.1"), ["missing required key 'spacing'"]),
    (lambda t: _without(t, "end_time = 1.0"), ["missing required key 'end_time'"]),
    (lambda t: _without(t, "output_interval = 0.1"), ["'output_interval'"]),
    (lambda t: _without(t, "dimension = 2"), ["missing required key 'dimension'"]),
    (lambda t: _without(t, "c_s = 10.0"), ["missing required key 'fluid.c_s'"]),
    (lambda t: _without(t, "lower = [-1.0, -1.0]"), ["missing required key 'domain.lower'"]),
    (lambda t: _without(t, "upper = [2.0, 2.0]"), ["missing required key 'domain.upper'"]),
    (lambda t: t.replace("c_s = 10.0", "cs = 10.0"), ["'fluid.cs'", "did you mean 'fluid.c_s'"]),
    (lambda t: t.replace("[[block]]", "[block]"), ["'block'", "[[block]]"]),
    (lambda t: t.split("[[block]]")[0], ["missing required key 'block'"]),
    (lambda t: t.replace("upper = [1.0, 0.5]", "uper = [1.0, 0.5]"), ["'block.0.upper'"]),
    (lambda t: t.replace("[gravity]\ng = [0.0, -9.81]\n", ""), ["'block.0.pressure'"]),
    (lambda t: t.replace("[gravity]\ng", "[gravity]\ngx"), ["'gravity.gx'", "'gravity.g'"]),
    (lambda t: t.replace("spacing = 0.1", "spacing = '0.1'"), ["'spacing'", "a number"]),
    (lambda t: t.replace("spacing = 0.1", "spacing = 0.1 m"), ["not valid TOML"]),
    (lambda t: t.replace("[fluid]", "fluid = 3\n[fluids]"), ["'fluid'"]),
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


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


# --------------------------------------------------------------------------- the key table


def test_key_table_is_derived_from_the_dataclasses():
    """Every scene key is stated once, on its dataclass field; the table follows them."""
    from solver.scene import Block, Domain, Fluid, Inlet, Numerics, Output, Tracers, Wall, keys

    def names(cls):
        return [f.name for f in dataclasses.fields(cls)]

    tables = {"fluid": Fluid, "numerics": Numerics, "domain": Domain, "inlet": Inlet,
              "tracers": Tracers, "output": Output}
    for name, cls in tables.items():
        assert list(keys.TABLES[name].keys) == names(cls)
    assert list(keys.TABLES) == ["fluid", "numerics", "gravity", "domain", "inlet", "tracers",
                                 "output"]
    assert list(keys.TABLES["gravity"].keys) == ["g"]
    assert list(keys.ARRAYS) == ["block", "wall"]
    assert list(keys.ARRAYS["block"].keys) == names(Block)
    assert list(keys.ARRAYS["wall"].keys) == names(Wall)
    assert list(keys.TOP) == ["description", "dimension", "spacing", "neighbours", "kernel",
                              "end_time", "output_interval"]
    # Required exactly where the dataclass has no default (neighbours: by the dimension).
    fluid = keys.TABLES["fluid"].keys
    assert fluid["c_s"].required and not fluid["rho0"].required
    assert keys.TOP["spacing"].required and not keys.TOP["neighbours"].required
    assert keys.TABLES["fluid"].required and not keys.TABLES["numerics"].required
    assert keys.ARRAYS["block"].required and not keys.ARRAYS["wall"].required
    # Kinds from the annotations.
    kinds = {k: fld.kind for k, fld in keys.ARRAYS["wall"].keys.items()}
    assert kinds == {"lower": "vector", "upper": "vector", "layers": "int", "faces": "faces"}
    assert keys.TABLES["numerics"].keys["precision"].kind == "choice"
    assert keys.TABLES["numerics"].keys["dt"].kind == "number"
    assert keys.TABLES["domain"].keys["periodic"].kind == "bools"


def test_a_new_dataclass_field_is_a_key():
    from solver.scene import keys, model

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Probe:
        height: float = model.key("a number > 0 (probe height [m])", model.positive)
        every: int | None = model.key("an integer >= 1", lambda v: v >= 1, default=None)
        not_a_key: str = ""

    table = keys.keys_of(Probe)
    assert list(table) == ["height", "every"]
    assert table["height"] == keys.Key("number", "a number > 0 (probe height [m])", True,
                                       model.positive, meaning="probe height")
    assert table["every"].kind == "int" and not table["every"].required
    assert table["every"].meaning == ""  # no parenthesis, no meaning given


def test_a_key_s_unit_and_meaning_come_from_its_phrase_or_its_rule():
    from solver.scene import keys, model

    assert keys.unit_of("a number > 0 (speed of sound [m/s])") == "m/s"
    assert keys.unit_of("a number in [4, 1000] (target neighbour count)") == "-"
    rule = model.KeyRule("a number >= 0 (time of the ramp [s]; 0: none)")
    assert keys.meaning_of(rule) == "time of the ramp; 0: none"
    assert keys.meaning_of(model.KeyRule("true or false", meaning="a flag")) == "a flag"
    assert keys.TABLES["numerics"].keys["scheme"].meaning == "the discretisation (above)"


# --------------------------------------------------------------------------- geometry


def _check_particles(scene: Scene, parts: ParticleSet) -> None:
    dim, dx = scene.dimension, scene.spacing
    n = len(parts)
    assert parts.position.shape == (n, dim) and parts.velocity.shape == (n, dim)
    assert parts.position.dtype == np.float64 and parts.mass.dtype == np.float64
    assert parts.kind.dtype == np.int8 and parts.id.dtype == np.int64
    np.testing.assert_array_equal(parts.id, np.arange(n))
    counts = parts.counts()
    n_fluid = counts["fluid"]
    assert counts["fluid"] + counts["boundary"] == n and counts["tracer"] == 0
    assert np.all(parts.kind[:n_fluid] == KIND_FLUID)
    assert np.all(parts.kind[n_fluid:] == KIND_BOUNDARY)
    assert np.all(parts.mass > 0)
    lower, upper = np.array(scene.domain.lower), np.array(scene.domain.upper)
    assert np.all(parts.position >= lower) and np.all(parts.position <= upper)
    # No two particles closer than a lattice spacing: no fluid inside a wall, no duplicates.
    dist, _ = cKDTree(parts.position).query(parts.position, k=2)
    assert dist[:, 1].min() >= dx * (1 - 1e-9)
    fluid, wall = parts.position[:n_fluid], parts.position[n_fluid:]
    if len(wall):
        dist, _ = cKDTree(wall).query(fluid)
        assert dist.min() >= dx * (1 - 1e-9)
        assert np.all(parts.velocity[n_fluid:] == 0)
        # Wall mass is rho0 V, V the lattice volume (dx^dim / the lattice kernel sum).
        volume = lattice_volume(scene.kernel, scene.smoothing_length, dx, dim)
        np.testing.assert_allclose(parts.mass[n_fluid:], scene.fluid.rho0 * volume)
        assert volume == pytest.approx(dx**dim, rel=0.03)


def test_dam_break_2d_counts_and_layout():
    scene = load_scene("dam_break_2d", spacing=0.05)
    parts = build_particles(scene)
    dx = 0.05
    # 20 x 40 fluid; walls: the extended lattice (3+100+3) x (3+60) minus the inner 100 x 60.
    assert parts.counts() == {"fluid": 800, "boundary": 106 * 63 - 100 * 60, "tracer": 0}
    fluid = parts.position[parts.kind == KIND_FLUID]
    wall = parts.position[parts.kind == KIND_BOUNDARY]
    np.testing.assert_allclose(fluid.min(axis=0), [dx / 2, dx / 2])
    np.testing.assert_allclose(fluid.max(axis=0), [1 - dx / 2, 2 - dx / 2])
    # First wall layer dx/2 outside the face, three layers, corners included.
    left = np.unique(np.round(wall[wall[:, 0] < 0, 0], 9))
    np.testing.assert_allclose(left, [-2.5 * dx, -1.5 * dx, -0.5 * dx])
    np.testing.assert_allclose(wall.min(axis=0), [-2.5 * dx, -2.5 * dx])
    # Open top: the side walls stop at the inner box's top (y = 3), no lid.
    np.testing.assert_allclose(wall[:, 1].max(), 3 - dx / 2)
    np.testing.assert_allclose(wall[:, 0].max(), 5 + 2.5 * dx)


def test_still_water_3d_counts():
    parts = build_particles(load_scene("still_water_3d"))
    # 0.5/0.025 = 20, 0.3/0.025 = 12; walls on five faces, 3 layers, tank 20 x 20 x 20.
    assert parts.counts()["fluid"] == 20 * 20 * 12
    assert parts.counts()["boundary"] == 26 * 26 * 23 - 20 * 20 * 20


def test_hydrostatic_masses():
    scene = load_scene("still_water_2d", spacing=0.05)
    parts = build_particles(scene)
    fluid = parts.kind == KIND_FLUID
    y, m = parts.position[fluid, 1], parts.mass[fluid]
    # Heavier at depth: mass falls monotonically with height.
    rows = np.unique(np.round(y, 9))
    row_mass = np.array([m[np.isclose(y, r)].mean() for r in rows])
    assert np.all(np.diff(row_mass) < 0)
    # Exactly the inverse Tait density of rho0 g (H - y).
    fl = scene.fluid
    rho = fl.rho0 * (1 + fl.gamma * fl.rho0 * 9.81 * (0.5 - y) / (fl.c_s**2 * fl.rho0)) ** (
        1 / fl.gamma
    )
    volume = lattice_volume(scene.kernel, scene.smoothing_length, 0.05, 2)
    np.testing.assert_allclose(m, rho * volume, rtol=1e-12)
    assert m.max() / m.min() - 1 < 0.01  # ~1% density variation for c_s = 10 sqrt(2 g H)


def test_density_from_pressure_inverts_tait():
    rho0, c_s, gamma = 1000.0, 20.0, 7.0
    p = np.array([-1e4, 0.0, 5e3, 1e5])
    rho = density_from_pressure(p, rho0, c_s, gamma)
    np.testing.assert_allclose(c_s**2 * rho0 / gamma * ((rho / rho0) ** gamma - 1), p)
    with pytest.raises(ValueError, match="c_s"):
        density_from_pressure(-(c_s**2) * rho0 / gamma * 1.01, rho0, c_s, gamma)


def test_taylor_green_fields():
    scene = load_scene("taylor_green_2d", spacing=0.05)
    parts = build_particles(scene)
    assert parts.counts() == {"fluid": 400, "boundary": 0, "tracer": 0}
    x, y = parts.position.T
    k = 2 * math.pi
    np.testing.assert_allclose(parts.velocity[:, 0], -np.cos(k * x) * np.sin(k * y))
    np.testing.assert_allclose(parts.velocity[:, 1], np.sin(k * x) * np.cos(k * y))
    # The lattice closes across the periodic seams.
    np.testing.assert_allclose(parts.position.min(axis=0), [0.025, 0.025])
    np.testing.assert_allclose(parts.position.max(axis=0), [0.975, 0.975])
    fl = scene.fluid
    p = -0.25 * fl.rho0 * (np.cos(2 * k * x) + np.cos(2 * k * y))
    volume = lattice_volume(scene.kernel, scene.smoothing_length, 0.05, 2)
    np.testing.assert_allclose(
        parts.mass, density_from_pressure(p, fl.rho0, fl.c_s, fl.gamma) * volume
    )
    assert parts.mass.min() < fl.rho0 * volume < parts.mass.max()


def test_uniform_velocity_and_overlapping_walls_deduplicated():
    text = MINIMAL.replace('pressure = "hydrostatic"', "velocity = [1.0, -2.0]")
    one = build_particles(scene_from_toml(text))
    assert np.all(one.velocity[one.kind == KIND_FLUID] == [1.0, -2.0])
    # A second, identical wall and one sharing the -x face add no particle twice.
    extra = '\n[[wall]]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\nfaces = ["-x", "+x", "-y"]\n'
    extra += '\n[[wall]]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\nfaces = ["-x"]\n'
    two = build_particles(scene_from_toml(text + extra))
    assert two.counts() == one.counts()
    _check_particles(scene_from_toml(text + extra), two)


def test_closed_box_has_a_lid():
    scene = scene_from_toml(MINIMAL.replace('faces = ["-x", "+x", "-y"]\n', ""))
    assert scene.walls[0].faces == ("-x", "+x", "-y", "+y")
    parts = build_particles(scene)
    assert parts.counts()["boundary"] == 16 * 16 - 10 * 10
    _check_particles(scene, parts)


def test_max_density_deviation_defaults_to_a_quarter_and_accepts_inf():
    assert load_scene("dam_break_2d").numerics.max_density_deviation == 0.25
    scene = load_scene("dam_break_2d", overrides={"numerics.max_density_deviation":
                                                         float("inf")})
    assert scene.numerics.max_density_deviation == float("inf")
    with pytest.raises(SceneError, match="max_density_deviation"):
        load_scene("dam_break_2d", overrides={"numerics.max_density_deviation": -1.0})
    with pytest.raises(SceneError, match="'spacing'"):  # inf stays refused elsewhere
        load_scene("dam_break_2d", spacing=float("inf"))


def test_non_utf8_and_deeply_nested_files_name_the_file(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("description = 'caf\xe9'\n".encode("latin-1"))
    with pytest.raises(SceneError, match=r"latin1.toml: not UTF-8 text \(byte 0xe9"):
        load_scene(bad)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 20000 + "]" * 20000 + "\n")
    with pytest.raises(SceneError, match="deep.toml: tables or arrays nested too deeply"):
        load_scene(deep)
