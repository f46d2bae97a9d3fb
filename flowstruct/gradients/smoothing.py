"""The VGT smoothing of eq. 28 on one frame, Jacobi style, and its stability bound (see
:func:`flowstruct.smooth_vgt` and ``docs/method.md`` §2). The pair loops take the core's
records (:class:`solver.core.neighbours.PairList`, :class:`~solver.core.neighbours.PairBox`,
:class:`solver.core.kernels.PairKernel`) in a :class:`~flowstruct.gradients.vgt_loops.PairInputs`.
"""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np

from .gradient import _BLOCK, _blocks
from .search import WORKSPACE, _from_cells, _neighbours, _to_cells, _volume
from .vgt_loops import PairInputs, vgt_smooth_particle, vgt_usable


@numba.njit(cache=True)
def _usable_block(block, tensor, kind, usable):
    """Which tensors of one block take part in eq. 28 (as a block for the reason of
    ``_BLOCK``: inlined into the prange loop it cost 0.1 s per 1M particles)."""
    first = np.int64(block) * _BLOCK
    for a in range(first, min(tensor.shape[0], first + _BLOCK)):
        usable[a] = vgt_usable(tensor, kind, a)


@numba.njit(cache=True)
def _smooth_block(block, old, new, usable, pairs, eps, weights):
    """One Jacobi step of eq. 28 for the particles of one block (see ``_BLOCK``;
    ``pairs``: a :class:`flowstruct.gradients.vgt_loops.PairInputs`). The iterates and outputs stay
    separate arrays, since an array written through a record confused the parfor's
    analysis (garbage results)."""
    first = np.int64(block) * _BLOCK  # prange's index is unsigned: keep the body signed
    for a in range(first, min(old.shape[0], first + _BLOCK)):
        weights[a] = vgt_smooth_particle(a, old, new, usable, pairs, eps)


@numba.njit(cache=True, parallel=True)
def _smooth(tensor, frame, neighbours, kernel, box, eps, iterations, work):
    """Eq. 28, Jacobi style: every particle is updated from the previous iterate (the
    loop body is :func:`flowstruct.gradients.vgt_loops.vgt_smooth_particle`; which tensors take
    part, a fluid particle's with every component finite, is decided once per particle and
    iteration, not once per pair).

    ``tensor`` (cell order) is overwritten from the second iteration on; ``work`` holds the
    working arrays ``(spare, D, scratch, usable)`` (shapes of ``tensor``, ``(N,)``,
    ``(N,)`` and ``(N,)`` bool), the iterates alternating between ``tensor`` and
    ``spare``.

    Returns ``(smoothed, D)``, both arrays of ``work`` or ``tensor``: ``D_a = w_factor W_a
    = sum_{b != a} m_b/rho_b W_ab`` from the first iteration, the stability bound's sums
    (see :func:`smooth_vgt`), computed on the way rather than in a pass of their own (a
    third of the smoothing's time); NaN where eq. 28 leaves the particle alone, and
    everywhere for ``iterations = 0``.
    """
    spare, weights, scratch, usable = work
    n = tensor.shape[0]
    weights[:] = np.nan
    old = tensor
    new = spare
    for it in range(iterations):
        for block in numba.prange(_blocks(n)):
            _usable_block(block, old, frame.kind, usable)
        # D_a from the first iteration only; later ones write theirs into a scratch array.
        record = weights if it == 0 else scratch
        for block in numba.prange(_blocks(n)):
            _smooth_block(block, old, new, usable, PairInputs(frame, neighbours, kernel, box),
                          eps, record)  # made in the loop, see _gradient_sums
        old, new = new, old
    return old, weights


def _frame_smooth(tensor, position, density, mass, kind, *, geometry, eps, iterations,
                  warn_here=False, backend="cpu"):
    """Eq. 28 on one frame: ``(smoothed tensor, 1 / max_a D_a)`` (see :func:`smooth_vgt`).
    With ``backend="cuda"`` the kernel sums and the iterations run on the GPU. The frame's
    arrays in cell order are :data:`~flowstruct.gradients.search.WORKSPACE` arrays."""
    volume = _volume(mass, density)
    n = volume.shape[0]
    shape = (n,) + np.shape(tensor)[1:]
    work = (WORKSPACE.take((n,), np.float64), WORKSPACE.take(shape, np.float64),
            WORKSPACE.take(shape, np.float64), WORKSPACE.take((n,), np.float64),
            WORKSPACE.take((n,), np.float64), WORKSPACE.take((n,), np.bool_))
    try:
        found, _ = _neighbours(position, kind, volume, geometry)
        records = found.records(_to_cells(volume, found.order, out=work[0]))
        tensor = _to_cells(tensor, found.order, out=work[1])
        if backend == "cuda":
            from . import cuda_kernels as cuda_analysis

            out, weights = cuda_analysis.smooth(tensor, *records, float(eps), int(iterations))
        else:
            out, weights = _smooth(tensor, *records, float(eps), int(iterations), work[2:])
        top = np.nanmax(weights) if np.isfinite(weights).any() else 0.0
        bound = 1.0 / top if top > 0 else math.inf
        if warn_here and iterations > 0:
            _warn_unstable(eps, bound, geometry["dimension"])
        return _from_cells(out, found.inverse), bound
    finally:
        WORKSPACE.give(*work)


#: The stable limit of eq. 28 on a periodic square/cubic lattice (Wendland C2, default
#: h/dx): the analytic ``2 / max_k S(k)`` of the lattice's highest mode (the checkerboard,
#: k = pi/dx along every axis), 2.054 (2D) and 2.025 (3D); 50 iterations of a checkerboard
#: shrink at 0.98 and grow at 1.02 times it (tests/flowstruct_tests/test_vgt_extremes.py).
LATTICE_STABLE_EPS_A = {2: 2.05, 3: 2.03}


def _warn_unstable(eps, bound, dimension):
    """Warn when ``eps_A > 1/max_a D_a`` (``bound``); say so when it is certainly unstable
    (``eps_A > 2/max_a D_a``, see :func:`smooth_vgt`)."""
    if eps > bound:
        certain = eps > 2.0 * bound
        warnings.warn(
            f"smooth_vgt: eps_A={eps:g} exceeds 1/max_a D_a = {bound:.4g} for these particles "
            f"(D_a = sum_(b!=a) m_b/rho_b W_ab), the limit below which eq. 28 is a convex "
            f"average and cannot amplify anything; "
            + (f"it also exceeds 2/max_a D_a = {2 * bound:.4g}, so repeated iterations blow up"
               if certain else
               f"repeated iterations blow up somewhere in ({bound:.4g}, {2 * bound:.4g}] "
               f"(on a regular {dimension}D lattice above eps_A ~ "
               f"{LATTICE_STABLE_EPS_A[dimension]})"),
            UserWarning, stacklevel=3)
