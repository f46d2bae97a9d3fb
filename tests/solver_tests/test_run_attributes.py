"""solver.run_attributes: a history's global attributes, derived from the scene through
the schema's table, record every scene key (data_schema.md, *Global attributes*)."""

import dataclasses
from types import SimpleNamespace

import netCDF4
import numpy as np
import pytest

import solver
from solver.core import schema
from solver.run_attributes import DERIVED, history_attributes, stored
from solver.scene import list_scenes, load_scene, scene_from_toml
from solver.scene.model import SCHEMES

STEPPER = SimpleNamespace(kernel=SimpleNamespace(h=0.0123), gradient_moment=1.01)
SCENES = [name for name, _ in list_scenes()]


def _same_scene(a, b):
    """The fields of two scenes that differ, besides where they came from."""
    return [f.name for f in dataclasses.fields(a)
            if f.name not in ("source", "toml_text") and getattr(a, f.name) != getattr(b, f.name)]


def test_each_attribute_is_derived_or_records_a_key_or_is_the_frame_state():
    for spec in schema.PARAMETER_ATTRIBUTES:
        assert (spec.name in DERIVED or spec.scene_key is not None
                or spec.name.startswith("resume_")), spec.name
    assert set(DERIVED) <= set(schema.ATTRIBUTES_BY_NAME)


@pytest.mark.parametrize("name", SCENES)
def test_the_scene_s_keys_are_recorded_as_the_table_says(name):
    scene = load_scene(name)
    attrs = history_attributes(scene, STEPPER)
    assert attrs["scheme"] == scene.numerics.scheme
    assert attrs["rho0"] == scene.fluid.rho0 and attrs["c_s"] == scene.fluid.c_s
    assert attrs["end_time"] == scene.end_time and attrs["cfl"] == scene.numerics.cfl
    assert attrs["output_layout"] == scene.output.layout
    assert attrs["periodic"].dtype == np.int8 and attrs["domain_lower"].dtype == np.float64
    assert attrs["smoothing_length"] == 0.0123 and attrs["kernel_gradient_moment"] == 1.01
    assert attrs["code_version"] == solver.__version__
    assert ("inlet_speed" in attrs) == (scene.inlet is not None)
    assert ("tracers_radius" in attrs) == (scene.tracers is not None)
    assert "resume_step" not in attrs  # written with every frame instead
    back = scene_from_toml(attrs["scene_full_toml"], name=scene.name)
    assert _same_scene(scene, back) == []


def test_the_bundled_scenes_record_more_than_the_default_scheme():
    schemes = {history_attributes(load_scene(name), STEPPER)["scheme"] for name in SCENES}
    assert schemes == set(SCHEMES)  # each recorded as itself, not as the default


def test_overridden_and_unset_keys():
    scene = load_scene("dam_break_2d", overrides={
        "numerics.scheme": "delta", "numerics.dt": 1e-4, "numerics.max_steps": 50,
        "numerics.precision": "float32"})
    attrs = history_attributes(scene, STEPPER)
    assert attrs["scheme"] == "delta" and 'scheme = "delta"' in attrs["scene_full_toml"]
    assert (attrs["dt"], attrs["dt_mode"], attrs["max_steps"]) == (1e-4, "fixed", 50)
    assert attrs["output_precision"] == "float32"  # the run's, output.precision float64
    plain = history_attributes(load_scene("dam_break_2d"), STEPPER)
    assert "dt" not in plain and plain["dt_mode"] == "adaptive" and plain["max_steps"] == 0
    assert "dt =" not in plain["scene_full_toml"]


def test_stored_values_take_the_attribute_s_type():
    spec = schema.ATTRIBUTES_BY_NAME
    assert stored(spec["periodic"], (True, False)).tolist() == [1, 0]
    assert stored(spec["gravity"], (0, -9.81)).dtype == np.float64
    assert type(stored(spec["end_time"], 2)) is float
    assert stored(spec["inlet_speed"], None) is None


def test_a_run_and_its_resume_record_the_scene(tmp_path):
    out = tmp_path / "still.nc"
    overrides = {"spacing": 0.1, "end_time": 0.02, "output_interval": 0.01}
    first = load_scene("still_water_2d", overrides=overrides)
    solver.run(first, out, progress=False)
    with netCDF4.Dataset(out) as nc:
        assert nc.getncattr("scheme") == first.numerics.scheme == "delta"  # the file's
        assert nc.getncattr("end_time") == 0.02
        back = scene_from_toml(nc.getncattr("scene_full_toml"), name=first.name)
    assert _same_scene(first, back) == []
    longer = load_scene("still_water_2d", overrides={**overrides, "end_time": 0.03})
    solver.run(longer, out, progress=False, resume=True)
    with netCDF4.Dataset(out) as nc:
        assert nc.getncattr("end_time") == 0.03
        assert "end_time = 0.03" in nc.getncattr("scene_full_toml")
        assert nc.getncattr("scene_toml") == longer.toml_text
