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

Degenerate input, decided here and tested in tests/flowstruct_tests/test_vgt_extremes.py:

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

import hashlib
import math
import warnings
from typing import NamedTuple

import numba
import numpy as np
import xarray as xr

from solver.core import schema
from solver.core.kernels import KernelConstants
from solver.core.neighbours import CellGrid, build_cells, make_grid, neighbour_list
from solver.core.schema import KIND_FLUID

from .neighbour_cache import NeighbourCache
from .periodic import periodic_box
from .vgt_loops import (
    Frame,
    NeighbourList,
    PairBox,
    PairInputs,
    pair_kernel,
    vgt_finite_tensor,
    vgt_gradient_sums,
    vgt_smooth_particle,
    vgt_usable,
)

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


#: Memoised neighbour searches, keyed by a digest of the frame: velocity_gradient and then
#: smooth_vgt on the same frame (the paper's chain) search the neighbours once. The state
#: (entries, lock, recycled list memory) lives in the object; see flowstruct.neighbour_cache.
NEIGHBOUR_CACHE = NeighbourCache(size=2)
#: The old private name, until every caller (flowstruct.batch) uses NEIGHBOUR_CACHE.
_NEIGHBOUR_CACHE = NEIGHBOUR_CACHE


class FrameSearch(NamedTuple):
    """A frame's neighbour search (:func:`_neighbours`), in cell order."""

    position: np.ndarray  # (N, d) float64, wrapped into the period on periodic axes
    kind: np.ndarray  # (N,) int8, _ABSENT for particles absent from the frame
    nbr: np.ndarray  # (N, capacity + 1) int32: nbr[a, :count[a]]
    count: np.ndarray
    grid: CellGrid
    kernel: KernelConstants
    order: np.ndarray  # position[i] is the caller's particle order[i]
    inverse: np.ndarray  # inverse[order[i]] = i

    def records(self, volume):
        """The pair loops' records (:mod:`flowstruct.vgt_loops`): ``(Frame,
        NeighbourList, PairKernel, PairBox)``, ``volume`` already in cell order."""
        return (Frame(self.position, volume, self.kind), NeighbourList(self.nbr, self.count),
                pair_kernel(self.kernel), PairBox(self.grid.periodic, self.grid.length))


def _frame_key(position, kind, absent, geometry):
    """The cache key of a frame: a BLAKE2 digest of its positions, kinds and absent mask
    (no copy of the frame; ~5% of a search), plus the geometry."""
    digest = hashlib.blake2b(digest_size=16)
    for arr in (position, kind, absent):
        digest.update(memoryview(arr).cast("B"))
    return (digest.hexdigest(), geometry["kernel"], geometry["h"], geometry["dimension"],
            geometry["periodic"].tobytes(),
            None if geometry["lower"] is None else geometry["lower"].tobytes(),
            None if geometry["upper"] is None else geometry["upper"].tobytes())


def _neighbours(position, kind, volume, geometry, cache=None):
    """The solver's neighbour list for one frame (kernel support radius, no skin), as a
    :class:`FrameSearch`.

    Particles absent from the frame (NaN position or volume ``m/rho``) get kind
    ``_ABSENT``, so that they are nobody's neighbour. Everything is in cell order: callers
    permute their per-particle inputs with ``order`` and their results back with
    ``inverse`` (:func:`_to_cells`, :func:`_from_cells`). Memoised in ``cache`` (default
    :data:`NEIGHBOUR_CACHE`) on the frame's content; the arrays are shared with the cache
    and must not be modified.
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    kind = np.ascontiguousarray(kind, dtype=np.int8)
    absent = ~np.all(np.isfinite(position), axis=1) | ~np.isfinite(volume)
    key = _frame_key(position, kind, absent, geometry)

    def build(spare):
        found = _search(position.copy(), kind.copy(), absent, geometry, spare)
        return found, found.nbr

    return (NEIGHBOUR_CACHE if cache is None else cache).get_or_build(key, build)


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


def grid_bounds(position, geometry, support):
    """``(lower, upper)`` of the cell grid over the present particles ``position``: the
    history's domain where it gives one, else the particles' bounding box (the unit box
    without particles). Non-periodic axes take the union with the data, since the grid
    must cover every particle (one clamped into an edge cell from far outside would miss
    neighbours); an empty extent gets one support."""
    periodic, dim = geometry["periodic"], geometry["dimension"]
    if geometry["lower"] is not None:
        lower, upper = geometry["lower"].copy(), geometry["upper"].copy()
    elif position.size:
        lower, upper = position.min(axis=0), position.max(axis=0)
    else:
        lower, upper = np.zeros(dim), np.ones(dim)
    if position.size:
        lower = np.where(periodic, lower, np.minimum(lower, position.min(axis=0)))
        upper = np.where(periodic, upper, np.maximum(upper, position.max(axis=0)))
    return lower, np.where(upper > lower, upper, lower + support)


def wrap_into_period(position, lower, length, periodic):
    """Positions wrapped into ``[lower, lower + length)`` on the periodic axes (the cell
    search assumes positions inside the period)."""
    if not np.any(periodic):
        return position
    return np.where(periodic, lower + np.mod(position - lower, length), position)


def _search(position, kind, absent, geometry, spare=None):
    """The uncached body of :func:`_neighbours`; ``spare``: a recycled list array to fill
    if its shape fits (see :mod:`flowstruct.neighbour_cache`)."""
    k = KernelConstants(geometry["kernel"], geometry["h"], geometry["dimension"])
    kind[absent] = _ABSENT
    present = position[~absent] if absent.any() else position
    lower, upper = grid_bounds(present, geometry, k.support)
    position[absent] = lower  # anywhere inside the grid; they take part in nothing
    position = wrap_into_period(position, lower, upper - lower, geometry["periodic"])
    grid = make_grid(lower, upper, geometry["periodic"], k.support)
    # Work in cell order: a solver history is stored by particle id, which scatters in
    # space as the flow evolves, and gathers from scattered neighbours are what the pair
    # loops wait on (measured: smoothing 7x, the VGT 2.3x slower on shuffled particles).
    _, order, _ = build_cells(position, grid)
    position = _to_cells(position, order)
    kind = _to_cells(kind, order, np.int8)
    # Start the list at ~1.6x the typical neighbour count (it grows if a particle has
    # more): an oversized list costs memory traffic, 0.6 GB for 1M particles at 160.
    capacity = 48 if geometry["dimension"] == 2 else 96
    shape = (position.shape[0], capacity + 1)
    # numpy memory (huge pages where the system allows): every row is filled, and first
    # touching it costs fewer page faults than numba's (measured 0.09 s for 1M particles).
    out = spare if spare is not None and spare.shape == shape else np.empty(shape, np.int32)
    _, _, _, nbr, count, _ = neighbour_list(position, kind, grid, k.support, capacity, out=out)
    return FrameSearch(position, kind, nbr, count, grid, k, order, _inverse_permutation(order))


# -- compiled pair loops: thin shells around flowstruct.vgt_loops ---------------------------


class GradientSettings(NamedTuple):
    """What :func:`_gradient_sums` sums and corrects: wall neighbours or not, and the
    correction's switch and validity thresholds."""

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
    :class:`flowstruct.vgt_loops.PairInputs`)."""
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
    is :func:`flowstruct.vgt_loops.vgt_gradient_sums`), each particle then checked and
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
    ``pairs``: a :class:`flowstruct.vgt_loops.PairInputs`). The iterates and outputs stay
    separate arrays, since an array written through a record confused the parfor's
    analysis (garbage results)."""
    first = np.int64(block) * _BLOCK  # prange's index is unsigned: keep the body signed
    for a in range(first, min(old.shape[0], first + _BLOCK)):
        weights[a] = vgt_smooth_particle(a, old, new, usable, pairs, eps)


@numba.njit(cache=True, parallel=True)
def _smooth(tensor, frame, neighbours, kernel, box, eps, iterations):
    """Eq. 28, Jacobi style: every particle is updated from the previous iterate (the
    loop body is :func:`flowstruct.vgt_loops.vgt_smooth_particle`; which tensors take part,
    a fluid particle's with every component finite, is decided once per particle and
    iteration, not once per pair).

    Returns ``(smoothed, D)``: ``D_a = w_factor W_a = sum_{b != a} m_b/rho_b W_ab`` from the
    first iteration, the stability bound's sums (see :func:`smooth_vgt`), computed on the
    way rather than in a pass of their own (a third of the smoothing's time); NaN where
    eq. 28 leaves the particle alone, and everywhere for ``iterations = 0``.
    """
    n = tensor.shape[0]
    old = tensor  # read only: every iteration writes a new array
    weights = np.full(n, np.nan)
    for it in range(iterations):
        usable = np.zeros(n, dtype=np.bool_)
        for block in numba.prange(_blocks(n)):
            _usable_block(block, old, frame.kind, usable)
        new = np.empty_like(old)
        # D_a from the first iteration only; later ones write theirs into a scratch array.
        record = weights if it == 0 else np.empty(n)
        for block in numba.prange(_blocks(n)):
            _smooth_block(block, old, new, usable, PairInputs(frame, neighbours, kernel, box),
                          eps, record)  # made in the loop, see _gradient_sums
        old = new
    if iterations == 0:
        old = tensor.copy()
    return old, weights


# -- one frame, numpy in and out -----------------------------------------------------------


def _volume(mass, density):
    return np.ascontiguousarray(np.asarray(mass, dtype=np.float64)
                                / np.asarray(density, dtype=np.float64))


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
        from flowstruct import cuda_kernels as cuda_analysis

        sph, moment = cuda_analysis.vgt_sums(frame, velocity, neighbours, kernel, box,
                                             bool(include_boundary))
        result, valid = _correct(sph, moment, frame.kind, settings)
    else:
        result, valid = _gradient_sums(frame, velocity, neighbours, kernel, box, settings)
    return _from_cells(result, found.inverse), _from_cells(valid, found.inverse)


def _frame_smooth(tensor, position, density, mass, kind, *, geometry, eps, iterations,
                  warn_here=False, backend="cpu"):
    """Eq. 28 on one frame: ``(smoothed tensor, 1 / max_a D_a)`` (see :func:`smooth_vgt`).
    With ``backend="cuda"`` the kernel sums and the iterations run on the GPU."""
    volume = _volume(mass, density)
    found = _neighbours(position, kind, volume, geometry)
    records = found.records(_to_cells(volume, found.order))
    tensor = _to_cells(tensor, found.order)
    if backend == "cuda":
        from flowstruct import cuda_kernels as cuda_analysis

        out, weights = cuda_analysis.smooth(tensor, *records, float(eps), int(iterations))
    else:
        out, weights = _smooth(tensor, *records, float(eps), int(iterations))
    top = np.nanmax(weights) if np.isfinite(weights).any() else 0.0
    bound = 1.0 / top if top > 0 else math.inf
    if warn_here and iterations > 0:
        _warn_unstable(eps, bound, geometry["dimension"])
    return _from_cells(out, found.inverse), bound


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
    tests/flowstruct_tests/test_vgt_extremes.py). Disordered particles give lower limits: 1.64 (2D) and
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
        Passes of eq. 28, 0 to ``solver.core.limits.MAX_ITERATIONS``.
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
    from .checks import check_iterations

    check_iterations(int(iterations))  # solver.core.limits.MAX_ITERATIONS, before any work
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
