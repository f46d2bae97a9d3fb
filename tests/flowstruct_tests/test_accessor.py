"""The ``ds.flowstruct`` accessor (flowstruct.accessor): each method is its public function
with this Dataset put where the function takes it, the VGT computed first where a tensor
is wanted (with the keywords the function does not take), the results and their attrs
the function's own; signatures and docstrings say so."""

import inspect

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.accessor import FlowstructAccessor

#: A linear, divergence-free velocity field: its VGT everywhere (eq. 27 is exact for it).
G = np.array([[0.3, -1.0], [0.6, -0.3]])


@pytest.fixture(scope="module")
def ds():
    g = np.arange(7.0)
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    return flowstruct.from_arrays(x, x @ G.T, 1.0, np.ones(len(x)), 1.3)


def test_the_accessor_is_registered_and_holds_its_dataset(ds):
    acc = ds.flowstruct
    assert isinstance(acc, FlowstructAccessor) and acc._ds is ds
    assert ds.flowstruct is acc  # xarray caches one accessor per Dataset


def test_dataset_methods_equal_the_functions_and_keep_attrs(ds):
    A = flowstruct.velocity_gradient(ds, method="sph")
    via = ds.flowstruct.velocity_gradient(method="sph")
    xr.testing.assert_identical(via, A)
    assert via.attrs == A.attrs and via.attrs["units"] == "s-1"
    corrected = ds.flowstruct.velocity_gradient()
    valid = corrected["vgt_valid"].values
    assert valid.any()
    np.testing.assert_allclose(corrected.values[valid], np.broadcast_to(G, (valid.sum(), 2, 2)),
                               atol=1e-12)  # the known answer, where the estimate is valid


def test_after_methods_put_the_dataset_second(ds):
    A = flowstruct.velocity_gradient(ds)
    xr.testing.assert_identical(ds.flowstruct.smooth_vgt(A, 0.5, iterations=2),
                                flowstruct.smooth_vgt(A, ds, 0.5, iterations=2))
    # velocity_gradient_at, the other method of this kind, is checked through the accessor
    # in test_interpolate.py (its own compile would add seconds here).


def test_tensor_methods_compute_the_vgt_with_the_keywords_they_do_not_take(ds):
    """``method`` is velocity_gradient's; ``compressible`` is invariants' own."""
    A = flowstruct.velocity_gradient(ds, method="sph")
    xr.testing.assert_identical(ds.flowstruct.vorticity(method="sph"), flowstruct.vorticity(A))
    xr.testing.assert_identical(ds.flowstruct.invariants(method="sph", compressible=False),
                                flowstruct.invariants(A, compressible=False))
    # A given is used as it is (no VGT computed); the known answer: omega_z = G10 - G01.
    omega = ds.flowstruct.vorticity(A=xr.DataArray(np.broadcast_to(G, (3, 2, 2)),
                                                   dims=("particle", "i", "j"),
                                                   attrs={"units": "s-1"}))
    np.testing.assert_allclose(omega.values.ravel(), G[1, 0] - G[0, 1], rtol=1e-15)


def test_invariants_methods_classify_the_invariants_of_the_vgt(ds):
    A = flowstruct.velocity_gradient(ds)
    expected = flowstruct.classify_flow(flowstruct.invariants(A))
    got = ds.flowstruct.classify_flow()
    xr.testing.assert_identical(got, expected)
    assert got.attrs["flag_meanings"] == expected.attrs["flag_meanings"]
    xr.testing.assert_identical(ds.flowstruct.classify_flow(A, compressible=False),
                                flowstruct.classify_flow(flowstruct.invariants(
                                    A, compressible=False)))


def test_an_unknown_keyword_is_refused_by_name(ds):
    with pytest.raises(TypeError, match="no_such_option"):
        ds.flowstruct.vorticity(no_such_option=1)


@pytest.mark.parametrize(("name", "parameters"), [
    ("velocity_gradient", ["self", "method", "include_boundary", "max_condition",
                           "min_determinant", "backend"]),
    ("smooth_vgt", ["self", "A", "eps_A", "iterations", "backend"]),
    ("q_criterion", ["self", "A", "kwargs"]),
    ("invariants", ["self", "A", "compressible", "backend", "kwargs"]),
    ("classify_flow", ["self", "A", "kwargs"]),
])
def test_signatures_are_the_functions_without_the_dataset(name, parameters):
    method = getattr(FlowstructAccessor, name)
    assert list(inspect.signature(method).parameters) == parameters
    if "A" in parameters and name != "smooth_vgt":
        assert inspect.signature(method).parameters["A"].default is None


def test_docstrings_and_names_point_at_the_function():
    for name in ("velocity_gradient", "smooth_vgt", "vorticity", "classify_flow"):
        method = getattr(FlowstructAccessor, name)
        assert method.__name__ == name
        assert method.__qualname__ == f"FlowstructAccessor.{name}"
        doc = inspect.getdoc(method)
        assert doc.startswith(f":func:`flowstruct.{name}`"), doc
        summary = inspect.getdoc(getattr(flowstruct, name)).split("\n\n")[0]
        assert summary in doc
    assert "this Dataset's VGT" in inspect.getdoc(FlowstructAccessor.vorticity)
