"""Invariants of the velocity gradient tensor and the discriminant Delta (section II-B).

The eigenvalues ``l`` of ``A`` solve the characteristic equations

* 3D (eq. 4): ``l^3 + P l^2 + Q l + R = 0``, so that ``P``, ``Q``, ``R`` are the
  coefficients of ``np.poly(eigenvalues)``: ``P = -tr A``, ``Q = (P^2 - tr(A A)) / 2``,
  ``R = -det A`` (eqs. 17-19);
* 2D (eq. 3): ``l^2 + P l + Q = 0``: ``P = -tr A``, ``Q = det A``.

Sign conventions: ``P`` is minus the trace (the divergence), so ``P > 0`` is a compressing
(converging) flow; ``Delta > 0`` in 3D means a complex pair (focus), but in 2D a complex pair
is ``Delta < 0`` (see :func:`invariants`).

The invariants are formed in one compiled pass over the tensors, applied with
``xr.apply_ufunc(..., dask="parallelized")``: it works unchanged on numpy- and dask-backed
tensors (chunk by chunk, lazily) and keeps the other coordinates (e.g. ``vgt_valid``).
"""

from __future__ import annotations

import numba
import numpy as np
import xarray as xr

from ..gradients.vgt_loops import vgt_contractions
from ..api import public


@numba.njit(cache=True, inline="always")
def _from_contractions(trace, trace_square, det, dim, compressible, like):
    """``(P, Q, R, Delta)`` from ``tr A``, ``tr(A A)`` and ``det A`` (the formulas of
    :func:`invariants`; ``R`` is NaN in 2D), in the precision of the array ``like`` (its
    constants are made in that type: a float64 literal would promote float32 input).
    Shared by the CPU pass and the CUDA path, whose device kernel forms the contractions."""
    f = like.dtype.type
    P = -trace if compressible else f(0.0)
    if dim == 2:
        Q = det
        return P, Q, f(np.nan), P * P - f(4.0) * Q
    R = -det
    if compressible:
        Q = f(0.5) * (P * P - trace_square)
        delta = ((Q / f(3.0) - P * P / f(9.0)) ** 3
                 + (P * Q / f(6.0) - P ** 3 / f(27.0) - R / f(2.0)) ** 2)
    else:
        Q = f(-0.5) * trace_square
        delta = (Q / f(3.0)) ** 3 + (R / f(2.0)) ** 2
    return P, Q, R, delta


@numba.njit(cache=True, parallel=True)
def _invariant_fields(tensor, compressible):
    """P, Q, R and Delta of every ``(d, d)`` tensor of an ``(N, d, d)`` array, in one pass
    (xarray arithmetic on the nine components took 0.27 s for 1M tensors; this, ~0.02 s).
    The contractions are :func:`flowstruct.gradients.vgt_loops.vgt_contractions`, which the CUDA
    kernel (flowstruct.gradients.cuda_kernels.invariant_inputs) calls too."""
    n, dim = tensor.shape[0], tensor.shape[1]
    out = np.empty((4, n), dtype=tensor.dtype)
    zero = tensor.dtype.type(0.0)
    for a in numba.prange(n):
        t, t2, det = vgt_contractions(tensor, a, zero)
        out[0, a], out[1, a], out[2, a], out[3, a] = _from_contractions(t, t2, det, dim,
                                                                        compressible, out)
    return out


@numba.njit(cache=True, parallel=True)
def _invariants_from_contractions(trace, trace_square, det, dim, compressible):
    """:func:`_invariant_fields` from contractions formed elsewhere (on the GPU)."""
    n = trace.size
    out = np.empty((4, n), dtype=trace.dtype)
    for a in numba.prange(n):
        out[0, a], out[1, a], out[2, a], out[3, a] = _from_contractions(
            trace[a], trace_square[a], det[a], dim, compressible, out)
    return out


def _fields(values, compressible, backend):
    """``(P, Q, R, Delta)`` arrays of shape ``values.shape[:-2]`` (numpy in, numpy out)."""
    d = values.shape[-1]
    dtype = values.dtype if values.dtype in (np.float32, np.float64) else np.float64
    flat = np.ascontiguousarray(np.reshape(values, (-1, d, d)), dtype=dtype)
    if backend == "cuda":
        from flowstruct.gradients import cuda_kernels as cuda_analysis

        trace, trace_square, det = cuda_analysis.tensor_invariant_inputs(flat)
        out = _invariants_from_contractions(trace, trace_square, det, d, bool(compressible))
    else:
        out = _invariant_fields(flat, bool(compressible))
    return tuple(np.reshape(x, values.shape[:-2]) for x in out)


def _named(da, name, long_name, units):
    da = da.rename(name)
    da.attrs = {"long_name": long_name, "units": units}
    return da


@public(accessor="tensor", fields=("P", "Q", "R", "Delta"))
def invariants(A, compressible=True, backend="cpu"):
    """The invariants P, Q (and R in 3D) of a VGT and the discriminant Delta.

    3D, ``compressible=True`` (eqs. 17-20)::

        P = -tr A,  Q = (P^2 - tr(A A)) / 2,  R = -det A,
        Delta = (Q/3 - P^2/9)^3 + (P Q/6 - P^3/27 - R/2)^2.

    ``Delta > 0``: one real eigenvalue and a complex pair (focus, rotation dominated);
    ``Delta < 0``: three real eigenvalues (node or saddle, strain dominated). ``108 Delta``
    is the usual discriminant ``27 R^2 + (4 P^3 - 18 P Q) R + 4 Q^3 - P^2 Q^2`` of the
    cubic (eq. 4).

    3D, ``compressible=False`` (the incompressible forms, eq. 14): ``P = 0``,
    ``Q = -tr(A A)/2``, ``R = -det A``, ``Delta = (Q/3)^3 + (R/2)^2``: exact when
    ``tr A = 0``, otherwise the trace is ignored (as the paper's incompressible analysis
    does).

    2D (eqs. 3 and 8): ``P = -tr A``, ``Q = det A``, ``Delta = P^2 - 4 Q`` (with
    ``compressible=False``: ``P = 0``, ``Delta = -4 Q``). **Sign:** the eigenvalues are a
    complex pair (focus, rotation) where ``Delta < 0`` and real where ``Delta > 0``; the
    paper's sentence (9) says the opposite, which contradicts its own eq. (8) (docs/method.md
    §3). Solid rotation ``[[0, -w], [w, 0]]`` has ``P = 0``, ``Q = w^2``,
    ``Delta = -4 w^2 < 0``.

    Parameters
    ----------
    A : xarray.DataArray
        Tensors with dims ``(..., i, j)``, ``i`` and ``j`` of size 2 or 3 (e.g. from
        :func:`flowstruct.velocity_gradient`, raw or normalised).
    compressible : bool, default True
    backend : {"cpu", "cuda"}, default "cpu"
        ``"cuda"`` forms the tensor contractions (``tr A``, ``tr(A A)``, ``det A``) on the GPU
        (one kernel per chunk of tensors); the formulas above are then evaluated on the
        host by the same compiled function as the CPU pass's. Raises ``RuntimeError`` at
        once without a GPU.

    Returns
    -------
    xarray.Dataset
        ``P``, ``Q``, ``R`` (3D only) and ``Delta`` with the other dims of ``A``; units
        follow ``A``'s (``s-1``: P in s-1, Q in s-2, R in s-3, Delta in s-6 in 3D, s-2 in
        2D; dimensionless for a normalised tensor). Attribute ``dimension``.
    """
    d = A.sizes["i"]
    if d not in (2, 3) or A.sizes["j"] != d:
        raise ValueError(f"A must have dims i, j of equal size 2 or 3, got {dict(A.sizes)}")
    if backend not in ("cpu", "cuda"):
        raise ValueError(f"backend must be 'cpu' or 'cuda', got {backend!r}")
    if backend == "cuda":
        from solver.core.cuda_target import require_cuda

        require_cuda()
    if A.chunks is not None:
        A = A.chunk({"i": -1, "j": -1})
    P, Q, R, delta = xr.apply_ufunc(
        _fields, A, input_core_dims=[["i", "j"]], output_core_dims=[[], [], [], []],
        dask="parallelized",
        output_dtypes=[A.dtype if A.dtype in (np.float32, np.float64) else np.float64] * 4,
        kwargs={"compressible": compressible, "backend": backend})
    unit = A.attrs.get("units", "s-1")
    per_second = unit == "s-1"

    def units(power):
        if not per_second:
            return "1" if unit == "1" else f"({unit})^{power}"
        return f"s-{power}"

    if d == 2:
        out = {
            "P": _named(P, "P", "first invariant of the VGT, P = -tr A (eq. 3)", units(1)),
            "Q": _named(Q, "Q", "second invariant of the VGT, Q = det A (eq. 3)", units(2)),
            "Delta": _named(delta, "Delta",
                            "discriminant P^2 - 4 Q (eq. 8): complex eigenvalues where < 0",
                            units(2)),
        }
    else:
        if compressible:
            q_text, d_text = "(P^2 - tr(A A))/2 (eq. 18)", "eq. 20"
        else:
            q_text, d_text = "-tr(A A)/2 (eq. 14)", "eq. 14"
        out = {
            "P": _named(P, "P", "first invariant of the VGT, P = -tr A (eq. 17)"
                        + ("" if compressible else ", set to 0 (incompressible)"), units(1)),
            "Q": _named(Q, "Q", f"second invariant of the VGT, Q = {q_text}", units(2)),
            "R": _named(R, "R", "third invariant of the VGT, R = -det A (eq. 19)", units(3)),
            "Delta": _named(delta, "Delta",
                            f"discriminant of the characteristic cubic ({d_text}): "
                            "complex eigenvalues where > 0", units(6)),
        }
    return xr.Dataset(out, attrs={"dimension": d, "compressible": int(bool(compressible))})
