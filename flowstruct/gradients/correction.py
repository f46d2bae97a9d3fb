"""The first-order-consistent correction of the eq. 27 VGT (Bonet & Lok 1999; Randles &
Libersky 1996; ``docs/method.md`` §2): ``A = A_sph M^-1`` with the moment matrix ``M``,
and the validity test of each particle (finite sums, ``|det M|`` and the condition
number of ``M``). See :mod:`flowstruct.gradients.vgt` for the method.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from solver.core.schema import KIND_FLUID

from .vgt_loops import vgt_finite_tensor


@numba.njit(cache=True, inline="always")
def _moment_tuple(moment, a):
    """``moment[a]`` as the row-major 9-tuple :func:`_correct_particle` takes (2D: the
    2x2 in the upper-left corner, zeros elsewhere)."""
    if moment.shape[1] == 2:
        return (moment[a, 0, 0], moment[a, 0, 1], 0.0, moment[a, 1, 0], moment[a, 1, 1], 0.0,
                0.0, 0.0, 0.0)
    return (moment[a, 0, 0], moment[a, 0, 1], moment[a, 0, 2], moment[a, 1, 0],
            moment[a, 1, 1], moment[a, 1, 2], moment[a, 2, 0], moment[a, 2, 1],
            moment[a, 2, 2])


@numba.njit(cache=True, parallel=True)
def _correct(sph, moment, kind, settings):
    """:func:`_correct_particle` for every fluid particle, on sums formed elsewhere (the
    CUDA backend's): ``(A, valid)``, ``A`` a corrected copy of ``sph``."""
    n = sph.shape[0]
    result = sph.copy()
    valid = np.zeros(n, dtype=np.bool_)
    for a in numba.prange(n):
        if kind[a] == KIND_FLUID:
            valid[a] = _correct_particle(a, result, _moment_tuple(moment, a), settings)
    return result, valid


@numba.njit(cache=True, inline="always")
def _determinant(m, dim):
    """``det M`` of the row-major 9-tuple ``m`` (2D: its upper-left 2x2)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    if dim == 2:
        return m00 * m11 - m01 * m10
    return (m00 * (m11 * m22 - m12 * m21) + m01 * (m12 * m20 - m10 * m22)
            + m02 * (m10 * m21 - m11 * m20))


@numba.njit(cache=True, inline="always")
def _inverse(m, det, dim):
    """``(M^-1, |M^-1|_F^2)``: the closed-form adjugate over ``det`` (nonzero), as a
    row-major 9-tuple (2D: upper-left 2x2, zeros elsewhere)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    if dim == 2:
        i00 = m11 / det
        i01 = -m01 / det
        i10 = -m10 / det
        i11 = m00 / det
        return ((i00, i01, 0.0, i10, i11, 0.0, 0.0, 0.0, 0.0),
                i00 * i00 + i01 * i01 + i10 * i10 + i11 * i11)
    inv = ((m11 * m22 - m12 * m21) / det, (m02 * m21 - m01 * m22) / det,
           (m01 * m12 - m02 * m11) / det, (m12 * m20 - m10 * m22) / det,
           (m00 * m22 - m02 * m20) / det, (m02 * m10 - m00 * m12) / det,
           (m10 * m21 - m11 * m20) / det, (m01 * m20 - m00 * m21) / det,
           (m00 * m11 - m01 * m10) / det)
    norm_inv = inv[0] * inv[0]
    for e in range(1, 9):
        norm_inv += inv[e] * inv[e]
    return inv, norm_inv


@numba.njit(cache=True, inline="always")
def _right_multiply(sph, a, inv):
    """``sph[a] <- sph[a] M^-1`` (row ``i`` of ``A_sph M^-1`` from row ``i`` of ``A_sph``)."""
    dim = sph.shape[1]
    for i in range(dim):
        s0 = sph[a, i, 0]
        s1 = sph[a, i, 1]
        if dim == 2:
            sph[a, i, 0] = s0 * inv[0] + s1 * inv[3]
            sph[a, i, 1] = s0 * inv[1] + s1 * inv[4]
        else:
            s2 = sph[a, i, 2]
            sph[a, i, 0] = s0 * inv[0] + s1 * inv[3] + s2 * inv[6]
            sph[a, i, 1] = s0 * inv[1] + s1 * inv[4] + s2 * inv[7]
            sph[a, i, 2] = s0 * inv[2] + s1 * inv[5] + s2 * inv[8]


@numba.njit(cache=True, inline="always")
def _correct_particle(a, sph, m, settings):
    """Validity and (``settings.corrected``) the first-order correction ``A = A_sph
    M^-1`` of particle ``a``, in place in ``sph[a]``; returns whether the particle is
    valid. ``m`` is the moment matrix ``M`` as a row-major 9-tuple (2D: its upper-left 2x2).

    A particle is valid when ``sph[a]`` and ``M`` are finite, ``|det M| >=
    min_determinant`` and the Frobenius-norm condition number ``|M| |M^-1|`` (at most d
    times the 2-norm one) is at most ``max_condition``; ``M^-1`` is the closed-form
    adjugate over the determinant (2x2, 3x3). An invalid particle keeps eq. 27.
    """
    dim = sph.shape[1]
    if not vgt_finite_tensor(sph, a):
        return False
    norm_m = 0.0
    for i in range(dim):
        for j in range(dim):
            if not math.isfinite(m[3 * i + j]):
                return False
            norm_m += m[3 * i + j] * m[3 * i + j]
    det = _determinant(m, dim)
    if not (abs(det) >= settings.min_determinant):
        return False  # also before any division by a vanishing determinant
    inv, norm_inv = _inverse(m, det, dim)
    if not (math.sqrt(norm_m * norm_inv) <= settings.max_condition):
        return False
    if settings.corrected:
        _right_multiply(sph, a, inv)
    return True
