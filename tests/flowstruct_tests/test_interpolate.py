"""Velocity and VGT at arbitrary points (flowstruct.gradients.interpolate): exact for linear
fields on a jittered lattice (2D, 3D), invalid far from the fluid, periodic images, accessor."""

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct import velocity_gradient_at
from solver.core.kernels import smoothing_length

RHO0 = 1000.0
DX = 0.1
NEIGHBOURS = {2: 24.0, 3: 55.0}
SIDE = {2: 16, 3: 10}
#: Relative error allowed for the corrected method on linear fields (round-off).
EXACT = 1e-10

G = {2: np.array([[0.4, -1.3], [1.1, -0.2]]),
     3: np.array([[0.4, -1.3, 0.5], [1.1, -0.2, -0.7], [0.3, 0.9, 0.6]])}
V0 = {2: np.array([0.3, -0.1]), 3: np.array([0.3, -0.1, 0.2])}


def jittered_lattice(dim, jitter=0.25, seed=0, side=None):
    n = side or SIDE[dim]
    axis = np.arange(n) * DX
    grid = np.meshgrid(*([axis] * dim), indexing="ij")
    x = np.stack([g.ravel() for g in grid], axis=1)
    return x + jitter * DX * np.random.default_rng(seed).uniform(-1.0, 1.0, x.shape)


def frame(x, v, **attrs):
    dim = x.shape[1]
    h = smoothing_length(DX, NEIGHBOURS[dim], dim)
    # Non-uniform densities: the interpolation must weight by m/rho, not assume a lattice.
    density = RHO0 * (1.0 + 0.05 * np.sin(np.arange(len(x))))
    return flowstruct.from_arrays(x, v, RHO0 * DX**dim, density, h, **attrs)


def interior_points(x, h, n, seed=1):
    """Random points more than one support (2 h) inside the particle block."""
    lo, hi = x.min(axis=0) + 2 * h, x.max(axis=0) - 2 * h
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, x.shape[1]))


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_field_is_exact_at_random_points(dim):
    x = jittered_lattice(dim)
    ds = frame(x, V0[dim] + x @ G[dim].T)
    h = ds.attrs["smoothing_length"]
    points = interior_points(x, h, 50)
    out = velocity_gradient_at(points, ds)
    assert out.valid.all()
    scale = np.abs(G[dim]).max()
    expected_v = V0[dim] + points @ G[dim].T
    # Measured: velocity error <= 1.4e-15, gradient <= 5.7e-15 (2D and 3D).
    np.testing.assert_allclose(out.velocity.values, expected_v, rtol=0, atol=EXACT * scale)
    np.testing.assert_allclose(out.velocity_gradient.values,
                               np.broadcast_to(G[dim], (50, dim, dim)), rtol=0,
                               atol=EXACT * scale)
    assert out.velocity_gradient.dims == ("point", "i", "j")
    assert out.velocity.dims == ("point", "space")


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_field_is_exact_near_the_edge(dim):
    # One-sided support (a point half a spacing inside a face): still exact.
    x = jittered_lattice(dim)
    ds = frame(x, V0[dim] + x @ G[dim].T)
    point = x.mean(axis=0)
    point[0] = x[:, 0].min() + 0.5 * DX
    out = velocity_gradient_at(point[None], ds)
    assert bool(out.valid[0])
    np.testing.assert_allclose(out.velocity_gradient.values[0], G[dim], atol=1e-9)


def test_sph_method_is_only_approximate_off_the_lattice():
    x = jittered_lattice(2)
    ds = frame(x, V0[2] + x @ G[2].T)
    points = interior_points(x, ds.attrs["smoothing_length"], 20)
    sph = velocity_gradient_at(points, ds, method="sph")
    err = np.abs(sph.velocity_gradient.values - G[2]).max() / np.abs(G[2]).max()
    # Eq. 27 at a point, no moment correction: measured 0.22 of |G| on this lattice
    # (25% jitter, 5% density variation); the corrected method is exact (test above).
    assert 1e-4 < err < 0.5
    assert sph.valid.all()


def test_far_point_is_invalid_without_nan_warnings():
    x = jittered_lattice(2)
    ds = frame(x, V0[2] + x @ G[2].T)
    points = np.array([[0.7, 0.7], [50.0, -30.0], [np.nan, 0.5], [-0.5, 0.7]])
    with np.errstate(all="raise"):
        out = velocity_gradient_at(points, ds)
    np.testing.assert_array_equal(out.valid.values, [True, False, False, False])
    assert out.neighbours.values[1] == 0 and out.neighbours.values[3] == 0
    assert np.all(np.isnan(out.velocity.values[1:]))
    assert np.all(np.isnan(out.velocity_gradient.values[1:]))
    assert np.all(np.isfinite(out.velocity_gradient.values[0]))


def test_only_fluid_particles_interpolate():
    x = jittered_lattice(2)
    v = V0[2] + x @ G[2].T
    kind = np.zeros(len(x), dtype=np.int8)
    wall = x[:, 0] < 0.45
    kind[wall] = 1
    v[wall] = 0.0  # a no-slip wall: not a linear continuation of the fluid's field
    ds = frame(x, v, kind=kind)
    h = ds.attrs["smoothing_length"]
    point = np.array([[0.45 + 1.5 * h, 0.75]])  # within a support (2 h) of wall particles
    out = velocity_gradient_at(point, ds)
    assert out.neighbours.values[0] < velocity_gradient_at(point, ds,
                                                           include_boundary=True).neighbours[0]
    np.testing.assert_allclose(out.velocity_gradient.values[0], G[2], atol=1e-9)
    with_wall = velocity_gradient_at(point, ds, include_boundary=True)
    assert np.abs(with_wall.velocity_gradient.values[0] - G[2]).max() > 1e-3


def test_periodic_images():
    # x periodic: a linear field compatible with that period is the shear u = gamma y
    # (constant along x), so the exact answer holds across the seam too.
    x = jittered_lattice(2, side=16)
    x[:, 0] = np.mod(x[:, 0], 16 * DX)  # particles inside the period [0, 1.6)
    gamma = 0.8
    v = np.stack([gamma * x[:, 1], np.zeros(len(x))], axis=1)
    ds = frame(x, v, periodic=np.array([1, 0]), domain_lower=np.array([0.0, -0.5]),
               domain_upper=np.array([16 * DX, 2.0]))
    y = 0.8
    # On the periodic seam, and the same points shifted by a period (wrapped back in).
    points = np.array([[0.0, y], [16 * DX - 0.01, y], [16 * DX + 0.3, y]])
    out = velocity_gradient_at(points, ds)
    assert out.valid.all()
    np.testing.assert_allclose(out.velocity_gradient.values,
                               np.broadcast_to([[0, gamma], [0, 0]], (3, 2, 2)), atol=1e-9)
    np.testing.assert_allclose(out.velocity.values[:, 0], gamma * y, atol=1e-9)
    # Without the periodic attributes the seam is a free edge: the search sees one side.
    plain = velocity_gradient_at(points, frame(x, v))
    assert plain.neighbours.values[0] < out.neighbours.values[0]


def test_dataarray_points_accessor_and_criteria():
    x = jittered_lattice(2)
    w = 1.3
    ds = frame(x, x @ np.array([[0, -w], [w, 0]]).T)
    points = xr.DataArray(interior_points(x, ds.attrs["smoothing_length"], 5),
                          dims=("point", "space"), coords={"point": [10, 11, 12, 13, 14]})
    out = ds.flowstruct.velocity_gradient_at(points)
    assert list(out.point.values) == [10, 11, 12, 13, 14]
    # The interpolated tensor has the VGT layout: the vortex criteria apply directly.
    np.testing.assert_allclose(flowstruct.swirling_strength(out.velocity_gradient), w,
                               rtol=1e-10)
    np.testing.assert_allclose(flowstruct.vorticity(out.velocity_gradient), 2 * w, rtol=1e-10)
    with pytest.raises(ValueError, match="one frame"):
        velocity_gradient_at(points, ds.isel(time=[0, 0]))
