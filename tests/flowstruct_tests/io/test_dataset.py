"""flowstruct.io.dataset.assemble: the one layout of the presented Dataset (data_schema.md),
its dims, coordinates and the schema's attributes, for 2D and 3D."""

import numpy as np
import pytest

from flowstruct.io.dataset import assemble, variable_attrs
from solver.core import schema

T, N = 2, 3


def _arrays(dimension, **extra):
    rng = np.random.default_rng(1)
    return dict(
        time=[0.0, 0.5], particle=[10, 11, 12],
        position=rng.random((T, N, dimension)), velocity=rng.random((T, N, dimension)),
        density=np.full((T, N), 1000.0), pressure=np.zeros((T, N)),
        mass=np.array([1.0, 1.0, 2.0]), kind=np.array([0, 0, 1], dtype=np.int8),
        parent=None, dimension=dimension, attrs={"kernel": "wendland_c2"}, **extra)


@pytest.mark.parametrize("dimension", [2, 3])
def test_dims_coordinates_and_values_are_laid_out_once(dimension):
    given = _arrays(dimension)
    ds = assemble(**given)
    assert ds["position"].dims == ("time", "particle", "space")
    assert ds["density"].dims == ("time", "particle")
    assert ds["mass"].dims == ds["kind"].dims == ("particle",)
    assert dict(ds.sizes) == {"time": T, "particle": N, "space": dimension}
    assert list(ds["space"].values) == ["x", "y", "z"][:dimension]
    assert ds["time"].dtype == np.float64 and ds["particle"].dtype == np.int64
    np.testing.assert_array_equal(ds["particle"].values, [10, 11, 12])
    np.testing.assert_array_equal(ds["position"].values, given["position"])
    np.testing.assert_array_equal(ds["velocity"].values, given["velocity"])
    assert ds.attrs == {"kernel": "wendland_c2"}
    assert "parent" not in ds and "kinetic_energy" not in ds


def test_units_and_long_names_are_the_schemas_for_the_dimension():
    two, three = assemble(**_arrays(2)), assemble(**_arrays(3))
    assert two["time"].attrs["units"] == "s"
    assert two["position"].attrs == {"long_name": "particle position", "units": "m"}
    assert two["velocity"].attrs["units"] == "m s-1"
    assert two["density"].attrs["units"] == "kg m-3"
    assert two["pressure"].attrs["units"] == "Pa"
    # A 2D mass is per metre of depth.
    assert two["mass"].attrs["units"] == "kg m-1" and three["mass"].attrs["units"] == "kg"
    assert "units" not in two["particle"].attrs and "units" not in two["kind"].attrs


def test_kind_is_a_cf_flag_variable():
    attrs = variable_attrs("kind", 3)
    np.testing.assert_array_equal(attrs["flag_values"], [0, 1, 2])
    assert attrs["flag_values"].dtype == np.int8
    assert attrs["flag_meanings"] == "fluid boundary tracer"


def test_parent_and_energy_are_added_when_given():
    energy = {name: np.array([1.0, 2.0]) for name in schema.ENERGY_VARIABLES}
    ds = assemble(**{**_arrays(2), "parent": np.array([-1, -1, 0])}, energy=energy)
    np.testing.assert_array_equal(ds["parent"].values, [-1, -1, 0])
    assert ds["parent"].dims == ("particle",)
    for name in schema.ENERGY_VARIABLES:
        assert ds[name].dims == ("time",)
        np.testing.assert_array_equal(ds[name].values, [1.0, 2.0])
    assert ds["kinetic_energy"].attrs["units"] == "J m-1"  # 2D: per metre of depth
