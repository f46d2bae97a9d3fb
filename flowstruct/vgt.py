"""The velocity gradient tensor (VGT) of SPH particles, its smoothing and normalisation.

``A^ij = d v^i / d x^j`` (eq. 1 of the seed paper) is estimated at every fluid particle
from its neighbours, with the solver's own kernels (:mod:`solver.core.kernels`) and
neighbour list (:func:`solver.core.neighbours.build_neighbour_list`): the analysis sees
exactly the interpolation the solver used, and there is one implementation of both.

Two estimates (``method``):

``"sph"``
    Eq. 27 exactly: ``A_a^ij = sum_b m_b/rho_b (v_b - v_a)^i d_j W_ab``, with
    ``d_j W_ab = dW_ab/dx_a^j`` the plain kernel gradient. Zeroth-order consistent only: on a
    regular lattice a linear field's gradient comes out scaled by the lattice moment (a few
    per cent low for Wendland C2, see ``solver.core.kernels.lattice_gradient_moment``; the
    solver divides its own pressure gradients by that moment, eq. 27 here does not), and
    near free surfaces and walls, where the kernel is truncated, much worse.
``"corrected"`` (default)
    First-order consistent kernel-gradient correction (Bonet & Lok 1999; Randles &
    Libersky 1996): with the moment matrix
    ``M_a^kj = sum_b m_b/rho_b (x_b - x_a)^k d_j W_ab``, eq. 27 applied to a linear field
    ``v = v0 + G x`` gives exactly ``A_sph = G M`` (whatever the particle arrangement), so
    ``A = A_sph M^-1`` recovers ``G`` to round-off. ``M`` is the identity in the continuum;
    where it is ill-conditioned (too few or one-sided neighbours: Frobenius-norm condition number above
    ``max_condition`` or ``|det M|`` below ``min_determinant``) the particle falls back to
    eq. 27 and is flagged.

The result is a :class:`xarray.DataArray` named ``velocity_gradient`` with dims
``(..., particle, i, j)`` (``i``: velocity component, ``j``: derivative direction, both
labelled like ``space``) and a boolean coordinate ``vgt_valid`` on ``(..., particle)``:
True where the particle is a fluid particle whose correction matrix was well conditioned.
A coordinate (rather than a second variable of a Dataset) travels with the tensor through
xarray arithmetic, selection, :func:`smooth_vgt`, :func:`normalise_vgt` and
:func:`flowstruct.invariants`, so the flag cannot get separated from the values it
qualifies. With ``method="sph"`` the flag reports the same neighbourhood test (the values
are eq. 27 everywhere).

Boundary (wall) particles are neighbours by default (``include_boundary=True``): they
carry the wall's no-slip velocity (zero for the solver's fixed walls), so a fluid particle
next to a wall sees the velocity drop to the wall, as the solver's own viscous and XSPH
sums do; without them the kernel is truncated at the wall and the near-wall gradient is
a one-sided estimate that misses the wall's shear. The VGT is computed for fluid
particles only (kind 0); boundary particles, tracers and particles absent from a frame
(NaN position) get NaN.

Degenerate input, decided here and tested in tests/test_vgt_extremes.py:

* A particle with no neighbours (isolated) gets ``A = 0`` from eq. 27 and, its moment
  matrix being zero, ``vgt_valid = False`` with either method (never a division by zero);
  :func:`normalise_vgt` then flags it too. Coincident particles (same position) skip each
  other in the gradient sums (``x_ab = 0`` has no direction and ``grad W`` vanishes there),
  so they get finite values (at each of the pair, what it would get without its twin).
* A NaN velocity (finite position and volume: a corrupt value, not an absent particle)
  makes the VGT NaN, with ``vgt_valid = False``, at that particle and at every fluid
  particle within its kernel support (their sums include ``v_b - v_a``), and nowhere
  else; :func:`smooth_vgt` skips NaN tensors, so smoothing does not spread it further.
  It is deliberately not treated as absent: silently dropping the particle would change
  its neighbours' estimates without a trace, whereas the NaN neighbourhood shows where the
  data are bad.
* Scale: ``A`` is invariant under ``x -> s x, v -> s v`` (and scales as ``s_v / s_x``)
  up to round-off, for ``s`` from 1e-6 to 1e6: the kernel works in ``q = r/h`` and the
  conditioning test on the dimensionless ``M``.
* Inputs of any float type are computed in float64.
"""

from __future__ import annotations

import collections
import hashlib
import math
import sys
import warnings

import numba
import numpy as np
import xarray as xr

from solver.core import schema
from solver.core.kernels import KernelConstants, kernel_shape, kernel_shape_dq_over_q
from solver.core.neighbours import build_cells, make_grid, minimum_image, neighbour_list

from .periodic import periodic_box

#: Kind code given to particles absent from a frame, so that no particle lists them as a
#: neighbour: the tracer code, which ``build_neighbour_list`` never lists (kind 3, the
#: solver's inlet fluid, is listed as a neighbour of the fluid).
_ABSENT = schema.KIND_TRACER

METHODS = ("corrected", "sph")

#: Where the pair loops run: "cpu" (numba, default) or "cuda" (numba.cuda, the same
#: per-pair kernel maths compiled for the GPU; see flowstruct.cuda_kernels).
BACKENDS = ("cpu", "cuda")


def _check_backend(backend):
    """Refuse an unknown backend, and "cuda" at once where no GPU can run it."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "cuda":
        from solver.core.cuda_target import require_cuda

        require_cuda()


# -- the per-frame geometry ----------------------------------------------------------------


def _geometry(attrs, dimension):
    """Kernel and periodic-domain parameters of a history, from its attributes."""
    for key in ("smoothing_length", "kernel"):
        if key not in attrs:
            raise ValueError(f"the Dataset needs the attribute {key!r} (see data_schema.md)")
    box = periodic_box(attrs, dimension)
    return {
        "kernel": str(attrs["kernel"]),
        "h": float(attrs["smoothing_length"]),
        "dimension": int(dimension),
        "periodic": box.periodic,
        "lower": box.lower,
        "upper": box.upper,
    }


#: The last few neighbour lists, keyed by a digest of the frame: velocity_gradient and then
#: smooth_vgt on the same frame (the paper's chain) search the neighbours once.
_NEIGHBOUR_CACHE: collections.OrderedDict = collections.OrderedDict()
_NEIGHBOUR_CACHE_SIZE = 2

#: List arrays of frames evicted from the cache that no caller still holds, for the next
#: frame's search to fill instead of allocating: first touching the fresh 0.4 GB of a
#: 1M-particle list costs 0.05-0.6 s (page faults), a fifth of the chain or more.
_SPARE_LISTS: list = []


def _neighbours(position, kind, volume, geometry):
    """The solver's neighbour list for one frame (kernel support radius, no skin).

    Returns ``(position, kind, nbr, count, grid, kernel, order, inverse)``: ``position``
    (float64, wrapped into the period on periodic axes) and ``kind`` (``_ABSENT`` for
    particles absent from the frame: NaN position or volume ``m/rho``, so that they are
    nobody's neighbour) are in cell order, ``position[i]`` being particle ``order[i]``; the
    list indexes that order. Callers permute their per-particle inputs with ``order`` and
    their results back with the inverse permutation (``inverse[order[i]] = i``; see
    :func:`_to_cells`, :func:`_from_cells`). The result is memoised on the frame's content
    (a BLAKE2 digest of the positions, kinds and absent mask, plus the geometry): hashing
    costs ~5% of a search. The returned arrays are shared with the cache and must not be
    modified.
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    kind = np.ascontiguousarray(kind, dtype=np.int8)
    absent = ~np.all(np.isfinite(position), axis=1) | ~np.isfinite(volume)
    digest = hashlib.blake2b(digest_size=16)
    for arr in (position, kind, absent):
        digest.update(memoryview(arr).cast("B"))  # no copy of the frame
    key = (digest.hexdigest(), geometry["kernel"], geometry["h"], geometry["dimension"],
           geometry["periodic"].tobytes(),
           None if geometry["lower"] is None else geometry["lower"].tobytes(),
           None if geometry["upper"] is None else geometry["upper"].tobytes())
    if key in _NEIGHBOUR_CACHE:
        _NEIGHBOUR_CACHE.move_to_end(key)
        return _NEIGHBOUR_CACHE[key]
    result = _search(position.copy(), kind.copy(), absent, geometry)
    _NEIGHBOUR_CACHE[key] = result
    while len(_NEIGHBOUR_CACHE) > _NEIGHBOUR_CACHE_SIZE:
        _, evicted = _NEIGHBOUR_CACHE.popitem(last=False)
        nbr = evicted[2]
        del evicted
        # Held only here (and by getrefcount's argument): no caller, in any thread, can
        # still read it, and none can get it again. Otherwise it is left to them.
        if sys.getrefcount(nbr) == 2:
            _SPARE_LISTS[:] = [nbr]
        del nbr
    return result


def _spare_list(shape):
    """A recycled list array of ``shape`` (see ``_SPARE_LISTS``), or None."""
    try:
        spare = _SPARE_LISTS.pop()
    except IndexError:
        return None
    return spare if spare.shape == shape else None


def _to_cells(array, order, dtype=np.float64):
    """A per-particle input in the cell order of :func:`_neighbours`: ``array[order]``, as a
    new C-contiguous ``dtype`` array."""
    array = np.asarray(array, dtype=dtype)
    rows = array.reshape(array.shape[0], -1)
    out = np.empty((order.size, rows.shape[1]), dtype=array.dtype)
    _gather_rows(rows, order, out)
    return out.reshape((order.size,) + array.shape[1:])


def _from_cells(array, inverse):
    """A per-particle result in cell order, back in the caller's particle order:
    ``array[inverse]``, a gather (scattered writes, ``out[order] = array``, took 1.5-2x
    longer)."""
    return _to_cells(array, inverse, array.dtype)


@numba.njit(cache=True, parallel=True)
def _gather_rows(source, order, out):
    """``out = source[order]`` for (N, k) arrays, in parallel: numpy's fancy indexing of rows
    takes 4-6x longer (1M x 3 float64: 55 against ~10 ms), and a frame is permuted into
    cell order and back several times in the chain."""
    for i in numba.prange(order.size):
        for k in range(source.shape[1]):
            out[i, k] = source[order[i], k]


@numba.njit(cache=True)
def _inverse_permutation(order):
    inverse = np.empty_like(order)
    for i in range(order.size):
        inverse[order[i]] = i
    return inverse


def _search(position, kind, absent, geometry):
    """The uncached body of :func:`_neighbours`."""
    k = KernelConstants(geometry["kernel"], geometry["h"], geometry["dimension"])
    kind[absent] = _ABSENT
    periodic = geometry["periodic"]
    present = position[~absent] if absent.any() else position
    dim = geometry["dimension"]
    if present.size:
        lo, hi = present.min(axis=0), present.max(axis=0)
    if geometry["lower"] is not None:
        lower = geometry["lower"].copy()
        upper = geometry["upper"].copy()
    elif present.size:
        lower, upper = lo, hi
    else:
        lower, upper = np.zeros(dim), np.ones(dim)
    # Non-periodic axes: the grid must cover every particle (a particle clamped into an
    # edge cell from far outside would miss neighbours), so take the union with the data.
    if present.size:
        lower = np.where(periodic, lower, np.minimum(lower, lo))
        upper = np.where(periodic, upper, np.maximum(upper, hi))
    upper = np.where(upper > lower, upper, lower + k.support)
    position[absent] = lower  # anywhere inside the grid; they take part in nothing
    # Periodic axes: the cell search assumes positions inside the period.
    length = upper - lower
    if periodic.any():
        position = np.where(periodic, lower + np.mod(position - lower, length), position)
    grid = make_grid(lower, upper, periodic, k.support)
    # Work in cell order: a solver history is stored by particle id, which scatters in
    # space as the flow evolves, and gathers from scattered neighbours are what the pair
    # loops wait on (measured: smoothing 7x, the VGT 2.3x slower on shuffled particles).
    _, order, _ = build_cells(position, grid)
    position = _to_cells(position, order)
    kind = _to_cells(kind, order, np.int8)
    # Start the list at ~1.6x the typical neighbour count (it grows if a particle has
    # more): an oversized list costs memory traffic, 0.6 GB for 1M particles at 160.
    capacity = 48 if dim == 2 else 96
    shape = (position.shape[0], capacity + 1)
    # numpy memory (huge pages where the system allows): every row is filled, and first
    # touching it costs fewer page faults than numba's (measured 0.09 s for 1M particles).
    out = _spare_list(shape)
    if out is None:
        out = np.empty(shape, dtype=np.int32)
    _, _, _, nbr, count, _ = neighbour_list(position, kind, grid, k.support, capacity, out=out)
    return position, kind, nbr, count, grid, k, order, _inverse_permutation(order)


# -- compiled pair loops -------------------------------------------------------------------


@numba.njit(cache=True, parallel=True)
def _gradient_sums(position, velocity, volume, kind, nbr, count, periodic, length, kernel_id,
                   h, dw_factor, use_boundary, corrected, max_condition, min_determinant):
    """Eq. 27 ``A_a = sum_b V_b (v_b - v_a) (x) grad_a W_ab`` and the moment matrix
    ``M_a = sum_b V_b (x_b - x_a) (x) grad_a W_ab`` of every fluid particle (NaN otherwise),
    ``V_b = m_b / rho_b``, each particle then checked and (``corrected``) corrected by
    :func:`_correct_particle` while its sums are still in cache (a separate pass over the
    arrays cost 0.08 s for 1M particles). In 3D the sums are accumulated in registers and
    written once per particle (:func:`_gradient_sums_3d`); in 2D they go straight into the
    outputs. A small array allocated per particle inside the parallel loop cost a third of
    the time.

    Returns ``(A, valid)``: ``A`` is eq. 27 where the particle is not valid."""
    n, dim = position.shape
    sph = np.full((n, dim, dim), np.nan)
    # 3D keeps each particle's moment matrix in registers; 2D sums into this array.
    moment = np.full((n if dim == 2 else 0, dim, dim), np.nan)
    valid = np.zeros(n, dtype=np.bool_)
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    dw_over_h = dw_factor * inv_h
    for a in numba.prange(n):
        if kind[a] != 0:
            continue
        if dim == 3:
            m = _gradient_sums_3d(a, position, velocity, volume, kind, nbr, count, periodic,
                                  length, kernel_id, inv_h, support2, dw_over_h,
                                  use_boundary, sph)
            valid[a] = _correct_particle(a, sph, m, corrected, max_condition,
                                         min_determinant)
            continue
        for i in range(dim):
            for j in range(dim):
                sph[a, i, j] = 0.0
                moment[a, i, j] = 0.0
        for m in range(count[a]):
            b = nbr[a, m]
            if kind[b] == 1 and not use_boundary:
                continue
            d0 = minimum_image(position[a, 0] - position[b, 0], periodic[0], length[0])
            d1 = minimum_image(position[a, 1] - position[b, 1], periodic[1], length[1])
            d2 = 0.0
            if dim == 3:
                d2 = minimum_image(position[a, 2] - position[b, 2], periodic[2], length[2])
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 >= support2 or r2 == 0.0:
                continue  # outside the support, or coincident (zero gradient anyway)
            # grad_a W_ab = dW/dr (x_a - x_b) / r = dw_factor/h f'(q)/q (x_a - x_b), no
            # division per pair; weight it by the neighbour's volume.
            g = volume[b] * dw_over_h * kernel_shape_dq_over_q(kernel_id,
                                                                math.sqrt(r2) * inv_h)
            d = (d0, d1, d2)
            for i in range(dim):
                dv = velocity[b, i] - velocity[a, i]
                di = d[i]
                for j in range(dim):
                    gj = g * d[j]
                    sph[a, i, j] += dv * gj
                    moment[a, i, j] -= di * gj
        valid[a] = _correct_particle(a, sph, _moment_tuple(moment, a), corrected,
                                     max_condition, min_determinant)
    return sph, valid


@numba.njit(cache=True, inline="always")
def _gradient_sums_3d(a, position, velocity, volume, kind, nbr, count, periodic, length,
                      kernel_id, inv_h, support2, dw_over_h, use_boundary, sph):
    """:func:`_gradient_sums` of particle ``a`` in 3D, its 18 sums in registers (the same
    operations in the same order as the general loop, so the same numbers): eq. 27 is
    written to ``sph[a]``, the moment matrix returned as a row-major 9-tuple."""
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
    xa0, xa1, xa2 = position[a, 0], position[a, 1], position[a, 2]
    va0, va1, va2 = velocity[a, 0], velocity[a, 1], velocity[a, 2]
    for m in range(count[a]):
        b = nbr[a, m]
        if kind[b] == 1 and not use_boundary:
            continue
        d0 = minimum_image(xa0 - position[b, 0], periodic[0], length[0])
        d1 = minimum_image(xa1 - position[b, 1], periodic[1], length[1])
        d2 = minimum_image(xa2 - position[b, 2], periodic[2], length[2])
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 >= support2 or r2 == 0.0:
            continue
        g = volume[b] * dw_over_h * kernel_shape_dq_over_q(kernel_id, math.sqrt(r2) * inv_h)
        g0, g1, g2 = g * d0, g * d1, g * d2
        dv0, dv1, dv2 = velocity[b, 0] - va0, velocity[b, 1] - va1, velocity[b, 2] - va2
        s00 += dv0 * g0
        s01 += dv0 * g1
        s02 += dv0 * g2
        s10 += dv1 * g0
        s11 += dv1 * g1
        s12 += dv1 * g2
        s20 += dv2 * g0
        s21 += dv2 * g1
        s22 += dv2 * g2
        m00 -= d0 * g0
        m01 -= d0 * g1
        m02 -= d0 * g2
        m10 -= d1 * g0
        m11 -= d1 * g1
        m12 -= d1 * g2
        m20 -= d2 * g0
        m21 -= d2 * g1
        m22 -= d2 * g2
    sph[a, 0, 0], sph[a, 0, 1], sph[a, 0, 2] = s00, s01, s02
    sph[a, 1, 0], sph[a, 1, 1], sph[a, 1, 2] = s10, s11, s12
    sph[a, 2, 0], sph[a, 2, 1], sph[a, 2, 2] = s20, s21, s22
    return (m00, m01, m02, m10, m11, m12, m20, m21, m22)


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
def _correct(sph, moment, kind, corrected, max_condition, min_determinant):
    """:func:`_correct_particle` for every fluid particle, on sums formed elsewhere (the
    CUDA backend's): ``(A, valid)``, ``A`` a corrected copy of ``sph``."""
    n = sph.shape[0]
    result = sph.copy()
    valid = np.zeros(n, dtype=np.bool_)
    for a in numba.prange(n):
        if kind[a] == 0:
            valid[a] = _correct_particle(a, result, _moment_tuple(moment, a), corrected,
                                         max_condition, min_determinant)
    return result, valid


@numba.njit(cache=True, inline="always")
def _correct_particle(a, sph, m, corrected, max_condition, min_determinant):
    """Validity and (``corrected``) the first-order correction ``A = A_sph M^-1`` of
    particle ``a``, in place in ``sph[a]``; returns whether the particle is valid. ``m`` is
    the moment matrix ``M`` as a row-major 9-tuple (2D: its upper-left 2x2 used).

    A particle is valid when ``sph[a]`` and ``M`` are finite, ``|det M| >=
    min_determinant`` and the Frobenius-norm condition number ``|M| |M^-1|`` (at most d
    times the 2-norm one) is at most ``max_condition``; ``M^-1`` is the closed-form
    adjugate over the determinant (2x2, 3x3). An invalid particle keeps eq. 27.
    """
    dim = sph.shape[1]
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    if not _finite_tensor(sph, a):
        return False
    norm_m = 0.0
    for i in range(dim):
        for j in range(dim):
            if not math.isfinite(m[3 * i + j]):
                return False
            norm_m += m[3 * i + j] * m[3 * i + j]
    i01 = i02 = i10 = i12 = i20 = i21 = i22 = 0.0
    if dim == 2:
        det = m00 * m11 - m01 * m10
        if not (abs(det) >= min_determinant):
            return False
        i00 = m11 / det
        i01 = -m01 / det
        i10 = -m10 / det
        i11 = m00 / det
        norm_inv = i00 * i00 + i01 * i01 + i10 * i10 + i11 * i11
    else:
        c00 = m11 * m22 - m12 * m21
        c01 = m12 * m20 - m10 * m22
        c02 = m10 * m21 - m11 * m20
        det = m00 * c00 + m01 * c01 + m02 * c02
        if not (abs(det) >= min_determinant):
            return False
        i00 = c00 / det
        i10 = c01 / det
        i20 = c02 / det
        i01 = (m02 * m21 - m01 * m22) / det
        i11 = (m00 * m22 - m02 * m20) / det
        i21 = (m01 * m20 - m00 * m21) / det
        i02 = (m01 * m12 - m02 * m11) / det
        i12 = (m02 * m10 - m00 * m12) / det
        i22 = (m00 * m11 - m01 * m10) / det
        norm_inv = (i00 * i00 + i01 * i01 + i02 * i02 + i10 * i10 + i11 * i11
                    + i12 * i12 + i20 * i20 + i21 * i21 + i22 * i22)
    if not (math.sqrt(norm_m * norm_inv) <= max_condition):
        return False
    if corrected:
        for i in range(dim):  # row i of A_sph M^-1, from row i of A_sph
            s0 = sph[a, i, 0]
            s1 = sph[a, i, 1]
            if dim == 2:
                sph[a, i, 0] = s0 * i00 + s1 * i10
                sph[a, i, 1] = s0 * i01 + s1 * i11
            else:
                s2 = sph[a, i, 2]
                sph[a, i, 0] = s0 * i00 + s1 * i10 + s2 * i20
                sph[a, i, 1] = s0 * i01 + s1 * i11 + s2 * i21
                sph[a, i, 2] = s0 * i02 + s1 * i12 + s2 * i22
    return True


@numba.njit(cache=True)
def _finite_tensor(tensor, a):
    """Every component of ``tensor[a]`` is finite (a NaN in any component, not only the
    first, keeps the particle out of eq. 28)."""
    dim = tensor.shape[1]
    for i in range(dim):
        for j in range(dim):
            if not np.isfinite(tensor[a, i, j]):
                return False
    return True


@numba.njit(cache=True, parallel=True)
def _smooth(tensor, position, volume, kind, nbr, count, periodic, length, kernel_id, h,
            w_factor, eps, iterations):
    """Eq. 28, Jacobi style: every particle is updated from the previous iterate.

    ``new_a = old_a + eps sum_b w_ab (old_b - old_a) = old_a (1 - eps W_a) + eps sum_b w_ab
    old_b`` with ``W_a = sum_b w_ab``: the weighted sum of the neighbours' tensors and the sum
    of the weights are accumulated in registers (nine scalars in 3D), and which tensors may
    take part (a fluid particle with every component finite) is decided once per particle,
    not once per pair.

    Returns ``(smoothed, D)``: ``D_a = w_factor W_a = sum_{b != a} m_b/rho_b W_ab`` from the
    first iteration, the stability bound's sums (see :func:`smooth_vgt`), computed on the
    way rather than in a pass of their own (a third of the smoothing's time); NaN where
    eq. 28 leaves the particle alone, and everywhere for ``iterations = 0``.
    """
    n, dim = position.shape
    old = tensor  # read only: every iteration writes a new array
    weights = np.full(n, np.nan)
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    for it in range(iterations):
        # Only fluid tensors with every component finite smooth or are smoothed: walls and
        # tracers have NaN, and a NaN tensor (e.g. from a NaN velocity) must not leak into
        # its neighbours.
        usable = np.zeros(n, dtype=np.bool_)
        for a in numba.prange(n):
            usable[a] = kind[a] == 0 and _finite_tensor(old, a)
        new = np.empty_like(old)
        for a in numba.prange(n):
            if not usable[a]:
                for i in range(dim):
                    for j in range(dim):
                        new[a, i, j] = old[a, i, j]
                continue
            wsum = 0.0
            s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
            for m in range(count[a]):
                b = nbr[a, m]
                if not usable[b]:
                    continue
                r2 = 0.0
                for k in range(dim):
                    dk = minimum_image(position[a, k] - position[b, k], periodic[k], length[k])
                    r2 += dk * dk
                if r2 >= support2:
                    continue
                w = volume[b] * kernel_shape(kernel_id, math.sqrt(r2) * inv_h)
                wsum += w
                s00 += w * old[b, 0, 0]
                s01 += w * old[b, 0, 1]
                s10 += w * old[b, 1, 0]
                s11 += w * old[b, 1, 1]
                if dim == 3:
                    s02 += w * old[b, 0, 2]
                    s12 += w * old[b, 1, 2]
                    s20 += w * old[b, 2, 0]
                    s21 += w * old[b, 2, 1]
                    s22 += w * old[b, 2, 2]
            if it == 0:
                weights[a] = w_factor * wsum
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
        old = new
    if iterations == 0:
        old = tensor.copy()
    return old, weights


# -- one frame, numpy in and out -----------------------------------------------------------


def _frame_vgt(position, velocity, density, mass, kind, *, geometry, method, include_boundary,
               max_condition, min_determinant, backend="cpu"):
    """VGT of one frame: ``(A (N, d, d), valid (N,))``. With ``backend="cuda"`` the pair
    sums run on the GPU; the neighbour search and the per-particle correction stay here."""
    volume = np.ascontiguousarray(np.asarray(mass, dtype=np.float64)
                                  / np.asarray(density, dtype=np.float64))
    position, kind, nbr, count, grid, k, order, inverse = _neighbours(position, kind,
                                                                      volume, geometry)
    args = (position, _to_cells(velocity, order), _to_cells(volume, order), kind, nbr, count,
            grid.periodic, grid.length, k.kernel_id, k.h, k.dw_factor, bool(include_boundary))
    correction = (method == "corrected", float(max_condition), float(min_determinant))
    if backend == "cuda":
        from flowstruct import cuda_kernels as cuda_analysis

        sph, moment = cuda_analysis.vgt_sums(*args)
        result, valid = _correct(sph, moment, kind, *correction)
    else:
        result, valid = _gradient_sums(*args, *correction)
    return _from_cells(result, inverse), _from_cells(valid, inverse)


def _frame_smooth(tensor, position, density, mass, kind, *, geometry, eps, iterations,
                  warn_here=False, backend="cpu"):
    """Eq. 28 on one frame: ``(smoothed tensor, 1 / max_a D_a)`` (see :func:`smooth_vgt`).
    With ``backend="cuda"`` the kernel sums and the iterations run on the GPU."""
    volume = np.ascontiguousarray(np.asarray(mass, dtype=np.float64)
                                  / np.asarray(density, dtype=np.float64))
    position, kind, nbr, count, grid, k, order, inverse = _neighbours(position, kind,
                                                                      volume, geometry)
    tensor = _to_cells(tensor, order)
    volume = _to_cells(volume, order)
    args = (position, volume, kind, nbr, count, grid.periodic, grid.length, k.kernel_id,
            k.h, k.w_factor)
    if backend == "cuda":
        from flowstruct import cuda_kernels as cuda_analysis

        out, weights = cuda_analysis.smooth(tensor, *args, float(eps), int(iterations))
    else:
        out, weights = _smooth(tensor, *args, float(eps), int(iterations))
    top = np.nanmax(weights) if np.isfinite(weights).any() else 0.0
    bound = 1.0 / top if top > 0 else math.inf
    if warn_here and iterations > 0:
        _warn_unstable(eps, bound, geometry["dimension"])
    return _from_cells(out, inverse), bound


#: The stable limit of eq. 28 on a periodic square/cubic lattice (Wendland C2, default
#: h/dx): the analytic ``2 / max_k S(k)`` of the lattice's highest mode (the checkerboard,
#: k = pi/dx along every axis), 2.054 (2D) and 2.025 (3D); 50 iterations of a checkerboard
#: shrink at 0.98 and grow at 1.02 times it (tests/test_vgt_extremes.py).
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


# -- xarray front ends ---------------------------------------------------------------------


def _per_frame(frame_fn, core_ndims):
    """``frame_fn`` (one frame's numpy arrays in, a tuple of arrays out) looped over the
    leading (time, ...) dims that ``xr.apply_ufunc`` passes, as ``vectorize=True`` would,
    but calling ``frame_fn`` directly on a single frame: numpy's vectorize copies every
    input and result once more (0.16 s of a 1M-particle chain). ``core_ndims``: the number
    of core dims of each input."""

    def looped(*arrays, **kwargs):
        leads = [a.shape[:a.ndim - k] for a, k in zip(arrays, core_ndims)]
        lead = np.broadcast_shapes(*leads)
        if lead == ():
            return frame_fn(*arrays, **kwargs)
        arrays = [np.broadcast_to(a, lead + a.shape[a.ndim - k:])
                  for a, k in zip(arrays, core_ndims)]
        results = None
        for index in np.ndindex(*lead):
            frame = frame_fn(*(a[index] for a in arrays), **kwargs)
            if results is None:
                results = [np.empty(lead + np.shape(x), dtype=np.asarray(x).dtype)
                           for x in frame]
            for out, x in zip(results, frame):
                out[index] = x
        return tuple(results)

    return looped


_CORE_DIMS = (schema.PARTICLE_DIM, schema.SPACE_DIM, "i", "j")


def _whole_core_dims(*arrays):
    """Dask chunks must hold whole core dimensions (a frame's particles and components:
    ``open_history`` stacks ``x``, ``y``, ``z`` into one chunk each along ``space``)."""
    return [a.chunk({d: -1 for d in a.dims if d in _CORE_DIMS}) if a.chunks is not None else a
            for a in arrays]


def _labels(ds):
    return [str(s) for s in ds[schema.SPACE_DIM].values]


def velocity_gradient(ds, method="corrected", include_boundary=True, *, max_condition=1e6,
                      min_determinant=1e-6, backend="cpu"):
    """Velocity gradient tensor ``A^ij = d v^i / d x^j`` (eq. 1) of every fluid particle.

    Parameters
    ----------
    ds : xarray.Dataset
        A particle history (``open_history``/``from_arrays`` layout): one frame (no ``time``
        dimension) or many. Needs ``position``, ``velocity``, ``density``, ``mass``,
        ``kind`` and the attributes ``smoothing_length`` and ``kernel``; the attributes
        ``periodic``, ``domain_lower`` and ``domain_upper`` are used when present (periodic
        images by minimum image). Dask-backed data stay lazy: frames are computed one
        chunk at a time (the particle axis is rechunked to one chunk if it was split).
    method : {"corrected", "sph"}
        ``"sph"``: eq. 27 as written. ``"corrected"``: eq. 27 times the inverse moment
        matrix, exact for linear velocity fields (see the module docstring); falls back
        to eq. 27 where the moment matrix is ill-conditioned.
    include_boundary : bool, default True
        Use boundary (wall) particles as neighbours. They carry the wall's no-slip
        velocity, so the wall shear enters the gradient of the fluid next to it.
    max_condition, min_determinant : float
        A particle is valid (``vgt_valid``) when its moment matrix ``M`` has a Frobenius-norm
        condition number at most ``max_condition`` and ``|det M| >= min_determinant``
        (``M`` is dimensionless, the identity for a full kernel support).
    backend : {"cpu", "cuda"}, default "cpu"
        Where the pair sums of eq. 27 run: numba on the CPU, or numba.cuda on a GPU (the
        same kernel maths compiled for the device; the neighbour search and the correction
        stay on the CPU). "cuda" raises ``RuntimeError`` at once without a usable GPU.
        The results agree to rounding (bitwise under the CUDA simulator).

    Returns
    -------
    xarray.DataArray
        ``velocity_gradient`` with dims ``(..., particle, i, j)``, units ``s-1``; NaN for
        non-fluid and absent particles. Coordinate ``vgt_valid`` (bool, ``(..., particle)``):
        fluid particle with a well-conditioned correction.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _check_backend(backend)
    labels = _labels(ds)
    dim = len(labels)
    geometry = _geometry(ds.attrs, dim)
    p, s = schema.PARTICLE_DIM, schema.SPACE_DIM
    arrays = _whole_core_dims(ds.position, ds.velocity, ds.density, ds.mass, ds.kind)
    tensor, valid = xr.apply_ufunc(
        _per_frame(_frame_vgt, (2, 2, 1, 1, 1)), *arrays,
        input_core_dims=[[p, s], [p, s], [p], [p], [p]],
        output_core_dims=[[p, "i", "j"], [p]],
        dask="parallelized",
        output_dtypes=[np.float64, bool],
        dask_gufunc_kwargs={"output_sizes": {"i": dim, "j": dim}},
        kwargs={"geometry": geometry, "method": method,
                "include_boundary": include_boundary, "max_condition": max_condition,
                "min_determinant": min_determinant, "backend": backend},
    )
    tensor = tensor.assign_coords(i=("i", labels), j=("j", labels), vgt_valid=valid)
    tensor.coords["vgt_valid"].attrs = {
        "long_name": "VGT correction well conditioned (fluid particle with enough neighbours)",
    }
    tensor.name = "velocity_gradient"
    tensor.attrs = {
        "units": "s-1",
        "long_name": "velocity gradient tensor d v_i / d x_j",
        "method": method,
        "include_boundary": int(bool(include_boundary)),
    }
    return tensor


def smooth_vgt(A, ds, eps_A, iterations=1, backend="cpu"):
    """The paper's VGT smoothing (eq. 28), applied ``iterations`` times.

    ``A_a <- A_a + eps_A sum_b m_b/rho_b (A_b - A_a) W_ab`` over fluid neighbours ``b``
    with a finite tensor (walls carry no VGT; a NaN tensor is skipped, so it does not spread),
    every particle updated from the previous iterate (Jacobi style), so the result does not
    depend on the particle order. ``eps_A = 0`` returns ``A`` unchanged, bit for bit.

    **Stability.** With ``V_b = m_b/rho_b`` and ``D_a = sum_{b != a} V_b W_ab`` (over the
    neighbours eq. 28 uses; a coincident particle counts, ``a`` itself does not), one step
    is ``A <- (I - eps_A L) A`` with ``L_aa = D_a``, ``L_ab = -V_b W_ab``:

    * ``A_a <- (1 - eps_A D_a) A_a + eps_A sum_{b != a} V_b W_ab A_b``: the weights sum to
      one and are all non-negative exactly when ``eps_A D_a <= 1``. So for
      ``eps_A <= 1 / max_a D_a`` every step is a convex average, no component can exceed
      the previous maximum, and any number of iterations is stable, whatever the particle
      arrangement (Gershgorin: every eigenvalue of ``I - eps_A L`` lies in
      ``[1 - 2 eps_A max_a D_a, 1]``, inside ``[-1, 1]`` while ``eps_A max_a 2 D_a <= 2``).
    * ``L`` is similar to the symmetric ``V^-1/2 G V^-1/2`` (``G`` the graph Laplacian with
      weights ``V_a V_b W_ab``), so its eigenvalues are real, ``>= 0``, and the largest,
      ``lambda_max``, is at least the largest diagonal entry ``max_a D_a`` (Rayleigh
      quotient) and at most ``2 max_a D_a``. The mode of ``lambda_max`` is multiplied by
      ``1 - eps_A lambda_max`` per step, so iterations blow up exactly when
      ``eps_A > 2 / lambda_max``: certainly for ``eps_A > 2 / max_a D_a``.

    The stable limit ``2 / lambda_max`` therefore lies in ``[1, 2] / max_a D_a``. This
    function computes ``max_a D_a`` from the particles' own kernel sums (one pass, cheap)
    and emits a ``UserWarning`` naming ``eps_A`` and the bounds when
    ``eps_A > 1 / max_a D_a`` (once per call; for dask-backed data once per affected frame,
    when the frames are computed). On a regular lattice the highest mode is the
    checkerboard (``k = pi/dx`` along every axis): ``lambda_max = max_k sum_b V_b W_ab
    (1 - cos k.x_ab)``, and the limit ``2 / lambda_max`` is 2.05 in 2D (24 neighbours;
    ``1 / max_a D_a = 1.40``) and 2.03 in 3D (55; 1.31), as measured by iterating a
    checkerboard and white noise (:data:`LATTICE_STABLE_EPS_A`,
    tests/test_vgt_extremes.py). Disordered particles give lower limits: 1.64 (2D) and
    1.61 (3D) with summation densities, 0.93 and 0.87 with uniform random positions
    and ``m/rho = dx^d`` (clumps of particles with unchanged volumes).

    Parameters
    ----------
    A : xarray.DataArray
        A VGT from :func:`velocity_gradient` (dims ``(..., particle, i, j)``).
    ds : xarray.Dataset
        The history it was computed from (positions, densities, masses, kinds).
    eps_A : float
        Smoothing coefficient of eq. 28, ``>= 0`` (a negative coefficient is anti-diffusion,
        unstable at every step: refused with a ``ValueError``).
    iterations : int, default 1
    backend : {"cpu", "cuda"}, default "cpu"
        Where the kernel sums and iterations run (see :func:`velocity_gradient`).

    Returns
    -------
    xarray.DataArray
        Same dims, coordinates (including ``vgt_valid``) and attributes as ``A``, with
        ``smoothing_eps_A`` and ``smoothing_iterations`` recorded in the attributes.

    Warns
    -----
    UserWarning
        If ``eps_A > 1 / max_a D_a`` (see *Stability*) and ``iterations > 0``.
    """
    eps = float(eps_A)
    if not (eps >= 0.0 and math.isfinite(eps)):
        raise ValueError(f"eps_A must be a finite number >= 0, got eps_A={eps_A!r}")
    if int(iterations) < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations!r}")
    _check_backend(backend)
    dim = A.sizes["i"]
    geometry = _geometry(ds.attrs, dim)
    p, s = schema.PARTICLE_DIM, schema.SPACE_DIM
    arrays = _whole_core_dims(A, ds.position, ds.density, ds.mass, ds.kind)
    lazy = any(a.chunks is not None for a in arrays)
    out, bound = xr.apply_ufunc(
        _per_frame(_frame_smooth, (3, 2, 1, 1, 1)), *arrays,
        input_core_dims=[[p, "i", "j"], [p, s], [p], [p], [p]],
        output_core_dims=[[p, "i", "j"], []],
        dask="parallelized",
        output_dtypes=[np.float64, np.float64],
        kwargs={"geometry": geometry, "eps": eps, "iterations": int(iterations),
                "warn_here": lazy, "backend": backend},
    )
    if not lazy and int(iterations) > 0:
        # One warning per call, with the tightest bound over the frames.
        _warn_unstable(eps, float(np.min(bound.values)) if bound.size else math.inf, dim)
    out = out.transpose(*A.dims).assign_coords(A.coords)
    out.name = A.name
    out.attrs = dict(A.attrs, smoothing_eps_A=eps, smoothing_iterations=int(iterations))
    return out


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
