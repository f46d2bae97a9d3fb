"""flowstruct.gradients.normalise: eq. 29, each tensor over its Frobenius norm, against
hand-computed answers (zero and NaN tensors flagged, precision kept, dask lazy)."""

import numpy as np
import xarray as xr

from flowstruct.gradients.normalise import _normalise_rows, normalise_vgt


def test_rows_by_hand():
    flat = np.array([[3.0, 4.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [np.nan, 1.0, 0.0, 0.0],
                     [0.01, 0.0, 0.0, 0.0]])
    out, ok = _normalise_rows(flat, 0.1)
    np.testing.assert_allclose(out[0], [0.6, 0.8, 0.0, 0.0], rtol=0, atol=1e-15)
    assert ok.tolist() == [True, False, False, False]  # zero, NaN, norm below tolerance
    assert np.isnan(out[1:]).all()


def _tensor(values):
    return xr.DataArray(values, dims=("particle", "i", "j"),
                        coords={"i": list("xyz"), "j": list("xyz")}, name="velocity_gradient",
                        attrs={"units": "s-1"})


def test_solid_rotation_and_strain_unit_norm():
    w = 1.3
    rotation = np.array([[0, -w, 0], [w, 0, 0], [0, 0, 0]])
    strain = np.diag([0.7, -0.3, -0.4])
    A = _tensor(np.stack([rotation, strain, np.zeros((3, 3))]))
    N = normalise_vgt(A)
    np.testing.assert_allclose(N.values[0], rotation / (w * np.sqrt(2)), rtol=1e-15)
    np.testing.assert_allclose(N.values[1], strain / np.sqrt(0.74), rtol=1e-15)
    assert N.vgt_normalised.values.tolist() == [True, True, False]
    assert N.attrs["units"] == "1" and N.dims == A.dims


def test_float32_kept_and_dask_lazy():
    rng = np.random.default_rng(1)
    A = _tensor(rng.normal(size=(50, 3, 3)).astype(np.float32))
    eager = normalise_vgt(A)
    assert eager.dtype == np.float32
    lazy = normalise_vgt(A.chunk({"particle": 20}))
    assert lazy.chunks is not None
    np.testing.assert_array_equal(lazy.values, eager.values)
    np.testing.assert_allclose(np.sqrt((eager.values.astype(float) ** 2).sum(axis=(1, 2))), 1,
                               rtol=1e-6)
