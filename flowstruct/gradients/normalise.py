"""The normalisation of eq. 29: each VGT divided by its Frobenius norm
(``docs/method.md`` §2).
"""

from __future__ import annotations

import numba
import numpy as np
import xarray as xr

from ..api import public

def _normalise_tensors(values, tolerance):
    """numpy front end of :func:`_normalise_rows`: ``(..., d, d)`` in, ``(normalised,
    ok)`` out."""
    d = values.shape[-1]
    dtype = values.dtype if values.dtype in (np.float32, np.float64) else np.float64
    flat = np.ascontiguousarray(np.reshape(values, (-1, d * d)), dtype=dtype)
    out, ok = _normalise_rows(flat, tolerance)
    return np.reshape(out, values.shape), np.reshape(ok, values.shape[:-2])


@numba.njit(cache=True, parallel=True)
def _normalise_rows(flat, tolerance):
    """Eq. 29 row by row in one pass, in the input's precision: ``row / |row|`` where the
    norm exceeds ``tolerance`` (False for NaN too), else NaN and ``ok = False``."""
    n, k = flat.shape
    out = np.empty_like(flat)
    ok = np.zeros(n, dtype=np.bool_)
    zero = flat.dtype.type(0.0)
    for a in numba.prange(n):
        s = zero
        for c in range(k):
            s += flat[a, c] * flat[a, c]
        norm = np.sqrt(s)
        if norm > tolerance:
            ok[a] = True
            for c in range(k):
                out[a, c] = flat[a, c] / norm
        else:
            for c in range(k):
                out[a, c] = np.nan
    return out, ok


@public
def normalise_vgt(A, tolerance=0.0):
    """Normalise each tensor by its Frobenius norm (eq. 29): ``A / sqrt(A^mn A^mn)``.

    A tensor whose norm is not above ``tolerance`` (for ``tolerance=0``: ``A = 0``, e.g.
    fluid at rest) has no direction. It is set to NaN explicitly, without a division, and
    flagged by the boolean coordinate ``vgt_normalised`` (False there), so that it drops out
    of PDFs instead of sitting at the origin; ``vgt_normalised`` is also False where ``A``
    was NaN (non-fluid particles).

    Parameters
    ----------
    A : xarray.DataArray
        Dims ``(..., i, j)``.
    tolerance : float, default 0
        Norms ``<= tolerance`` [s-1] count as zero.

    Returns
    -------
    xarray.DataArray
        Dimensionless tensor, components in [-1, 1], with the coordinate ``vgt_normalised``.
    """
    dtype = A.dtype if A.dtype in (np.float32, np.float64) else np.float64
    if A.chunks is not None:
        A = A.chunk({"i": -1, "j": -1})
    out, ok = xr.apply_ufunc(
        _normalise_tensors, A, input_core_dims=[["i", "j"]],
        output_core_dims=[["i", "j"], []], dask="parallelized",
        output_dtypes=[dtype, bool], kwargs={"tolerance": float(tolerance)})
    out = out.transpose(*A.dims).assign_coords(vgt_normalised=ok)
    out.coords["vgt_normalised"].attrs = {
        "long_name": "VGT has a nonzero norm and could be normalised (eq. 29)",
    }
    out.name = A.name
    out.attrs = dict(A.attrs, units="1",
                     long_name="normalised velocity gradient tensor A / |A| (eq. 29)")
    return out
