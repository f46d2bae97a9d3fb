"""The first-order-consistent correction of the eq. 27 VGT (Bonet & Lok 1999; Randles &
Libersky 1996; ``docs/method.md`` §2): ``A = A_sph M^-1`` with the moment matrix ``M``, by
the solver's own operator and its one validity rule
(:func:`solver.core.operators.moment_inverse`: ``det M > 0.1 (tr M / d)^d``; docs/method.md,
"SPH operators"). See :mod:`flowstruct.gradients.vgt` for the method.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from solver.core.linalg import sym_det
from solver.core.operators import corrected_gradient, moment_inverse
from solver.core.schema import KIND_FLUID

from .vgt_loops import vgt_finite_tensor, vgt_store_tensor


@numba.njit(cache=True, inline="always")
def _moment_tuple(moment, a):
    """``moment[a]`` as the symmetric 6-tuple :func:`_correct_particle` takes (2D: the
    2x2 in the upper-left corner, zeros elsewhere)."""
    if moment.shape[1] == 2:
        return (moment[a, 0, 0], moment[a, 0, 1], 0.0, moment[a, 1, 1], 0.0, 0.0)
    return (moment[a, 0, 0], moment[a, 0, 1], moment[a, 0, 2], moment[a, 1, 1],
            moment[a, 1, 2], moment[a, 2, 2])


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
def _tensor_tuple(sph, a):
    """``sph[a]`` as a row-major 9-tuple (2D: upper-left 2x2, zeros elsewhere)."""
    if sph.shape[1] == 2:
        return (sph[a, 0, 0], sph[a, 0, 1], 0.0, sph[a, 1, 0], sph[a, 1, 1], 0.0, 0.0, 0.0,
                0.0)
    return (sph[a, 0, 0], sph[a, 0, 1], sph[a, 0, 2], sph[a, 1, 0], sph[a, 1, 1],
            sph[a, 1, 2], sph[a, 2, 0], sph[a, 2, 1], sph[a, 2, 2])


@numba.njit(cache=True, inline="always")
def _sym_norm2(s, dim):
    """``|S|_F^2`` of the symmetric 6-tuple ``s`` over its first ``dim`` axes."""
    n = s[0] * s[0] + s[3] * s[3] + 2.0 * s[1] * s[1]
    if dim == 3:
        n += s[5] * s[5] + 2.0 * (s[2] * s[2] + s[4] * s[4])
    return n


@numba.njit(cache=True, inline="always")
def _within_deprecated_limits(m, inverse, dim, settings):
    """``velocity_gradient``'s deprecated ``min_determinant`` (``|det M|`` at least it) and
    ``max_condition`` (``|M|_F |M^-1|_F`` at most it), where the caller gave them; the
    defaults (0 and infinity) pass every particle the rule passed."""
    if settings.min_determinant > 0.0 and not abs(sym_det(m, dim)) >= settings.min_determinant:
        return False
    if math.isinf(settings.max_condition):
        return True
    return math.sqrt(_sym_norm2(m, dim) * _sym_norm2(inverse, dim)) <= settings.max_condition


@numba.njit(cache=True, inline="always")
def _correct_particle(a, sph, m, settings):
    """Validity and (``settings.corrected``) the first-order correction ``A = A_sph
    M^-1`` of particle ``a``, in place in ``sph[a]``; returns whether the particle is
    valid. ``m`` is the moment matrix ``M`` as a symmetric 6-tuple.

    A particle is valid when ``sph[a]`` is finite and ``M`` passes the core's rule
    (:func:`solver.core.operators.moment_inverse`, which refuses a NaN ``M`` too), and the
    deprecated limits where given (:func:`_within_deprecated_limits`). An invalid particle
    keeps eq. 27.
    """
    dim = sph.shape[1]
    if not vgt_finite_tensor(sph, a):
        return False
    valid, inverse = moment_inverse(m, dim)
    if not valid or not _within_deprecated_limits(m, inverse, dim, settings):
        return False
    if settings.corrected:
        vgt_store_tensor(sph, a, corrected_gradient(_tensor_tuple(sph, a), inverse, dim))
    return True
