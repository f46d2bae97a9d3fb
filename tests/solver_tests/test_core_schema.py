"""solver.core.schema: the history format's tables (variables by dimension, parent and energy;
units in 2D; the attribute table and the scene keys it records). Its agreement with
data_schema.md and the files written is test_schema_doc's."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from solver.core import schema

BASE_2D = ("trajectory", "time", "x", "y", "vx", "vy", "density", "pressure", "mass", "kind")


def _names(specs):
    return tuple(spec.name for spec in specs)


def test_variables_for_each_dimension_in_schema_order():
    assert _names(schema.variables_for(2)) == BASE_2D
    assert _names(schema.variables_for(3)) == ("trajectory", "time", "x", "y", "z", "vx", "vy",
                                              "vz", "density", "pressure", "mass", "kind")
    assert _names(schema.variables_for(2, has_parent=True)) == BASE_2D + ("parent",)
    assert _names(schema.variables_for(2, has_energy=True)) == \
        BASE_2D + schema.ENERGY_VARIABLES
    assert len(schema.variables_for(3, True, True)) == 12 + 1 + 4 == len(schema.VARIABLES)


@pytest.mark.parametrize("dimension", [1, 4, "2"])
def test_variables_for_refuses_other_dimensions(dimension):
    with pytest.raises(ValueError, match=rf"dimension must be 2 or 3, got {dimension!r}"):
        schema.variables_for(dimension)


def test_dims_fill_and_precision_of_the_variables():
    by = schema.VARIABLES_BY_NAME
    assert by["x"].dims == (schema.OBS_DIM, schema.TRAJECTORY_DIM) and by["x"].fill_nan
    assert by["mass"].dims == (schema.TRAJECTORY_DIM,) and not by["mass"].fill_nan
    assert by["kinetic_energy"].dims == (schema.OBS_DIM,)
    assert by["trajectory"].dtype == "int64" and by["kind"].dtype == "int8"
    assert by["time"].dtype == "float64" and by["density"].dtype == schema.PRECISION
    assert all(by[n].when == schema.ONLY_WITH_ENERGY for n in schema.ENERGY_VARIABLES)
    assert by["z"].axis == "Z" and dict(by["z"].extra_attrs) == {"positive": "up"}
    assert by["x"].axis is None and by["y"].axis is None  # not taken for lon/lat
    assert dict(by["kind"].extra_attrs)["flag_values"] == schema.KIND_VALUES == (0, 1, 2)
    assert dict(by["trajectory"].extra_attrs) == {"cf_role": "trajectory_id"}
    for d in (2, 3):
        assert schema.POSITION_VARIABLES[d] == schema.COMPONENTS[:d]
        assert schema.VELOCITY_VARIABLES[d] == tuple("v" + c for c in schema.COMPONENTS[:d])
    assert set(schema.FIELD_VARIABLES) <= set(by)


def test_units_per_unit_depth_in_2d():
    mass = schema.VARIABLES_BY_NAME["mass"]
    assert (mass.units_for(2), mass.units_for(3)) == ("kg m-1", "kg")
    energy = schema.VARIABLES_BY_NAME["kinetic_energy"]
    assert (energy.units_for(2), energy.units_for(3)) == ("J m-1", "J")
    vx = schema.VARIABLES_BY_NAME["vx"]
    assert vx.units_for(2) == vx.units_for(3) == "m s-1"
    assert schema.PRESENTED_BY_NAME["mass"].units_for(2) == "kg m-1"
    assert schema.VARIABLES_BY_NAME["time"].units == schema.TIME_UNITS == "s"


def test_presented_variables_are_built_from_stored_ones():
    for spec in schema.PRESENTED:
        assert set(spec.sources) <= set(schema.VARIABLES_BY_NAME), spec.name
        assert all(d in (schema.TIME_DIM, schema.PARTICLE_DIM, schema.SPACE_DIM)
                   for d in spec.dims)
    presented_as = {s.presented_as for s in schema.VARIABLES}
    assert presented_as <= set(schema.PRESENTED_BY_NAME)
    assert schema.PRESENTED_TO_DISK_DIMS == {"time": "obs", "particle": "trajectory"}


def test_attribute_tables_partition_required_and_optional():
    names = [a.name for a in schema.ATTRIBUTES]
    assert len(names) == len(set(names))
    assert set(schema.REQUIRED_ATTRIBUTES) | set(schema.OPTIONAL_ATTRIBUTES) == \
        {a.name for a in schema.PARAMETER_ATTRIBUTES}
    assert not set(schema.REQUIRED_ATTRIBUTES) & set(schema.OPTIONAL_ATTRIBUTES)
    assert set(schema.REQUIRED_FILE_ATTRIBUTES) == \
        set(schema.REQUIRED_ATTRIBUTES) | {"Conventions", "featureType", "title", "source",
                                           "history"}
    # What records one scene key is optional (older and other codes' files lack it) unless
    # it was written from the first version on.
    assert not schema.ATTRIBUTES_BY_NAME["scheme"].required
    assert schema.ATTRIBUTES_BY_NAME["c_s"].required
    assert schema.ATTRIBUTES_BY_NAME["scene_full_toml"].scene_key == schema.EVERY_SCENE_KEY


def test_every_recorded_scene_key_is_a_scene_key():
    from solver.scene.keys import all_keys

    keys = {k.replace(".0.", ".") for k in all_keys()}
    recorded = [a.scene_key for a in schema.ATTRIBUTES if a.scene_key is not None]
    assert len(recorded) == len(set(recorded))
    for key in recorded:
        assert key == schema.EVERY_SCENE_KEY or key in keys, key
    assert schema.ATTRIBUTES_BY_NAME["inlet_close_time"].scene_key == "inlet.close_time"


def test_present_in():
    z = schema.VARIABLES_BY_NAME["z"]
    assert not z.present_in(2, True, True) and z.present_in(3, False, False)
    parent = schema.VARIABLES_BY_NAME["parent"]
    assert parent.present_in(2, True) and not parent.present_in(3, False)
    energy = schema.VARIABLES_BY_NAME["dissipated_energy"]
    assert energy.present_in(2, False, True) and not energy.present_in(3, True, False)


def test_kinds_and_layouts():
    assert schema.KIND_NAMES[schema.KIND_BOUNDARY] == "boundary"
    assert schema.KIND_INLET not in schema.KIND_VALUES  # solver-internal, never written
    assert schema.STATIC_KINDS == (schema.KIND_BOUNDARY,)
    assert set(schema.LAYOUTS) == {"frames", "compact"}


def test_the_module_imports_the_standard_library_only():
    """Pure Python on purpose: importable anywhere, cheaply (module docstring)."""
    import sys

    tree = ast.parse(Path(schema.__file__).read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imported |= {a.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for a in node.names}
    assert imported, "expected at least the dataclasses import"
    assert {name.split(".")[0] for name in imported} <= set(sys.stdlib_module_names)
