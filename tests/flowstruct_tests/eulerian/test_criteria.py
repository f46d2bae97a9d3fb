"""Vortex criteria (flowstruct.eulerian.criteria) on analytic tensors, against numpy's eigenvalues
on random tensors, lazily on dask, and through the ds.flowstruct accessor."""

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct import (
    invariants,
    lambda2,
    okubo_weiss,
    q_criterion,
    swirling_strength,
    vorticity,
)

W, S, G = 1.3, 0.7, 2.0


def tensor(a, units="s-1"):
    """A VGT DataArray like velocity_gradient's, with a vgt_valid coordinate."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[None]
    d = a.shape[-1]
    labels = ["x", "y", "z"][:d]
    return xr.DataArray(
        a, dims=("particle", "i", "j"),
        coords={"particle": np.arange(a.shape[0]), "i": labels, "j": labels,
                "vgt_valid": ("particle", np.ones(a.shape[0], dtype=bool))},
        name="velocity_gradient", attrs={"units": units})


ROTATION = {2: [[0, -W], [W, 0]], 3: [[0, -W, 0], [W, 0, 0], [0, 0, 0]]}
STRAIN = {2: [[S, 0], [0, -S]], 3: [[S, 0, 0], [0, -0.3, 0], [0, 0, -0.4]]}
SHEAR = {2: [[0, G], [0, 0]], 3: [[0, G, 0], [0, 0, 0], [0, 0, 0]]}


@pytest.mark.parametrize("dim", [2, 3])
def test_solid_rotation(dim):
    A = tensor(ROTATION[dim])
    omega = vorticity(A)
    if dim == 2:
        assert omega.values == pytest.approx([2 * W])
    else:
        assert omega.dims == ("particle", "space")
        assert list(omega.space.values) == ["x", "y", "z"]
        np.testing.assert_allclose(omega.values, [[0, 0, 2 * W]])
    assert q_criterion(A).values == pytest.approx([W * W])  # |W|^2 = 2 w^2, S = 0
    assert lambda2(A).values == pytest.approx([-W * W])
    assert swirling_strength(A).values == pytest.approx([W])
    if dim == 2:
        assert okubo_weiss(A).values == pytest.approx([-4 * W * W])


@pytest.mark.parametrize("dim", [2, 3])
def test_pure_strain(dim):
    A = tensor(STRAIN[dim])
    np.testing.assert_allclose(np.asarray(vorticity(A).values), 0.0)
    s2 = np.sum(np.diag(STRAIN[dim]) ** 2)
    assert q_criterion(A).values == pytest.approx([-0.5 * s2])
    # S^2 eigenvalues are the squared rates: 0.49, 0.16, 0.09 (3D), 0.49 twice (2D).
    assert lambda2(A).values == pytest.approx([0.16 if dim == 3 else S * S])
    assert lambda2(A).values[0] > 0
    assert swirling_strength(A).values == pytest.approx([0.0])
    if dim == 2:
        assert okubo_weiss(A).values == pytest.approx([4 * S * S])


@pytest.mark.parametrize("dim", [2, 3])
def test_simple_shear_is_the_borderline(dim):
    A = tensor(SHEAR[dim])
    omega = np.asarray(vorticity(A).values).ravel()
    assert omega[-1] == pytest.approx(-G)  # omega_z = dv/dx - du/dy = -G
    assert q_criterion(A).values == pytest.approx([0.0], abs=1e-15)
    assert lambda2(A).values == pytest.approx([0.0], abs=1e-15)
    assert swirling_strength(A).values == pytest.approx([0.0], abs=1e-15)
    if dim == 2:
        assert okubo_weiss(A).values == pytest.approx([0.0], abs=1e-15)


def random_tensors(dim, n=2000, seed=1):
    # Mixed scales, so that both real and complex eigenvalues and wide ranges occur.
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, dim, dim)) * 10.0 ** rng.uniform(-3, 3, size=(n, 1, 1))


@pytest.mark.parametrize("dim", [2, 3])
def test_swirling_strength_against_numpy_eigenvalues(dim):
    a = random_tensors(dim)
    expected = np.abs(np.linalg.eigvals(a).imag).max(axis=-1)
    got = swirling_strength(tensor(a)).values
    norm = np.linalg.norm(a, axis=(-2, -1))
    # Measured: max error 1.5e-13 |A| (3D); numpy's eigenvalues are themselves that
    # uncertain near double real roots, where lambda_ci -> 0.
    np.testing.assert_array_less(np.abs(got - expected), 1e-11 * norm)
    assert np.all(got >= 0)
    assert 0.2 < np.mean(expected > 0) < 0.9  # both kinds of tensor are really tested


@pytest.mark.parametrize("dim", [2, 3])
def test_lambda2_against_numpy_eigenvalues(dim):
    a = random_tensors(dim, seed=2)
    s = 0.5 * (a + np.swapaxes(a, -1, -2))
    w = 0.5 * (a - np.swapaxes(a, -1, -2))
    ev = np.sort(np.linalg.eigvals(s @ s + w @ w).real, axis=-1)  # ascending
    # 3D: the middle eigenvalue; 2D: the larger one.
    expected = ev[:, 1]
    if dim == 2:
        # ... which is negative exactly where the middle eigenvalue of the field embedded
        # in 3D (one more eigenvalue, 0) is.
        middle_3d = np.sort(np.concatenate([ev, np.zeros((len(a), 1))], axis=1), axis=1)[:, 1]
        assert np.array_equal(middle_3d < 0, expected < 0)
    got = lambda2(tensor(a)).values
    norm = np.linalg.norm(a, axis=(-2, -1))
    np.testing.assert_array_less(np.abs(got - expected), 1e-12 * norm ** 2)


@pytest.mark.parametrize("dim", [2, 3])
def test_q_criterion_against_definition_and_invariants(dim):
    a = random_tensors(dim, seed=3)
    s = 0.5 * (a + np.swapaxes(a, -1, -2))
    w = 0.5 * (a - np.swapaxes(a, -1, -2))
    expected = 0.5 * (np.sum(w * w, axis=(-2, -1)) - np.sum(s * s, axis=(-2, -1)))
    A = tensor(a)
    got = q_criterion(A).values
    scale = np.linalg.norm(a, axis=(-2, -1)) ** 2
    np.testing.assert_array_less(np.abs(got - expected), 1e-13 * scale)
    if dim == 3:  # the incompressible second invariant, -tr(A A)/2
        q_inv = invariants(A, compressible=False)["Q"].values
        np.testing.assert_array_less(np.abs(got - q_inv), 1e-13 * scale)


def test_okubo_weiss_is_minus_four_det_for_divergence_free_2d():
    a = random_tensors(2, seed=4)
    a[:, 1, 1] = -a[:, 0, 0]
    got = okubo_weiss(tensor(a)).values
    scale = np.linalg.norm(a, axis=(-2, -1)) ** 2
    np.testing.assert_array_less(np.abs(got + 4 * np.linalg.det(a)), 1e-12 * scale)


def test_okubo_weiss_refuses_3d_with_a_hint():
    A = tensor(ROTATION[3])
    with pytest.raises(ValueError, match="2D tensors only"):
        okubo_weiss(A)
    # The documented way to use one plane of a 3D field.
    assert okubo_weiss(A.isel(i=[0, 1], j=[0, 1])).values == pytest.approx([-4 * W * W])


def test_attributes_coordinates_and_nan():
    a = random_tensors(3, n=4)
    a[2] = np.nan  # a non-fluid particle
    A = tensor(a)
    expected_units = {vorticity: "s-1", q_criterion: "s-2", lambda2: "s-2",
                      swirling_strength: "s-1"}
    for f, units in expected_units.items():
        out = f(A)
        assert out.name == f.__name__
        assert out.attrs["units"] == units and out.attrs["long_name"]
        assert "vgt_valid" in out.coords and "i" not in out.dims and "j" not in out.dims
        values = np.asarray(out.values)
        assert np.all(np.isnan(values[2])) and np.all(np.isfinite(np.delete(values, 2, 0)))
    # A normalised tensor is dimensionless, and so is everything computed from it.
    assert q_criterion(tensor(a, units="1")).attrs["units"] == "1"


@pytest.mark.parametrize("dim", [2, 3])
def test_dask_stays_lazy_and_equals_eager(dim):
    pytest.importorskip("dask")
    a = random_tensors(dim, n=60, seed=5).reshape(3, 20, dim, dim)  # (time, particle, i, j)
    a[1, 3] = np.nan
    labels = ["x", "y", "z"][:dim]
    eager = xr.DataArray(a, dims=("time", "particle", "i", "j"),
                         coords={"i": labels, "j": labels}, attrs={"units": "s-1"})
    lazy = eager.chunk({"time": 1, "particle": 10})
    functions = [vorticity, q_criterion, lambda2, swirling_strength]
    if dim == 2:
        functions.append(okubo_weiss)
    for f in functions:
        out = f(lazy)
        assert out.chunks is not None, f.__name__  # still a dask graph
        xr.testing.assert_allclose(out.compute(), f(eager), rtol=1e-12)


def test_accessor_computes_the_vgt_first():
    # Solid rotation on a small lattice: the accessor's criteria equal the functions'.
    dx = 0.1
    axis = np.arange(12) * dx
    x = np.stack([g.ravel() for g in np.meshgrid(axis, axis, indexing="ij")], axis=1)
    v = x @ np.array(ROTATION[2], dtype=float).T
    ds = flowstruct.from_arrays(x, v, 1000.0 * dx * dx, np.full(len(x), 1000.0), 1.3 * dx)
    A = flowstruct.velocity_gradient(ds)
    for name in ("vorticity", "q_criterion", "lambda2", "swirling_strength", "okubo_weiss"):
        via_accessor = getattr(ds.flowstruct, name)()
        xr.testing.assert_allclose(via_accessor, getattr(flowstruct, name)(A))
        xr.testing.assert_allclose(getattr(ds.flowstruct, name)(A), via_accessor)
    valid = A.vgt_valid.values
    np.testing.assert_allclose(ds.flowstruct.swirling_strength().values[valid], W, rtol=1e-9)


@pytest.mark.parametrize("criterion", [vorticity, q_criterion, lambda2, swirling_strength,
                                       okubo_weiss])
def test_every_criterion_documents_its_argument_and_result(criterion):
    doc = criterion.__doc__
    assert "Parameters\n----------\nA : xarray.DataArray" in doc
    assert f"Returns\n-------\nxarray.DataArray\n    ``{criterion.__name__}``" in doc
