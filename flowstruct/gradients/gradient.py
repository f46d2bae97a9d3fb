"""Eq. 27 of the seed paper, the SPH velocity gradient tensor of one frame, with the
moment matrix of its correction (:mod:`flowstruct.gradients.correction`); the method is
described in :mod:`flowstruct.gradients.vgt` and ``docs/method.md`` §2.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from solver.core.kernels import pair_kernel
from solver.core.neighbours import PairBox, PairList, list_capacity, neighbours_of
from solver.core.schema import KIND_FLUID

from .correction import _correct, _correct_particle
from .search import WORKSPACE, _from_cells, _neighbours, _to_cells, _volume
from .vgt_loops import PairInputs, vgt_gradient_sums, vgt_store_nan


# -- compiled pair loops: thin shells around flowstruct.gradients.vgt_loops ------------------


class GradientSettings(NamedTuple):
    """What :func:`_gradient_sums` sums and corrects: wall neighbours or not, the
    correction's switch, and ``velocity_gradient``'s deprecated limits (infinity and 0 for
    the core's validity rule alone, :mod:`flowstruct.gradients.correction`)."""

    use_boundary: bool
    corrected: bool
    max_condition: float
    min_determinant: float
    #: The neighbour search's radius where the sums are fused with the search
    #: (:func:`_search_gradient`): the kernel support.
    radius: float = 0.0


class MovingFrame(NamedTuple):
    """A :class:`~flowstruct.gradients.vgt_loops.Frame` with the particles' velocities
    (N, d), all in cell order: what the fused search-and-gradient sweep reads."""

    position: np.ndarray
    volume: np.ndarray
    kind: np.ndarray
    velocity: np.ndarray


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
    """:func:`_gradient_sums` for the particles of one block (``pairs``: a
    :class:`flowstruct.gradients.vgt_loops.PairInputs`); NaN and not valid where not
    fluid."""
    first = np.int64(block) * _BLOCK  # prange's index is unsigned: keep the body signed
    kind = pairs.frame.kind
    for a in range(first, min(kind.shape[0], first + _BLOCK)):
        if kind[a] != KIND_FLUID:
            vgt_store_nan(sph, a)
            valid[a] = False
            continue
        m = vgt_gradient_sums(a, pairs, velocity, settings.use_boundary, sph)
        valid[a] = _correct_particle(a, sph, m, settings)


@numba.njit(cache=True, parallel=True)
def _gradient_sums(frame, velocity, neighbours, kernel, box, settings, sph, valid):
    """Eq. 27 and the moment matrix of every fluid particle (NaN otherwise; the loop body
    is :func:`flowstruct.gradients.vgt_loops.vgt_gradient_sums`), each particle then checked and
    corrected by :func:`_correct_particle` while its sums are still in registers (a
    separate pass over the arrays cost 0.08 s for 1M particles), into ``sph`` and
    ``valid``: ``sph`` is eq. 27 where the particle is not valid."""
    for block in numba.prange(_blocks(frame.position.shape[0])):
        # The record of records is made inside the loop: a parfor cannot take one in
        # ("scalar type ... given for non scalar argument"), its members it can.
        _gradient_block(block, PairInputs(frame, neighbours, kernel, box), velocity, settings,
                        sph, valid)


@numba.njit(cache=True)
def _search_gradient_block(block, pairs, cells, settings, nbr, count, sph, valid):
    """The neighbours of the fluid particles of one block (the solver's
    :func:`~solver.core.neighbours.neighbours_of`, a row of the list it builds, ``nbr`` and
    ``count``) and, while the row and the neighbours' positions are still in cache, their
    eq. 27 sums, moment matrix and correction (as :func:`_gradient_block`; ``pairs.frame``
    a :class:`MovingFrame`). Returns the most neighbours found."""
    first = np.int64(block) * _BLOCK
    frame = pairs.frame
    kind = frame.kind
    capacity = list_capacity(nbr)
    needed = 0
    for a in range(first, min(kind.shape[0], first + _BLOCK)):
        if kind[a] != KIND_FLUID:  # only fluid rows are read, by every pass of the chain
            count[a] = 0
            vgt_store_nan(sph, a)
            valid[a] = False
            continue
        found = neighbours_of(a, frame.position, kind, None, cells, settings.radius, nbr,
                              None)
        needed = max(needed, found)
        count[a] = min(found, capacity)
        m = vgt_gradient_sums(a, pairs, frame.velocity, settings.use_boundary, sph)
        valid[a] = _correct_particle(a, sph, m, settings)
    return needed


@numba.njit(cache=True, parallel=True)
def _search_gradient(frame, nbr, count, kernel, cells, settings, sph, valid):
    """The neighbour list's fluid rows (``nbr``, ``count``: to fill) and the corrected VGT
    in one sweep over the particles (:func:`_search_gradient_block`; ``frame``: a
    :class:`MovingFrame`): what :func:`_gradient_sums` computes from a list built first,
    to the bit. The written arrays stay arguments of their own (see
    :class:`~flowstruct.gradients.vgt_loops.PairInputs`). Returns the most neighbours a
    particle has: where it exceeds the list's capacity, the caller rebuilds with a longer
    list."""
    nblocks = _blocks(frame.position.shape[0])
    needed = np.zeros(nblocks, dtype=np.int64)
    for block in numba.prange(nblocks):
        pairs = PairInputs(frame, PairList(nbr, count), kernel,
                           PairBox(cells.periodic, cells.length))
        needed[block] = _search_gradient_block(block, pairs, cells, settings, nbr, count,
                                               sph, valid)
    return needed.max() if nblocks else 0


def _frame_vgt(position, velocity, density, mass, kind, *, geometry, method, include_boundary,
               max_condition, min_determinant, backend="cpu"):
    """VGT of one frame: ``(A (N, d, d), valid (N,))``. On the CPU, a frame whose
    neighbours were not searched yet gets its search and its VGT in one sweep
    (:func:`_search_gradient`), a memoised one the sums over its list
    (:func:`_gradient_sums`). With ``backend="cuda"`` the pair sums run on the GPU; the
    neighbour search and the per-particle correction stay here."""
    volume = _volume(mass, density)
    settings = GradientSettings(bool(include_boundary), method == "corrected",
                                float(max_condition), float(min_determinant))
    n, dim = np.shape(position)
    work = (WORKSPACE.take((n,), np.float64), WORKSPACE.take((n, dim), np.float64),
            WORKSPACE.take((n, dim, dim), np.float64), WORKSPACE.take((n,), np.bool_))
    cell_volume, cell_velocity, sph, valid = work

    def sweep(frame, nbr):
        _to_cells(volume, frame.order, out=cell_volume)
        _to_cells(velocity, frame.order, out=cell_velocity)
        count = np.empty(n, dtype=np.int32)
        moving = MovingFrame(frame.position, cell_volume, frame.kind, cell_velocity)
        return count, _search_gradient(moving, nbr, count, pair_kernel(frame.kernel),
                                       frame.cells,
                                       settings._replace(radius=frame.kernel.support),
                                       sph, valid)

    try:
        found, swept = _neighbours(position, kind, volume, geometry,
                                   sweep=sweep if backend == "cpu" else None)
        if not swept:
            records = found.records(_to_cells(volume, found.order, out=cell_volume))
            _to_cells(velocity, found.order, out=cell_velocity)
            sph, valid = _list_vgt(records, cell_velocity, settings, backend, work)
        return _from_cells(sph, found.inverse), _from_cells(valid, found.inverse)
    finally:
        WORKSPACE.give(*work)


def _list_vgt(records, velocity, settings, backend, work):
    """``(A, valid)`` in cell order from a list built before: on the CPU by
    :func:`_gradient_sums` into the working arrays ``work``, with ``backend="cuda"`` on
    the GPU (new arrays)."""
    frame, neighbours, kernel, box = records
    if backend == "cuda":
        from . import cuda_kernels as cuda_analysis

        sph, moment = cuda_analysis.vgt_sums(frame, velocity, neighbours, kernel, box,
                                             settings.use_boundary)
        return _correct(sph, moment, frame.kind, settings)
    sph, valid = work[2], work[3]
    _gradient_sums(frame, velocity, neighbours, kernel, box, settings, sph, valid)
    return sph, valid
