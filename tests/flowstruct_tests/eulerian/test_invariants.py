"""P, Q, R and Delta of flowstruct.eulerian.invariants against the eigenvalues: for a tensor
with eigenvalues l1, l2, l3 the characteristic cubic is ``l^3 + P l^2 + Q l + R`` (eq. 4),
so ``P = -(l1 + l2 + l3)``, ``Q = l1 l2 + l2 l3 + l3 l1``, ``R = -l1 l2 l3``, and the sign
of Delta says whether a complex pair exists (3D: Delta > 0; 2D: Delta < 0)."""

import numpy as np
import pytest
import xarray as xr

from flowstruct import invariants


def tensors(values):
    values = np.asarray(values, dtype=np.float64)
    return xr.DataArray(values, dims=("particle", "i", "j"))


def random_similar(eigen, rng):
    """A tensor with the given eigenvalues (real, or a complex pair as a 2x2 block) in a
    random basis: the invariants cannot see the basis."""
    S = rng.normal(size=(3, 3))
    return S @ eigen @ np.linalg.inv(S)


def test_3d_invariants_are_the_cubics_coefficients():
    rng = np.random.default_rng(7)
    real = np.diag([0.7, -0.2, -1.1])  # three real eigenvalues: a saddle, Delta < 0
    focus = np.array([[0.1, -2.0, 0.0], [2.0, 0.1, 0.0], [0.0, 0.0, -0.5]])  # 0.1 +- 2i, -0.5
    inv = invariants(tensors([random_similar(real, rng), random_similar(focus, rng)]))
    l1, l2, l3 = 0.7, -0.2, -1.1
    np.testing.assert_allclose(inv.P[0], -(l1 + l2 + l3), atol=1e-12)
    np.testing.assert_allclose(inv.Q[0], l1 * l2 + l2 * l3 + l3 * l1, atol=1e-11)
    np.testing.assert_allclose(inv.R[0], -l1 * l2 * l3, atol=1e-11)
    lam = np.array([0.1 + 2j, 0.1 - 2j, -0.5])
    np.testing.assert_allclose(inv.P[1], -lam.sum().real, atol=1e-11)
    np.testing.assert_allclose(inv.Q[1], (lam[0] * lam[1] + lam[1] * lam[2]
                                          + lam[2] * lam[0]).real, atol=1e-10)
    np.testing.assert_allclose(inv.R[1], -np.prod(lam).real, atol=1e-10)
    assert inv.Delta[0] < 0 < inv.Delta[1]


def test_3d_delta_is_the_cubics_discriminant_over_108():
    rng = np.random.default_rng(11)
    A = rng.normal(size=(200, 3, 3))
    inv = invariants(tensors(A))
    P, Q, R = inv.P.values, inv.Q.values, inv.R.values
    discriminant = 27 * R**2 + (4 * P**3 - 18 * P * Q) * R + 4 * Q**3 - P**2 * Q**2
    np.testing.assert_allclose(108 * inv.Delta.values, discriminant, rtol=1e-9, atol=1e-9)
    # Complex eigenvalues exactly where Delta > 0 (away from Delta ~ 0 round-off).
    complex_pair = np.abs(np.linalg.eigvals(A).imag).max(axis=1) > 1e-9
    clear = np.abs(inv.Delta.values) > 1e-9
    np.testing.assert_array_equal((inv.Delta.values > 0)[clear], complex_pair[clear])


@pytest.mark.parametrize("w", [0.5, 3.0])
def test_2d_solid_rotation(w):
    inv = invariants(tensors([[[0.0, -w], [w, 0.0]]]))
    assert "R" not in inv
    np.testing.assert_allclose([inv.P[0], inv.Q[0], inv.Delta[0]], [0.0, w**2, -4 * w**2],
                               atol=1e-14)


def test_incompressible_forms_ignore_the_trace():
    A = np.diag([1.0, 2.0, -4.0])  # tr A = -1
    inv = invariants(tensors([A]), compressible=False)
    assert float(inv.P[0]) == 0.0
    np.testing.assert_allclose(inv.Q[0], -0.5 * np.trace(A @ A), atol=1e-13)
    np.testing.assert_allclose(inv.R[0], -np.linalg.det(A), atol=1e-12)
