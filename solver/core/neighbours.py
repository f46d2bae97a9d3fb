"""Cell-linked-list neighbour search, O(N) per build.

The domain is cut into cells at least half a search radius wide (``REACH = 2`` cells per
radius), so every neighbour of a particle lies within 2 cells of its own along every axis:
in the (2 REACH + 1)^d = 5^d cells around it. Particles are binned and
counting-sorted by cell: ``order[cell_start[c]:cell_start[c + 1]]`` are the particles of cell
``c``. The solver also permutes its particle arrays into that order once per step, so that
neighbours are close in memory and the pair loops stream through it.

Periodic axes wrap: the neighbour cell across the boundary is found by wrapping its index
and its particles are shifted by the period; pair loops over the resulting Verlet list use
:func:`minimum_image`.

A 2D grid is a 3D grid of one cell in z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from .jit import sph_function
from .schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

#: Cells per search radius: neighbours lie within REACH cells along each axis. 2 (5^d
#: half-radius cells) tests 42% fewer candidates than 1 (3^d cells of one radius); with the
#: branch-free candidate test of :func:`build_neighbour_list` that is what the search costs
#: (1M particles, 55 neighbours, 2 threads: 0.40 s against 0.51 s; the 3D dam break's
#: step is timed in benchmarks/solver_throughput.py). 3 (7^d cells) is slower again: the
#: 49 rows' set-up outweighs the candidates saved.
REACH = 2

#: The solver's Verlet skin in units of h: its lists reach 2h + VERLET_SKIN h. The lists
#: serve until some particle has moved half the skin, and every pass reads every entry: a
#: thinner skin means fewer entries per pass and more list builds. On the 3D dam break's
#: developing flow 0.1 h ran fastest of 0.1, 0.15 and 0.25 h, the list builds included
#: (benchmarks/solver_throughput.py; the numbers are in issue 16).
VERLET_SKIN = 0.1


@dataclass(frozen=True)
class CellGrid:
    """The cell grid over a box domain (arrays padded to 3 entries; z unused in 2D)."""

    dimension: int
    lower: np.ndarray  # (3,) float64, lower corner of the grid
    cell_size: np.ndarray  # (3,) float64
    ncell: np.ndarray  # (3,) int64, cells per axis (1 in z for 2D)
    periodic: np.ndarray  # (3,) bool
    length: np.ndarray  # (3,) float64, domain length (the period on periodic axes)

    @property
    def total_cells(self) -> int:
        return int(np.prod(self.ncell))


def make_grid(lower, upper, periodic, radius: float) -> CellGrid:
    """Cells of edge >= ``radius / REACH`` covering the box ``[lower, upper]``.

    A particle's neighbours within ``radius`` then lie within ``REACH`` cells of its own
    along every axis (see ``REACH`` for why it is 1). On a periodic
    axis the cell count divides the period exactly and must be at least ``2 REACH + 1``,
    so that the cells visited along that axis are distinct.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    dim = lower.size
    if not radius > 0:
        raise ValueError(f"search radius must be > 0, got {radius!r}")
    edge = radius / REACH
    length = upper - lower
    ncell = np.ones(3, dtype=np.int64)
    cell_size = np.ones(3, dtype=np.float64)
    per = np.zeros(3, dtype=np.bool_)
    per[:dim] = np.asarray(periodic, dtype=bool)
    for k in range(dim):
        if per[k]:
            n = math.floor(length[k] / edge)
            if n < 2 * REACH + 1:
                raise ValueError(
                    f"periodic axis {'xyz'[k]} is {length[k]:g} m long, shorter than "
                    f"{(2 * REACH + 1) / REACH:g} search radii ({radius:g} m): enlarge the "
                    f"domain or reduce spacing/neighbours"
                )
            cell_size[k] = length[k] / n
        else:
            n = max(1, math.ceil(length[k] / edge))
            cell_size[k] = edge
        ncell[k] = n
    lo = np.zeros(3)
    lo[:dim] = lower
    ln = np.ones(3)
    ln[:dim] = length
    return CellGrid(dim, lo, cell_size, ncell, per, ln)


@sph_function
def cell_index(position, a, lower, cell_size, ncell):
    """The flat index of the cell holding particle ``a`` (x fastest; shared with the CUDA
    backend's binning kernel)."""
    dim = position.shape[1]
    c = 0
    stride = 1
    for k in range(dim):
        i = math.floor((position[a, k] - lower[k]) / cell_size[k])
        # Particles are kept inside the domain by the solver; clamp anyway so a particle
        # exactly on the upper face (or a round-off outside it) lands in the last cell.
        if i < 0:
            i = 0
        elif i >= ncell[k]:
            i = ncell[k] - 1
        c += i * stride
        stride *= ncell[k]
    return c


@numba.njit(cache=True)
def _bin(position, lower, cell_size, ncell):
    n = position.shape[0]
    cell = np.empty(n, dtype=np.int64)
    for a in range(n):
        cell[a] = cell_index(position, a, lower, cell_size, ncell)
    return cell


@numba.njit(cache=True)
def _counting_sort(cell, total_cells):
    n = cell.size
    cell_start = np.zeros(total_cells + 1, dtype=np.int64)
    for a in range(n):
        cell_start[cell[a] + 1] += 1
    for c in range(total_cells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for a in range(n):
        c = cell[a]
        order[fill[c]] = a
        fill[c] += 1
    return order, cell_start


def build_cells(position: np.ndarray, grid: CellGrid):
    """Bin particles into ``grid`` and sort them by cell.

    Returns
    -------
    cell : (N,) int64, the cell of each particle (in its current storage order)
    order : (N,) int64, particle indices sorted by cell (stable)
    cell_start : (total_cells + 1,) int64, where each cell's run starts in ``order``
    """
    cell = _bin(position, grid.lower, grid.cell_size, grid.ncell)
    order, cell_start = _counting_sort(cell, grid.total_cells)
    return cell, order, cell_start


@sph_function
def minimum_image(d, periodic, length):
    """The periodic image of a separation ``d`` along one axis nearest to zero."""
    if periodic:
        d -= length * math.floor(d / length + 0.5)
    return d


@numba.njit(cache=True)
def _minimum_image_rows(delta, period, out):
    for i in range(delta.shape[0]):
        for k in range(delta.shape[1]):
            out[i, k] = minimum_image(delta[i, k], period[k] > 0.0, period[k])


def minimum_image_array(delta, period):
    """:func:`minimum_image` of every row of ``delta`` (``(..., d)``) for numpy callers:
    ``period`` per axis, 0 on a non-periodic axis (flowstruct's ``PeriodicBox.period``).
    Returns a new float64 array; the same formula, so the same bits, as the pair loops'."""
    delta = np.asarray(delta, dtype=np.float64)
    period = np.ascontiguousarray(period, dtype=np.float64).reshape(-1)
    rows = np.ascontiguousarray(delta.reshape(-1, delta.shape[-1]))
    out = np.empty_like(rows)
    _minimum_image_rows(rows, period, out)
    return out.reshape(delta.shape)


@sph_function(inline=True)
def cell_coordinates(c, ncell):
    """The ``(ix, iy, iz)`` of flat cell index ``c`` (x fastest). The search computes it
    once per particle rather than once per row of cells (25 rows in 3D), sparing three
    64-bit integer divisions per row."""
    nx = ncell[0]
    ny = ncell[1]
    return c % nx, (c // nx) % ny, c // (nx * ny)


@sph_function(inline=True)
def wrapped_cell(j, n, periodic, length):
    """``(j, shift, inside)`` for cell index ``j`` along an axis of ``n`` cells and length
    ``length``: on a periodic axis ``j`` wrapped into ``0..n-1`` (one period at most: a
    search reaches ``REACH < n`` cells) and the shift of that image's particles, else ``j``
    and whether it lies inside the grid."""
    if 0 <= j < n:
        return j, 0.0, True
    if not periodic:
        return j, 0.0, False
    if j < 0:
        return j + n, -length, True
    return j - n, length, True


@sph_function(inline=True)
def _row_cells(ix, iy, iz, oy, oz, reach, cells):
    """The row of cells at offset (., oy, oz) from cell ``(ix, iy, iz)`` of the grid of
    ``cells`` (a :class:`CellList`): ``(first, last, oy_shift, oz_shift, split)``. Cells
    ``first..last`` (x = ix-reach..ix+reach, clipped) are consecutive in the sorted order,
    so their particles form one run. ``first = -1``: the row lies outside a non-periodic
    boundary. ``split``: x is periodic and the row wraps, so it must be visited cell by
    cell (``first`` is then the row's x = 0 cell).
    """
    ncell, periodic, length = cells.ncell, cells.periodic, cells.length
    nx = ncell[0]
    ny = ncell[1]
    jy, sy, inside_y = wrapped_cell(iy + oy, ny, periodic[1], length[1])
    jz, sz, inside_z = wrapped_cell(iz + oz, ncell[2], periodic[2], length[2])
    if not (inside_y and inside_z):
        return -1, -1, sy, sz, False
    base = nx * (jy + ny * jz)
    if periodic[0] and (ix < reach or ix >= nx - reach):
        return base, base, sy, sz, True
    lo = max(ix - reach, 0)
    hi = min(ix + reach, nx - 1)
    return base + lo, base + hi, sy, sz, False


@sph_function(inline=True)
def _half_list_bounds(a, fluid_a, order, half):
    """``(lowest_fluid, behind_only_walls)`` for the search of particle ``a``: the lowest
    index of a fluid neighbour it lists (``a + 1`` for a fluid ``a`` in a ``half`` list,
    else 0), and whether the rows of cells behind its own hold no neighbour it lists but
    walls (a half list in cell order, ``order=None``; see :func:`_run_skipped`)."""
    if half is None:
        return 0, False
    if half and fluid_a:
        return a + 1, order is None
    return 0, False


@sph_function(inline=True)
def _run_skipped(c0, c1, fluid_a, behind_only_walls, cells):
    """Whether the search of a particle skips cells ``c0..c1`` of ``cells`` unread: a
    wall's or tracer's (``not fluid_a``: it lists fluid only) where they hold no fluid, and
    a fluid particle's where ``behind_only_walls`` (:func:`_half_list_bounds`; the caller
    has checked the cells lie in a row behind the particle's own: all of lower index,
    lower z or the same z and lower y, where no periodic axis wraps them ahead, so a half
    list takes none of their fluid) and they hold fluid alone, as the water's interior does."""
    fluid_in_cell = cells.fluid_in_cell
    fluid = fluid_in_cell[c1 + 1] - fluid_in_cell[c0]
    if not fluid_a:
        return fluid == 0
    return behind_only_walls and cells.cell_start[c1 + 1] - cells.cell_start[c0] == fluid


def _neighbour_cuda(nbr, a, j):
    return nbr[j, a]


def _store_neighbour_cuda(nbr, a, j, b):
    nbr[j, a] = b


def _list_capacity_cuda(nbr):
    return nbr.shape[0] - 1


# The list's axis order is the one thing the targets lay out differently, so it is reached
# only through these three accessors, each with a CUDA variant. The CPU keeps a
# particle's neighbours in one row, ``nbr[a, j]``: one thread walks them in order, and the
# search writes them there (the rows of walls far from the water are then never touched,
# see neighbour_list). A warp of CUDA threads handles 32 consecutive particles at once, so
# the device list is transposed, ``nbr[j, a]``: their j-th neighbours are then read from
# consecutive addresses (coalesced), where rows would scatter every read of the warp. One
# layout for both was measured on the CPU and refused: with the transposed list the
# density and force passes of the 3D dam break take about twice as long (a thread's
# neighbours then lie a row of N apart).
@sph_function(inline=True, cuda=_neighbour_cuda)
def neighbour(nbr, a, j):
    """The ``j``-th neighbour of particle ``a`` in list ``nbr`` (``nbr[a, j]``; on CUDA
    ``nbr[j, a]``), as an unsigned integer: numba then indexes the neighbour's arrays with
    it directly, where a signed index pays, at every access, for Python's negative
    indices (a sign test and an add; a pair pass makes a dozen such accesses per pair)."""
    return np.uint32(nbr[a, j])


@sph_function(inline=True, cuda=_store_neighbour_cuda)
def store_neighbour(nbr, a, j, b):
    """Write ``b`` as the ``j``-th neighbour of ``a`` (see :func:`neighbour`)."""
    nbr[a, j] = b


@sph_function(inline=True, cuda=_list_capacity_cuda)
def list_capacity(nbr):
    """Neighbours a list holds per particle; one more slot is the search's scratch."""
    return nbr.shape[1] - 1


class CellList(NamedTuple):
    """The cell-sorted particles and their grid, as compiled code takes them.

    ``cell`` (N,): each particle's cell; ``cell_start`` (cells + 1,): where each cell's run
    starts in the sorted order; ``fluid_in_cell`` (cells + 1,): the inclusive prefix sum of
    fluid particles per cell at ``c + 1``; ``ncell``, ``periodic``, ``length``: the
    (3,) arrays of :class:`CellGrid`.
    """

    cell: object
    cell_start: object
    fluid_in_cell: object
    ncell: object
    periodic: object
    length: object


@sph_function(inline=True)
def neighbours_of(a, position, kind, order, cells, radius, nbr, half):
    """List the neighbours of particle ``a`` within ``radius`` into ``nbr`` (both targets).

    Returns how many it found, which may exceed :func:`list_capacity` (the list is then
    incomplete). ``order=None``: the particles are stored in cell order. See
    :func:`build_neighbour_list` for which kinds list which, what a ``half`` list leaves
    out (``half=None`` compiles the full list's search without the test), and why the
    candidate test is branch free. Inlined into the CPU's prange loop, as the pass bodies are (see
    :mod:`solver.backends.passes` for why). It writes only ``nbr``, a plain argument:
    numba's prange loops drop writes through a NamedTuple's arrays.
    """
    ka = kind[a]
    if ka == KIND_INLET:
        return 0
    dim = position.shape[1]
    capacity = list_capacity(nbr)
    ncell, length = cells.ncell, cells.length
    cell_start = cells.cell_start
    r2max = radius * radius
    fluid_a = ka == KIND_FLUID
    lowest_fluid, behind_only_walls = _half_list_bounds(a, fluid_a, order, half)
    reach = REACH
    width = 2 * reach + 1
    nz_rows = width if dim == 3 else 1
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    ix, iy, iz = cell_coordinates(cells.cell[a], ncell)
    own_row = cells.cell[a] - ix  # the first cell of a's row of cells
    m = 0
    for row in range(width * nz_rows):
        oy = row % width - reach
        oz = row // width - reach if dim == 3 else 0
        first, last, sy, sz, split = _row_cells(ix, iy, iz, oy, oz, reach, cells)
        if first < 0:
            continue
        for part in range(width if split else 1):
            sx = 0.0
            if split:
                # x wraps: visit the row's cells one by one with their shifts.
                jx = ix + part - reach
                if jx < 0:
                    jx += ncell[0]
                    sx = -length[0]
                elif jx >= ncell[0]:
                    jx -= ncell[0]
                    sx = length[0]
                c0 = first + jx
                c1 = c0
            else:
                c0 = first
                c1 = last
            if _run_skipped(c0, c1, fluid_a, behind_only_walls and c1 < own_row, cells):
                continue
            for j in range(cell_start[c0], cell_start[c1 + 1]):
                b = j if order is None else order[j]
                kb = kind[b]
                d0 = xa0 - position[b, 0] - sx
                d1 = xa1 - position[b, 1] - sy
                r2 = d0 * d0 + d1 * d1
                if dim == 3:
                    d2 = xa2 - position[b, 2] - sz
                    r2 += d2 * d2
                # Written always, kept by advancing m: slot ``capacity`` is scratch.
                store_neighbour(nbr, a, min(m, capacity), b)
                keep = ((r2 < r2max) & (b != a) & (kb != KIND_TRACER)
                        & (fluid_a | (kb == KIND_FLUID)))
                if half is not None:
                    keep &= (b >= lowest_fluid) | (kb != KIND_FLUID)
                m += keep
    return m


@numba.njit(cache=True)
def fluid_prefix(kind, cell, total_cells):
    """Fluid particles per cell as an inclusive prefix sum at ``c + 1`` (the
    ``fluid_in_cell`` of :class:`CellList`): a wall or tracer particle skips cells without
    fluid, so the thick wall layers far from the water cost almost nothing."""
    fluid_in_cell = np.zeros(total_cells + 1, dtype=np.int32)
    for a in range(kind.size):
        if kind[a] == KIND_FLUID:
            fluid_in_cell[cell[a] + 1] += 1
    for c in range(total_cells):
        fluid_in_cell[c + 1] += fluid_in_cell[c]
    return fluid_in_cell


@numba.njit(cache=True, parallel=True)
def build_neighbour_list(position, kind, order, cells, radius, nbr, half=None):
    """Verlet list: the neighbours of each particle within ``radius``, self excluded.

    Fluid particles list fluid, boundary and inlet neighbours; boundary and tracer
    particles list their fluid neighbours only (all the wall and tracer stages need);
    inlet particles (moving with the nozzle) list none. Tracers are nobody's
    neighbours, so they cannot act on the flow. A ``half`` list (``half=True``) leaves
    out the fluid neighbours ``b < a`` of each fluid particle ``a``: each fluid pair is
    listed once, in the row of its lower index, where the CPU's symmetric passes
    (:func:`solver.backends.passes.forces_half_at`,
    :func:`~solver.backends.passes.density_half_at`) do it for both particles. They skip
    the other entries of a full list, so a half list gives them the same pairs in the same
    order (the same sums, bitwise) from half the fluid entries. Every gather (the other
    passes, flowstruct, the CUDA backend) needs the full list (``half=None``). The list
    is built with ``radius`` = kernel support plus a skin and serves every pass until a
    particle has moved half the skin, so the cell search (which tests ~3.7 candidates per
    neighbour in 3D) runs once every few steps instead of once per pass.

    The (2 REACH + 1)^d neighbour cells are visited as (2 REACH + 1)^(d-1) rows of
    x-consecutive cells, each one contiguous run of the cell-sorted order. The grid must
    have been made for (at least) ``radius``. ``cells`` is a :class:`CellList`.

    The candidate test is branch free: every candidate's index is written to the next
    free slot and the count advances only where it is a neighbour. A branch on ``r < radius``
    is taken for ~40% of the candidates in no predictable pattern, and its mispredictions
    cost more than the whole distance test (measured: 0.79 s against 0.48 s for 1M
    particles). The list therefore has one scratch column beyond ``capacity``.

    ``order=None`` says the particles are already stored in cell order (the solver and
    flowstruct permute them so), which saves reading ``order`` for every candidate
    (compiled separately: numba removes the test; 0.06 s for 1M particles).

    The list is written into ``nbr``, an ``(N, capacity + 1)`` int32 array from the caller,
    so that a solver can reuse its list's memory from one build to the next and the caller
    chooses how it is allocated (see :func:`neighbour_list`). The per-particle search is
    :func:`neighbours_of`, which the CUDA backend runs one thread per particle.

    Boundary particles are not searched: their lists are the fluid lists' boundary
    entries transposed (:func:`transpose_wall_entries`). A wall's search would visit the
    wall particles around it too, three candidates in four in the 3D dam break, to keep
    none of them. On the CUDA backend each wall searches (:func:`neighbours_of`): the same
    neighbours, in the same order where no axis is periodic.

    Returns ``(count (N,) int32, needed)``: particle ``a``'s neighbours are
    ``nbr[a, :count[a]]`` (``count <= capacity``; the rest of the row is scratch);
    ``needed`` is the largest neighbour count found: when it exceeds ``capacity`` the list
    is incomplete and the caller must rebuild with a larger capacity.
    """
    n = position.shape[0]
    count = np.zeros(n, dtype=np.int32)
    searched = np.flatnonzero(kind != KIND_BOUNDARY)
    for i in numba.prange(searched.size):
        a = searched[i]
        count[a] = neighbours_of(a, position, kind, order, cells, radius, nbr, half)
    transpose_wall_entries(kind, nbr, count)
    capacity = list_capacity(nbr)
    needed = 0
    for a in range(n):
        needed = max(needed, count[a])
        count[a] = min(count[a], capacity)
    return count, needed


@numba.njit(cache=True)
def transpose_wall_entries(kind, nbr, count):
    """List each boundary particle's fluid neighbours from the fluid rows of ``nbr``: fluid
    ``a`` listing wall ``b`` is wall ``b`` listing ``a`` (the distance test is symmetric).

    Serial, visiting the fluid rows in storage order, so that each wall's list comes out in
    ascending order, as its own search would write it (which visits the cells, and so the
    cell-sorted particles, in ascending order) where no axis wraps. ``count`` of the fluid
    rows may exceed the capacity (:func:`build_neighbour_list`): only the stored entries are
    read, and a wall's count then says too little, but the caller rebuilds with a larger
    capacity anyway.
    """
    capacity = list_capacity(nbr)
    for a in range(kind.shape[0]):
        if kind[a] != KIND_FLUID:
            continue
        for j in range(min(count[a], capacity)):
            b = neighbour(nbr, a, j)
            if kind[b] == KIND_BOUNDARY:
                store_neighbour(nbr, b, min(count[b], capacity), a)
                count[b] += 1


@numba.njit(cache=True)
def _empty_list(n, columns):
    return np.empty((n, columns), dtype=np.int32)


def neighbour_list(position, kind, grid: CellGrid, radius: float, capacity: int = 64,
                   out=None, half=False):
    """Bin, sort and build the Verlet list of ``position``, growing the capacity as needed.

    ``out``: a list array (``(N, capacity + 1)`` int32, e.g. from an earlier call) to build
    into when its shape fits. A new one is allocated by numba, in ordinary 4 KB pages: rows
    of wall particles far from the water are never written and then cost no memory, where
    numpy's huge pages would back them (+20% peak memory for the 3D dam break). A caller
    whose every row is filled may pass numpy memory instead, which is first touched faster
    (flowstruct does). ``half``: list each fluid pair once (:func:`build_neighbour_list`).

    Returns ``(cell, order, cell_start, nbr, count, capacity)``: the cell list of
    :func:`build_cells`, the list of :func:`build_neighbour_list` (``nbr[a, :count[a]]``)
    and the capacity it needed (pass it back next time to avoid regrowing).
    """
    cell, order, cell_start = build_cells(position, grid)
    n = position.shape[0]
    in_cell_order = n == 0 or bool(np.all(order[1:] > order[:-1]))  # stable sort: identity
    cells = CellList(cell, cell_start, fluid_prefix(kind, cell, grid.total_cells), grid.ncell,
                     grid.periodic, grid.length)
    while True:
        if out is not None and out.shape == (n, capacity + 1) and out.dtype == np.int32:
            nbr = out
        else:
            nbr = _empty_list(n, capacity + 1)
        count, needed = build_neighbour_list(position, kind,
                                             None if in_cell_order else order, cells,
                                             radius, nbr, True if half else None)
        if needed <= capacity:
            return cell, order, cell_start, nbr, count, capacity
        capacity = int(1.25 * needed) + 8  # clustered particles: grow and redo


# -- the pairs API: records, the search box and the searches of particles and points ------


class NeighbourList(NamedTuple):
    """A Verlet list and its box, as the solver's passes take it: ``nbr`` (read through
    :func:`neighbour`), ``count`` (N,) and the domain's ``periodic`` and ``length`` (3,)
    for :func:`minimum_image`."""

    nbr: object
    count: object
    periodic: object
    length: object


class PairList(NamedTuple):
    """A list without its box: ``index[a, :count[a]]`` are the neighbours of row ``a`` (a
    particle, or a point of :func:`point_pairs`), read ``index[a, m]`` in any memory order
    (flowstruct's GPU copy is Fortran-ordered). Was flowstruct's ``NeighbourList``, renamed
    so that no two records share that name with other fields."""

    index: object
    count: object


class PairBox(NamedTuple):
    """The periodic axes and lengths of a cell grid, padded to 3 entries: what
    :func:`minimum_image` needs per axis."""

    periodic: object
    length: object


def search_bounds(position, periodic, radius, lower=None, upper=None):
    """``(lower, upper)`` of a cell grid over ``position`` (rows of present particles): the
    domain ``lower, upper`` where given, else the particles' bounding box (the unit box
    without particles). Non-periodic axes take the union with the data, since the grid
    must cover every particle (one clamped into an edge cell from far outside would miss
    neighbours); an empty extent gets one ``radius``."""
    periodic = np.asarray(periodic, dtype=bool)
    dim = periodic.size
    if lower is not None:
        lower, upper = np.array(lower, dtype=np.float64), np.array(upper, dtype=np.float64)
    elif position.size:
        lower, upper = position.min(axis=0), position.max(axis=0)
    else:
        lower, upper = np.zeros(dim), np.ones(dim)
    if position.size:
        lower = np.where(periodic, lower, np.minimum(lower, position.min(axis=0)))
        upper = np.where(periodic, upper, np.maximum(upper, position.max(axis=0)))
    return lower, np.where(upper > lower, upper, lower + radius)


def wrap_into_period(position, lower, length, periodic):
    """Positions wrapped into ``[lower, lower + length)`` on the periodic axes (the cell
    search assumes positions inside the period); ``position`` itself where none is."""
    if not np.any(periodic):
        return position
    return np.where(periodic, lower + np.mod(position - lower, length), position)


class SortedCells(NamedTuple):
    """Particles sorted into a grid's cells (:func:`build_cells`): ``order[cell_start[c]:
    cell_start[c + 1]]`` are cell ``c``'s, and the (3,) ``ncell``, ``periodic`` and
    ``length`` of the :class:`CellGrid`."""

    order: object
    cell_start: object
    ncell: object
    periodic: object
    length: object


@sph_function(inline=True)
def _point_candidates(p, points, c, position, cells, radius2, nbr):
    """List into row ``p`` of ``nbr`` the particles within ``sqrt(radius2)`` of point
    ``p`` (in cell ``c`` of the :class:`SortedCells` ``cells``), visiting the
    ``(2 REACH + 1)^d`` cells around ``c``; branch free as :func:`neighbours_of`. Returns
    how many it found."""
    dim = points.shape[1]
    capacity = nbr.shape[1] - 1
    order, cell_start = cells.order, cells.cell_start
    ncell, periodic, length = cells.ncell, cells.periodic, cells.length
    ix, iy, iz = cell_coordinates(c, ncell)
    width = 2 * REACH + 1
    m = 0
    for oz in range(width if dim == 3 else 1):
        jz, _, in_z = wrapped_cell(iz + oz - REACH if dim == 3 else 0, ncell[2], periodic[2],
                                   length[2])
        for oy in range(width):
            jy, _, in_y = wrapped_cell(iy + oy - REACH, ncell[1], periodic[1], length[1])
            for ox in range(width):
                jx, _, in_x = wrapped_cell(ix + ox - REACH, ncell[0], periodic[0], length[0])
                if not (in_x and in_y and in_z):
                    continue
                cell = jx + ncell[0] * (jy + ncell[1] * jz)
                for s in range(cell_start[cell], cell_start[cell + 1]):
                    b = order[s]
                    r2 = 0.0
                    for k in range(dim):
                        d = minimum_image(position[b, k] - points[p, k], periodic[k], length[k])
                        r2 += d * d
                    nbr[p, min(m, capacity)] = b
                    m += r2 < radius2
    return m


@numba.njit(cache=True, parallel=True)
def _point_list(points, point_cell, position, cells, radius2, nbr):
    n = points.shape[0]
    count = np.zeros(n, dtype=np.int32)
    for p in numba.prange(n):
        count[p] = _point_candidates(p, points, point_cell[p], position, cells, radius2, nbr)
    return count


def point_pairs(points, position, grid: CellGrid, radius: float, capacity: int = 64):
    """The particles within ``radius`` of each point: a :class:`PairList` whose row ``p``
    holds indices into ``position`` (any order), ``count[p]`` of them, with the grid's
    periodic images (:func:`minimum_image`). ``points`` and ``position`` must lie in the
    grid (:func:`search_bounds`, :func:`wrap_into_period`); the grid made for at least
    ``radius``. The capacity grows until every point's list fits."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    position = np.ascontiguousarray(position, dtype=np.float64)
    _, order, cell_start = build_cells(position, grid)
    point_cell = _bin(points, grid.lower, grid.cell_size, grid.ncell)
    cells = SortedCells(order, cell_start, grid.ncell, grid.periodic, grid.length)
    while True:
        nbr = np.empty((points.shape[0], capacity + 1), dtype=np.int32)
        count = _point_list(points, point_cell, position, cells, float(radius) * float(radius),
                            nbr)
        needed = int(count.max()) if count.size else 0
        if needed <= capacity:
            return PairList(nbr, count)
        capacity = int(1.25 * needed) + 8


# -- the pairs API's tree: arbitrary radii and k nearest, periodic on some axes ------------


@dataclass(frozen=True)
class PeriodicTree:
    """A :class:`scipy.spatial.cKDTree` of points, periodic on the axes with a period.

    ``tree`` holds the finite points only: tree index ``i`` is point ``index[i]``. Query
    points pass through :meth:`wrap` first, which moves them into the tree's box (the
    identity when no axis is periodic).
    """

    tree: object  # scipy.spatial.cKDTree
    index: np.ndarray
    period: np.ndarray
    lower: np.ndarray | None

    def wrap(self, points):
        """``points`` (``(..., dim)``) in the tree's frame: shifted by ``lower`` and taken
        modulo the period on periodic axes."""
        if self.lower is None:
            return points
        return _into_box(points, self.period, self.lower)


def _into_box(points, period, lower):
    wrap = period > 0
    return np.where(wrap, np.mod(points - lower, np.where(wrap, period, 1.0)), points - lower)


def periodic_tree(points, period, finite=None) -> PeriodicTree:
    """The :class:`PeriodicTree` of the ``finite`` rows of ``points`` (default: the rows
    with every coordinate finite), wrapping the axes where ``period > 0``."""
    from scipy.spatial import cKDTree  # here: the solver's imports need no scipy.spatial

    period = np.asarray(period, dtype=np.float64)
    if finite is None:
        finite = np.all(np.isfinite(points), axis=1)
    index = np.flatnonzero(finite)
    inside = points[finite]
    if not np.any(period > 0):
        return PeriodicTree(cKDTree(inside), index, period, None)
    # cKDTree's boxsize wraps every axis: non-periodic axes get a box much larger than the
    # data, so that they never wrap.
    lower = inside.min(axis=0) if inside.size else np.zeros(points.shape[1])
    extent = (inside.max(axis=0) - lower) if inside.size else np.ones(points.shape[1])
    box = np.where(period > 0, period, 4.0 * extent + 1.0)
    return PeriodicTree(cKDTree(_into_box(inside, period, lower), boxsize=box), index, period,
                        lower)
