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
    CellList,
    PairBox,
    PairList,
    build_cells,
    build_neighbour_list,
    fluid_prefix,
    make_grid,
    search_bounds,
    wrap_into_period,
)

from .neighbour_cache import NeighbourCache, Workspace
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

#: The pair loops' working arrays in cell order (velocities, volumes, tensors, flags), sized
#: by the first frame and reused by the next ones (see
#: :class:`~flowstruct.gradients.neighbour_cache.Workspace`): a fresh array of a frame's size
#: is first touched page by page, which made the first frame of a process cost up to twice
#: the next.
WORKSPACE = Workspace()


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


def _neighbours(position, kind, volume, geometry, cache=None, sweep=None):
    """The solver's neighbour list for one frame (kernel support radius, no skin), as a
    :class:`FrameSearch`, and whether ``sweep`` ran.

    Particles absent from the frame (NaN position or volume ``m/rho``) get kind
    ``_ABSENT``, so that they are nobody's neighbour. Everything is in cell order: callers
    permute their per-particle inputs with ``order`` and their results back with
    ``inverse`` (:func:`_to_cells`, :func:`_from_cells`). Memoised in ``cache`` (default
    :data:`NEIGHBOUR_CACHE`) on the frame's content; the arrays are shared with the cache
    and must not be modified.

    ``sweep(frame, nbr)``: on a miss, the list is built by it instead of
    :func:`solver.core.neighbours.build_neighbour_list` (see :func:`_search`); it runs
    only then, which the second result says (True), so that a caller can fuse its own
    pair loop with the search and fall back to the list where the cache had it.
    """
    position = np.ascontiguousarray(position, dtype=np.float64)
    kind = np.ascontiguousarray(kind, dtype=np.int8)
    absent = ~np.all(np.isfinite(position), axis=1) | ~np.isfinite(volume)
    key = _frame_key(position, kind, absent, geometry)
    ran = []

    def build(spare):
        ran.append(sweep is not None)
        # Absent particles are moved and retyped in the arrays given: copies then, so
        # that the caller's stay as they were (without any, nothing is written).
        mine = absent.any()
        found = _search(position.copy() if mine else position, kind.copy() if mine else kind,
                        absent, geometry, spare, sweep)
        return found, found.nbr

    found = (NEIGHBOUR_CACHE if cache is None else cache).get_or_build(key, build)
    return found, bool(ran and ran[0])


def _to_cells(array, order, dtype=np.float64, out=None):
    """A per-particle input in the cell order of :func:`_neighbours`: ``array[order]``, as a
    new C-contiguous ``dtype`` array, or written into ``out`` (e.g. a
    :data:`WORKSPACE` array of that shape and type)."""
    array = np.asarray(array, dtype=dtype)
    rows = array.reshape(array.shape[0], -1)
    if out is None:
        out = np.empty((order.size,) + array.shape[1:], dtype=array.dtype)
    _gather_rows(rows, order, out.reshape(order.size, rows.shape[1]))
    return out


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


class SortedFrame(NamedTuple):
    """A frame's particles sorted into the cells of its grid once (:func:`_sort`): what
    the neighbour search (or a pair loop fused with it) reads."""

    position: np.ndarray  # (N, d) float64 in cell order, wrapped on periodic axes
    kind: np.ndarray  # (N,) int8 in cell order, _ABSENT for absent particles
    cells: CellList  # the cell list of the sorted particles
    grid: CellGrid
    kernel: KernelConstants
    order: np.ndarray  # position[i] is the caller's particle order[i]


def _sort(position, kind, absent, geometry):
    """Bin the frame's particles into the solver's cell grid (one radius: the kernel
    support) and sort them by cell, once: the sorted particles' cells are the binned ones
    gathered, so the search does not bin them again."""
    k = KernelConstants(geometry["kernel"], geometry["h"], geometry["dimension"])
    some = absent.any()  # written only then: without, the arrays may be read-only
    if some:
        kind[absent] = _ABSENT
    present = position[~absent] if some else position
    lower, upper = grid_bounds(present, geometry, k.support)
    if some:
        position[absent] = lower  # anywhere inside the grid; they take part in nothing
    position = wrap_into_period(position, lower, upper - lower, geometry["periodic"])
    grid = make_grid(lower, upper, geometry["periodic"], k.support)
    # Work in cell order: a solver history is stored by particle id, which scatters in
    # space as the flow evolves, and gathers from scattered neighbours are what the pair
    # loops wait on (measured: smoothing 7x, the VGT 2.3x slower on shuffled particles).
    cell, order, cell_start = build_cells(position, grid)
    position = _to_cells(position, order)
    kind = _to_cells(kind, order, np.int8)
    cell = _to_cells(cell, order, np.int64)
    cells = CellList(cell, cell_start, fluid_prefix(kind, cell, grid.total_cells), grid.ncell,
                     grid.periodic, grid.length)
    return SortedFrame(position, kind, cells, grid, k, order)


def _search(position, kind, absent, geometry, spare=None, sweep=None):
    """The uncached body of :func:`_neighbours`; ``spare``: a recycled list array to fill
    if its shape fits (see :mod:`flowstruct.gradients.neighbour_cache`); ``sweep``: builds
    the list instead of :func:`solver.core.neighbours.build_neighbour_list`, called as
    ``sweep(frame, nbr) -> (count, needed)`` like it (``frame``: the :class:`SortedFrame`),
    again with a longer list where a particle had more neighbours than ``nbr`` holds."""
    frame = _sort(position, kind, absent, geometry)
    # Start the list at ~1.6x the typical neighbour count (it grows if a particle has
    # more): an oversized list costs memory traffic, 0.6 GB for 1M particles at 160.
    capacity = 48 if geometry["dimension"] == 2 else 96
    n = frame.position.shape[0]
    while True:
        shape = (n, capacity + 1)
        # numpy memory (huge pages where the system allows): every row is filled, and
        # first touching it costs fewer page faults than numba's (0.09 s for 1M particles).
        nbr = spare if spare is not None and spare.shape == shape else np.empty(shape, np.int32)
        if sweep is None:
            count, needed = build_neighbour_list(frame.position, frame.kind, None, frame.cells,
                                                 frame.kernel.support, nbr)
        else:
            count, needed = sweep(frame, nbr)
        if needed <= capacity:
            break
        capacity = int(1.25 * needed) + 8  # clustered particles: grow and redo
    return FrameSearch(frame.position, frame.kind, nbr, count, frame.grid, frame.kernel,
                       frame.order, _inverse_permutation(frame.order))


def _volume(mass, density):
    return np.ascontiguousarray(np.asarray(mass, dtype=np.float64)
                                / np.asarray(density, dtype=np.float64))
