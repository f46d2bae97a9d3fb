"""solver.scene.model: the scene's frozen dataclasses (each field states its key once),
lattice_count, the faces of a dimension and the defaults that depend on the dimension."""

from __future__ import annotations

import dataclasses
import math

import pytest

from solver.core.kernels import smoothing_length
from solver.scene import (
    FACE_NAMES,
    Block,
    Domain,
    Fluid,
    Numerics,
    Scene,
    SceneError,
    Wall,
    lattice_count,
    load_scene,
)
from solver.scene import model


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


@pytest.mark.parametrize("extent, spacing, count", [
    (1.0, 0.02, 50),  # 50.000000000000004 spacings
    (1.0, 0.1, 10), (0.3, 0.1, 3),  # 0.3 / 0.1 = 2.9999999999999996: round-off absorbed
    (0.99, 0.1, 9), (0.1 * (1 - 2e-6), 0.1, 0), (0.1 * (1 - 5e-7), 0.1, 1),
    (0.0, 0.1, 0), (-1.0, 0.1, 0),
])
def test_lattice_count(extent, spacing, count):
    assert lattice_count(extent, spacing) == count
    assert isinstance(lattice_count(extent, spacing), int)


def test_faces_of_a_dimension():
    assert model.faces_of(2) == ("-x", "+x", "-y", "+y")
    assert model.faces_of(3) == FACE_NAMES


def test_vector_defaults_follow_the_dimension():
    assert Domain(lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0)).periodic == (False,) * 3
    assert Domain(lower=(0.0, 0.0), upper=(1.0, 1.0), periodic=(True, False)).periodic == \
        (True, False)
    assert Block(lower=(0.0, 0.0), upper=(1.0, 1.0)).velocity == (0.0, 0.0)
    assert Wall(lower=(0.0,) * 3, upper=(1.0,) * 3).faces == FACE_NAMES
    assert Wall(lower=(0.0, 0.0), upper=(1.0, 1.0), faces=("-y",)).faces == ("-y",)


def test_the_classes_are_frozen_and_keyword_only():
    fluid = Fluid(c_s=10.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fluid.c_s = 20.0
    with pytest.raises(TypeError):
        Fluid(10.0)  # noqa: the keys are named, never positional
    with pytest.raises(TypeError, match="c_s"):
        Fluid()  # required: no default


def test_smoothing_length_from_spacing_neighbours_and_dimension():
    scene = load_scene("dam_break_2d", spacing=0.05, neighbours=30)
    assert scene.smoothing_length == smoothing_length(0.05, 30.0, 2)
    assert scene.smoothing_length > scene.spacing


def test_key_rules_live_on_the_fields():
    fields = {f.name: f for f in dataclasses.fields(Fluid)}
    rule = fields["c_s"].metadata[model.SCENE_KEY]
    assert rule.expected == "a number > 0 (speed of sound [m/s])"
    assert rule.check(1e-9) and not rule.check(0.0) and rule.required is None
    assert not model.has_default(fields["c_s"]) and model.has_default(fields["rho0"])
    numerics = {f.name: f for f in dataclasses.fields(Numerics)}
    assert model.has_default(numerics["dt"])  # default None counts as a default
    cfl = numerics["cfl"].metadata[model.SCENE_KEY]
    assert cfl.check(1.0) and not cfl.check(0.0) and not cfl.check(1.0 + 1e-12)
    assert numerics["max_density_deviation"].metadata[model.SCENE_KEY].infinite
    scheme = numerics["scheme"].metadata[model.SCENE_KEY]
    assert scheme.choices == model.SCHEMES
    assert scheme.expected == "a scheme: one of " + ", ".join(repr(s) for s in model.SCHEMES)
    scene_fields = {f.name: f for f in dataclasses.fields(Scene)}
    assert scene_fields["blocks"].metadata[model.SCENE_KEY].toml_name == "block"
    assert scene_fields["gravity"].metadata[model.SCENE_KEY].unwrap == "g"
    assert model.SCENE_KEY not in scene_fields["source"].metadata


def test_numerics_defaults_satisfy_their_own_checks():
    """Whatever the defaults are, each one passes its key's check (no pinned values)."""
    for cls in (Numerics, Fluid):
        instance = cls() if cls is Numerics else cls(c_s=1.0)
        for f in dataclasses.fields(cls):
            rule = f.metadata[model.SCENE_KEY]
            value = getattr(instance, f.name)
            if value is None or not model.has_default(f):
                continue
            if rule.check is not None:
                assert rule.check(value), f.name
            if rule.choices:
                assert value in rule.choices, f.name
            if isinstance(value, float):
                assert math.isfinite(value) or rule.infinite, f.name
