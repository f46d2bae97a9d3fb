"""Eq. 27 of the seed paper, the SPH velocity gradient tensor of one frame, with the
moment matrix of its correction (:mod:`flowstruct.gradients.correction`); the method is
described in :mod:`flowstruct.gradients.vgt` and ``docs/method.md`` §2.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from solver.core.schema import KIND_FLUID

from .correction import _correct, _correct_particle
from .search import _from_cells, _neighbours, _to_cells, _volume
from .vgt_loops import PairInputs, vgt_gradient_sums


# -- compiled pair loops: thin shells around flowstruct.gradients.vgt_loops ------------------


class GradientSettings(NamedTuple):
    """What :func:`_gradient_sums` sums and corrects: wall neighbours or not, the
    correction's switch, and ``velocity_gradient``'s deprecated limits (infinity and 0 for
    the core's validity rule alone, :mod:`flowstruct.gradients.correction`)."""

    use_boundary: bool
    corrected: bool
    max_condition: float
    min_determinant: float


#: Particles per call of a loop body's block function. The prange shells run over blocks,
#: each a plain compiled loop calling the inlined body: inlined straight into the prange
#: loop, the same body (records of arrays for arguments) ran 1.6-1.9x slower in the
#: parfor's gufunc (200k particles, one thread: smoothing 0.21 against 0.13 s).
_BLOCK = 256


@numba.njit(cache=True, inline="always")
def _blocks(n):
    return (n + _BLOCK - 1) // _BLOCK


@numba.njit(cache=True)
def _gradient_block(block, pairs, velocity, settings, sph, valid):
    """:func:`_gradient_sums` for the fluid particles of one block (``pairs``: a
    :class:`flowstruct.gradients.vgt_loops.PairInputs`)."""
    first = np.int64(block) * _BLOCK  # prange's index is unsigned: keep the body signed
    kind = pairs.frame.kind
    for a in range(first, min(kind.shape[0], first + _BLOCK)):
        if kind[a] != KIND_FLUID:
            continue
        m = vgt_gradient_sums(a, pairs, velocity, settings.use_boundary, sph)
        valid[a] = _correct_particle(a, sph, m, settings)


@numba.njit(cache=True, parallel=True)
def _gradient_sums(frame, velocity, neighbours, kernel, box, settings):
    """Eq. 27 and the moment matrix of every fluid particle (NaN otherwise; the loop body
    is :func:`flowstruct.gradients.vgt_loops.vgt_gradient_sums`), each particle then checked and
    corrected by :func:`_correct_particle` while its sums are still in registers (a
    separate pass over the arrays cost 0.08 s for 1M particles).

    Returns ``(A, valid)``: ``A`` is eq. 27 where the particle is not valid."""
    n, dim = frame.position.shape
    sph = np.full((n, dim, dim), np.nan)
    valid = np.zeros(n, dtype=np.bool_)
    for block in numba.prange(_blocks(n)):
        # The record of records is made inside the loop: a parfor cannot take one in
        # ("scalar type ... given for non scalar argument"), its members it can.
        _gradient_block(block, PairInputs(frame, neighbours, kernel, box), velocity, settings,
                        sph, valid)
    return sph, valid


def _frame_vgt(position, velocity, density, mass, kind, *, geometry, method, include_boundary,
               max_condition, min_determinant, backend="cpu"):
    """VGT of one frame: ``(A (N, d, d), valid (N,))``. With ``backend="cuda"`` the pair
    sums run on the GPU; the neighbour search and the per-particle correction stay here."""
    volume = _volume(mass, density)
    found = _neighbours(position, kind, volume, geometry)
    frame, neighbours, kernel, box = found.records(_to_cells(volume, found.order))
    velocity = _to_cells(velocity, found.order)
    settings = GradientSettings(bool(include_boundary), method == "corrected",
                                float(max_condition), float(min_determinant))
    if backend == "cuda":
        from . import cuda_kernels as cuda_analysis

        sph, moment = cuda_analysis.vgt_sums(frame, velocity, neighbours, kernel, box,
                                             bool(include_boundary))
        result, valid = _correct(sph, moment, frame.kind, settings)
    else:
        result, valid = _gradient_sums(frame, velocity, neighbours, kernel, box, settings)
    return _from_cells(result, found.inverse), _from_cells(valid, found.inverse)
