"""The per-particle loop bodies of the VGT (eq. 27 and the moment matrix), of its
smoothing (eq. 28) and of the invariants' tensor contractions, written once for the CPU and
the GPU (``docs/method.md §2-3``).

Each body is a plain Python function of one particle ``a`` registered with
:func:`solver.core.jit.sph_function`: numba compiles it for the CPU prange loops of
:mod:`flowstruct.gradients.vgt` (inlined at the IR level, as a hand-written loop body would be), and
:func:`solver.core.jit.cuda_device_functions` recompiles the same source as a CUDA device
function for the grid kernels of :mod:`flowstruct.gradients.cuda_kernels`. CPU and GPU therefore do
the same operations in the same order (bitwise equal under the CUDA simulator).

Arguments travel in small records (NamedTuples, which numba types field by field and
numba.cuda passes to kernels): :class:`Frame` (positions, volumes, kinds in cell order),
and the core's :class:`solver.core.neighbours.PairList`,
:class:`solver.core.kernels.PairKernel` and :class:`solver.core.neighbours.PairBox`, the
four together a :class:`PairInputs`. The list is always read ``index[a, m]``; the GPU gets
a Fortran-ordered copy (``m`` slowest), so that the threads of a warp, consecutive ``a``,
read consecutive words (coalesced), with the same source. The pair terms and the matrix
algebra are the solver's own (:mod:`solver.core.operators`, :mod:`solver.core.linalg`;
docs/method.md, "SPH operators").

The registry is keyed by function name, shared with the solver's primitives: every name
here starts with ``vgt_`` so it cannot replace one of them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from solver.core.jit import sph_function
from solver.core.kernels import PairKernel, kernel_shape_any, kernel_shape_dq_over_q_any
from solver.core.kernels import pair_kernel as pair_kernel  # re-exported: search.py's records
from solver.core.linalg import mat_det, mat_trace, mat_trace_of_square
from solver.core.neighbours import PairBox, PairList, minimum_image
from solver.core.operators import gradient_pair, moment_pair
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID


class Frame(NamedTuple):
    """One frame's particles in cell order: ``position`` (N, d) float64, ``volume``
    ``m/rho`` (N,) float64, ``kind`` (N,) int8."""

    position: np.ndarray
    volume: np.ndarray
    kind: np.ndarray


class PairInputs(NamedTuple):
    """The read-only records every pair loop takes, in one: the :class:`Frame`, its
    ``PairList``, ``PairKernel`` and ``PairBox`` (the arrays a loop writes stay arguments
    of their own: numba's parfor analysis mistook an array written through a record, see
    :func:`flowstruct.gradients.smoothing._smooth_block`)."""

    frame: Frame
    neighbours: PairList
    kernel: PairKernel
    box: PairBox


def _vgt_neighbour_cuda(index, a, m):
    return index[a, m]


@sph_function(inline=True, cuda=_vgt_neighbour_cuda)
def vgt_neighbour(index, a, m):
    """The ``m``-th neighbour of row ``a`` of the list ``index``, unsigned on the CPU: numba
    then indexes the neighbour's arrays with it directly, where a signed index pays for
    Python's negative indices at every access (as :func:`solver.core.neighbours.neighbour`;
    the device reads it as stored)."""
    return np.uint32(index[a, m])


@sph_function(inline=True)
def vgt_pair_arrays(pairs):
    """``(position, volume, kind, index, periodic, length, kernel_id, inv_h, support2)``:
    what a pair loop reads, taken out of its records once per particle (read from the
    records inside the loop, the sums ran ~1.7x slower, see gradient._BLOCK)."""
    frame, neighbours, kernel, box = pairs
    return (frame.position, frame.volume, frame.kind, neighbours.index, box.periodic,
            box.length, kernel.kernel_id, kernel.inv_h, kernel.support2)


@sph_function(inline=True)
def vgt_finite_tensor(tensor, a):
    """Every component of ``tensor[a]`` is finite (a NaN in any component, not only the
    first, keeps the particle out of eq. 28 and invalidates its VGT)."""
    dim = tensor.shape[1]
    for i in range(dim):
        for j in range(dim):
            if not math.isfinite(tensor[a, i, j]):
                return False
    return True


@sph_function(inline=True)
def vgt_store_tensor(out, a, t):
    """Write the row-major 9-tuple ``t`` into ``out[a]`` (2D: its upper-left 2x2)."""
    out[a, 0, 0] = t[0]
    out[a, 0, 1] = t[1]
    out[a, 1, 0] = t[3]
    out[a, 1, 1] = t[4]
    if out.shape[1] == 3:
        out[a, 0, 2] = t[2]
        out[a, 1, 2] = t[5]
        out[a, 2, 0] = t[6]
        out[a, 2, 1] = t[7]
        out[a, 2, 2] = t[8]


@sph_function(inline=True)
def vgt_store_nan(out, a):
    """Fill ``out[a]`` with NaN: the VGT of a particle that has none (not fluid)."""
    dim = out.shape[1]
    for i in range(dim):
        for j in range(dim):
            out[a, i, j] = math.nan


@sph_function(inline=True)
def vgt_store_moment(out, a, m):
    """Write the symmetric 6-tuple ``m`` (:mod:`solver.core.linalg`) into ``out[a]`` (2D:
    its upper-left 2x2)."""
    out[a, 0, 0] = m[0]
    out[a, 0, 1] = out[a, 1, 0] = m[1]
    out[a, 1, 1] = m[3]
    if out.shape[1] == 3:
        out[a, 0, 2] = out[a, 2, 0] = m[2]
        out[a, 1, 2] = out[a, 2, 1] = m[4]
        out[a, 2, 2] = m[5]


@sph_function(inline=True)
def vgt_contractions(tensor, a, zero):
    """``(tr A, tr(A A), det A)`` of ``A = tensor[a]`` (2x2 or 3x3; by
    :mod:`solver.core.linalg`): the three quantities :mod:`flowstruct.eulerian.invariants`
    forms P, Q, R and Delta from (``docs/method.md §3``). ``zero`` pads the 2D tuple, in
    the precision the sums are to be formed in (the CPU's ``tensor.dtype``: a float64
    literal would promote float32 input)."""
    d = tensor.shape[1]
    if d == 2:
        t = (tensor[a, 0, 0], tensor[a, 0, 1], zero, tensor[a, 1, 0], tensor[a, 1, 1], zero,
             zero, zero, zero)
    else:
        t = (tensor[a, 0, 0], tensor[a, 0, 1], tensor[a, 0, 2], tensor[a, 1, 0],
             tensor[a, 1, 1], tensor[a, 1, 2], tensor[a, 2, 0], tensor[a, 2, 1],
             tensor[a, 2, 2])
    return mat_trace(t, d), mat_trace_of_square(t, d), mat_det(t, d)


@sph_function(inline=True)
def vgt_gradient_sums(a, pairs, velocity, use_boundary, sph):
    """Eq. 27 ``A_a = sum_b V_b (v_b - v_a) (x) grad_a W_ab``, written to ``sph[a]``, and
    the moment matrix ``M_a = sum_b V_b x_ba (x) grad_a W_ab``, returned as a symmetric
    6-tuple, of particle ``a`` (``V_b = m_b/rho_b``): the pair terms of
    :mod:`solver.core.operators` (:func:`~solver.core.operators.gradient_pair`,
    :func:`~solver.core.operators.moment_pair`), the solver's. (Returning both as a pair
    of tuples trips numba's parfor array analysis once inlined into the prange loop:
    "Dimension mismatch".)

    The 15 sums live in registers, 2D and 3D alike; coincident particles (``r = 0``) and
    those outside the support are skipped, and wall particles unless ``use_boundary``.
    """
    (position, volume, kind, index, periodic, length, kernel_id, inv_h,
     support2) = vgt_pair_arrays(pairs)
    count = pairs.neighbours.count
    dw_over_h = pairs.kernel.dw_over_h
    dim = position.shape[1]
    three = dim == 3
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if three else 0.0
    t = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    m = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    va0 = velocity[a, 0]
    va1 = velocity[a, 1]
    va2 = velocity[a, 2] if three else 0.0
    for j in range(count[a]):
        b = vgt_neighbour(index, a, j)
        if kind[b] == KIND_BOUNDARY and not use_boundary:
            continue
        # The minimum image written out here and in vgt_smoothing_sums rather than in a
        # helper: an IR-inlined helper taking arrays, called per pair, ran 2x slower.
        d0 = minimum_image(xa0 - position[b, 0], periodic[0], length[0])
        d1 = minimum_image(xa1 - position[b, 1], periodic[1], length[1])
        d2 = 0.0
        dv2 = 0.0
        if three:
            d2 = minimum_image(xa2 - position[b, 2], periodic[2], length[2])
            dv2 = velocity[b, 2] - va2
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 >= support2 or r2 == 0.0:
            continue
        # V_b dW/dr / r = V_b dw_factor/h f'(q)/q: no division per pair.
        g = volume[b] * dw_over_h * kernel_shape_dq_over_q_any(kernel_id, math.sqrt(r2) * inv_h)
        t = gradient_pair(t, velocity[b, 0] - va0, velocity[b, 1] - va1, dv2, g * d0, g * d1,
                          g * d2, dim)
        m = moment_pair(m, g, d0, d1, d2)
    vgt_store_tensor(sph, a, t)
    return m


@sph_function(inline=True)
def vgt_usable(tensor, kind, a):
    """Whether ``tensor[a]`` takes part in eq. 28: a fluid particle's, every component
    finite (walls and tracers carry NaN, and a NaN tensor must not leak into its
    neighbours)."""
    return kind[a] == KIND_FLUID and vgt_finite_tensor(tensor, a)


@sph_function(inline=True)
def vgt_smoothing_sums(a, old, usable, pairs):
    """``(W_a / w_factor, S_a...)`` of eq. 28 for particle ``a``: the kernel sum
    ``sum_b V_b f(q_ab)`` and the nine components (row-major) of the weighted tensor sum
    ``sum_b V_b f(q_ab) old_b`` over its usable neighbours, in registers, as one flat
    10-tuple (a nested one trips numba's parfor array analysis, see
    :func:`vgt_gradient_sums`)."""
    (position, volume, _, index, periodic, length, kernel_id, inv_h,
     support2) = vgt_pair_arrays(pairs)
    count = pairs.neighbours.count
    dim = position.shape[1]
    three = dim == 3
    wsum = 0.0
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    for m in range(count[a]):
        b = vgt_neighbour(index, a, m)
        if not usable[b]:
            continue
        r2 = 0.0
        for k in range(dim):
            dk = minimum_image(position[a, k] - position[b, k], periodic[k], length[k])
            r2 += dk * dk
        if r2 >= support2:
            continue
        w = volume[b] * kernel_shape_any(kernel_id, math.sqrt(r2) * inv_h)
        wsum += w
        s00 += w * old[b, 0, 0]
        s01 += w * old[b, 0, 1]
        s10 += w * old[b, 1, 0]
        s11 += w * old[b, 1, 1]
        if three:
            s02 += w * old[b, 0, 2]
            s12 += w * old[b, 1, 2]
            s20 += w * old[b, 2, 0]
            s21 += w * old[b, 2, 1]
            s22 += w * old[b, 2, 2]
    return wsum, s00, s01, s02, s10, s11, s12, s20, s21, s22


@sph_function(inline=True)
def vgt_smooth_particle(a, old, new, usable, pairs, eps):
    """One Jacobi step of eq. 28 at particle ``a``: ``new_a = old_a + eps sum_b w_ab
    (old_b - old_a) = old_a (1 - eps W_a) + eps sum_b w_ab old_b``, ``W_a = sum_b w_ab``,
    ``w_ab = V_b W_ab``. Returns ``D_a = W_a`` (the stability bound's sum, see
    :func:`flowstruct.smooth_vgt`), NaN where the particle is left alone (copied)."""
    dim = old.shape[1]
    if not usable[a]:
        for i in range(dim):
            for j in range(dim):
                new[a, i, j] = old[a, i, j]
        return math.nan
    wsum, s00, s01, s02, s10, s11, s12, s20, s21, s22 = vgt_smoothing_sums(a, old, usable,
                                                                           pairs)
    w_factor = pairs.kernel.w_factor
    c = eps * w_factor
    keep = 1.0 - c * wsum
    new[a, 0, 0] = keep * old[a, 0, 0] + c * s00
    new[a, 0, 1] = keep * old[a, 0, 1] + c * s01
    new[a, 1, 0] = keep * old[a, 1, 0] + c * s10
    new[a, 1, 1] = keep * old[a, 1, 1] + c * s11
    if dim == 3:
        new[a, 0, 2] = keep * old[a, 0, 2] + c * s02
        new[a, 1, 2] = keep * old[a, 1, 2] + c * s12
        new[a, 2, 0] = keep * old[a, 2, 0] + c * s20
        new[a, 2, 1] = keep * old[a, 2, 1] + c * s21
        new[a, 2, 2] = keep * old[a, 2, 2] + c * s22
    return w_factor * wsum
