"""Okubo's trapping region against the eigenvalues themselves."""

import numpy as np
import pytest
import xarray as xr

import flowstruct


def _tensor(matrices):
    d = matrices.shape[-1]
    labels = ["x", "y", "z"][:d]
    return xr.DataArray(matrices, dims=("particle", "i", "j"),
                        coords={"i": labels, "j": labels}, name="velocity_gradient")


@pytest.mark.parametrize("dim", [2, 3])
def test_trapping_region_is_where_all_eigenvalues_have_negative_real_part(dim):
    rng = np.random.default_rng(7)
    m = rng.normal(size=(5000, dim, dim))
    region = flowstruct.trapping_region(flowstruct.invariants(_tensor(m))).values
    expected = np.all(np.linalg.eigvals(m).real < 0, axis=-1)
    # Exact away from the boundary (an eigenvalue with real part ~0): compare where every
    # real part is clear of zero by 1e-9.
    clear = np.all(np.abs(np.linalg.eigvals(m).real) > 1e-9, axis=-1)
    np.testing.assert_array_equal(region[clear], expected[clear])
    assert 0.05 < expected.mean() < 0.6  # both outcomes occur


def test_stable_focus_traps_and_solid_rotation_does_not():
    w, s = 1.0, 0.2
    stable_focus = np.array([[-s, -w], [w, -s]])   # tr A < 0, complex pair
    rotation = np.array([[0.0, -w], [w, 0.0]])     # centre: real parts zero
    saddle = np.diag([s, -s])
    region = flowstruct.trapping_region(
        flowstruct.invariants(_tensor(np.stack([stable_focus, rotation, saddle])))).values
    np.testing.assert_array_equal(region, [True, False, False])


def test_undefined_invariants_are_not_trapping():
    m = np.full((2, 3, 3), np.nan)
    assert not flowstruct.trapping_region(flowstruct.invariants(_tensor(m))).values.any()
