"""A frame's neighbour search for the VGT pair loops (``docs/method.md`` §2): the solver's
own cell grid and neighbour list (:mod:`solver.core.neighbours`), memoised per frame
(:mod:`flowstruct.gradients.neighbour_cache`), in cell order.

Every per-particle input of :mod:`~flowstruct.gradients.gradient` and
:mod:`~flowstruct.gradients.smoothing` is permuted into the search's cell order with
:func:`_to_cells` and every result back with :func:`_from_cells`.
"""

from __future__ import annotations

import hashlib
from typing import NamedTuple

import numba
import numpy as np

from solver.core import schema
from solver.core.kernels import KernelConstants
from solver.core.kernels import pair_kernel
from solver.core.neighbours import (
    CellGrid,
    PairBox,
    PairList,
    build_cells,
    make_grid,
    neighbour_list,
    search_bounds,
    wrap_into_period,
)

from .neighbour_cache import NeighbourCache
from .periodic import periodic_box
from .vgt_loops import Frame

#: Kind code given to particles absent from a frame, so that no particle lists them as a
#: neighbour: the tracer code, which ``build_neighbour_list`` never lists (kind 3, the
#: solver's inlet fluid, is listed as a neighbour of the fluid).
_ABSENT = schema.KIND_TRACER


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
#: (entries, lock, recycled list memory) lives in the object; see
#: flowstruct.gradients.neighbour_cache.
NEIGHBOUR_CACHE = NeighbourCache(size=2)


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
        """The pair loops' records (:mod:`flowstruct.gradients.vgt_loops`): ``(Frame,
        PairList, PairKernel, PairBox)``, ``volume`` already in cell order."""
        return (Frame(self.position, volume, self.kind), PairList(self.nbr, self.count),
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
    """``(lower, upper)`` of the cell grid over the present particles ``position``, for a
    history's ``geometry``: :func:`solver.core.neighbours.search_bounds` with the
    history's domain where it gives one."""
    return search_bounds(position, geometry["periodic"], support, geometry["lower"],
                         geometry["upper"])


def _search(position, kind, absent, geometry, spare=None):
    """The uncached body of :func:`_neighbours`; ``spare``: a recycled list array to fill
    if its shape fits (see :mod:`flowstruct.gradients.neighbour_cache`)."""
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


def _volume(mass, density):
    return np.ascontiguousarray(np.asarray(mass, dtype=np.float64)
                                / np.asarray(density, dtype=np.float64))
