"""Flow structures as objects: connected regions of particles of one flow class.

A *structure* in a frame is a connected component of the SPH neighbour graph restricted to
the particles of one kind (a Fig. 9 class such as ``rotation_dominated``, or a Table I /
Fig. 1 topology sector): two member particles are linked when they are closer than the
kernel support ``2 h`` (the pairs the VGT itself is summed over, so a structure is a region
the estimate sees as one; the rules and their reasons: ``docs/method.md §7``).

Rotation kinds (``"rotation"``, ``"rotation_dominated"`` and the focus sectors) link only
particles that turn the same way, ``omega_a . omega_b > 0`` (2D: the same sign of
``omega_z``). Without that rule neighbouring counter-rotating vortices join: the rotation
dominated cells of a Taylor-Green flow touch at their corners, so the whole periodic
lattice of vortices would be one structure. Co-rotating vortices that touch do join, which
is what a merger is.

The search is a cell list (:func:`solver.core.neighbours.make_grid`,
:func:`~solver.core.neighbours.build_cells`, cells of half the link radius) over the member
particles only, with a union-find over the pairs found, compiled with numba (slabs of
cells in parallel, then the pairs across slabs): on 0.24-0.5M members of a 1M-particle
frame it took 7-12x less time than ``scipy.spatial.cKDTree.query_pairs`` plus
``scipy.sparse.csgraph.connected_components``, with the same partition
(``benchmarks/structures_throughput.py`` times both). Periodic axes use shifted images
of the cells across the boundary.

Labels are ordered by size, largest first (ties: the structure holding the lowest particle
index first), so the same frame always gets the same labels; ``-1`` marks particles in no
structure (another class, a component smaller than ``min_particles``, non-fluid or absent).
"""

from __future__ import annotations

import numba
import numpy as np
import xarray as xr

from solver.core.neighbours import build_cells, make_grid
from solver.core.schema import KIND_FLUID

from ..eulerian.classify import (FLOW_CLASSES, SECTORS_2D, SECTORS_3D, classify_flow,
                                 classify_topology)
from ..eulerian.criteria import vorticity
from ..eulerian.invariants import invariants
from ..gradients.periodic import periodic_box
from ..gradients import normalise_vgt, smooth_vgt, velocity_gradient
from ..api import public

#: Shorthands for the two Fig. 9 classes one mostly wants.
KIND_ALIASES = {"rotation": "rotation_dominated", "strain": "strain_dominated"}
#: Kinds whose members must also share a sense of rotation to be linked.
_ROTATING = {"rotation_dominated", "unstable_focus", "stable_focus",
             "S1_UF_C", "S4_SF_S", "S5_SF_C", "S7_UF_S"}


def _flag_name(name):
    return name.replace("/", "_")  # as classify writes them in flag_meanings


def kind_codes(kind, dimension):
    """``(source, code)`` of a kind name: ``source`` is ``"flow"`` (:func:`classify_flow`'s
    codes) or ``"topology"`` (:func:`classify_topology`'s). Raises ValueError listing the
    names allowed."""
    name = KIND_ALIASES.get(kind, kind)
    flow = {v: k for k, v in FLOW_CLASSES.items()}
    sectors = SECTORS_3D if dimension == 3 else SECTORS_2D
    topology = {_flag_name(v): k for k, v in sectors.items()}
    topology["sector_boundary"] = 0
    if name in flow and name != "undefined":
        return "flow", flow[name]
    if name in topology:
        return "topology", topology[name]
    allowed = sorted(set(KIND_ALIASES) | (set(flow) - {"undefined"}) | set(topology))
    raise ValueError(f"kind {kind!r} is not a flow class of a {dimension}D history; "
                     f"one of {allowed}")


def default_min_particles(dimension):
    """8 (2D) / 27 (3D): a 3^d block, the smallest set with a particle whose whole
    neighbourhood is inside; smaller components are below what the VGT resolves."""
    return 8 if dimension == 2 else 27


# -- the compiled core ---------------------------------------------------------------------


@numba.njit(cache=True)
def _find(parent, a):
    root = a
    while parent[root] != root:
        root = parent[root]
    while parent[a] != root:  # path compression
        parent[a], a = root, parent[a]
    return root


@numba.njit(cache=True, inline="always")
def _link_run(a, ra, run, shift, points, radius2, parent, window):
    """Union member ``a`` (root ``ra``) with the members ``b`` in ``range(*run)`` closer
    than ``sqrt(radius2)`` (``b`` shifted by ``shift``, a periodic image) and, with a sense,
    turning the same way. ``window = (lo, hi, crossing)``: only ``b`` inside ``range(lo,
    hi)`` (``crossing`` False) or only outside it (True). Returns ``a``'s root: the smaller index of two roots wins, so the
    forest does not depend on the order of the unions."""
    position, sense = points
    dim = position.shape[1]
    k = sense.shape[1]
    xa0 = position[a, 0] - shift[0]
    xa1 = position[a, 1] - shift[1]
    xa2 = position[a, dim - 1] - shift[2]
    lo, hi, crossing = window
    for b in range(run[0], run[1]):
        if (lo <= b < hi) == crossing:
            continue
        if parent[b] == ra:
            continue  # already joined: in a large structure most candidates are
        d0 = xa0 - position[b, 0]
        d1 = xa1 - position[b, 1]
        r2 = d0 * d0 + d1 * d1
        if dim == 3:
            d2 = xa2 - position[b, 2]
            r2 += d2 * d2
        if r2 >= radius2:
            continue
        if k > 0:
            dot = 0.0
            for q in range(k):
                dot += sense[a, q] * sense[b, q]
            if not dot > 0.0:
                continue
        rb = _find(parent, b)
        if rb < ra:
            parent[ra] = rb
            ra = rb
        elif rb > ra:
            parent[rb] = ra
    return ra


@numba.njit(cache=True, inline="always")
def _wrap(j, n, periodic, length):
    """Cell index ``j`` on an axis of ``n`` cells wrapped, with the shift of its image;
    ``-1`` outside a non-periodic axis."""
    if j < 0:
        return (j + n, -length) if periodic else (-1, 0.0)
    if j >= n:
        return (j - n, length) if periodic else (-1, 0.0)
    return j, 0.0


@numba.njit(cache=True)
def _link_particle(a, points, cells, radius2, parent, window):
    """Every half-stencil pair of member ``a`` (cell order): the rows of cells at
    ``(oy, oz)`` after ``(0, 0)`` whole, and in its own row the cells from its own on,
    from ``a + 1`` (each pair of cells within 2 cells is then visited once)."""
    cell, cell_start, ncell, periodic, length = cells
    dim = points[0].shape[1]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    c = cell[a]
    ix, iy, iz = c % nx, (c // nx) % ny, c // (nx * ny)
    ra = _find(parent, a)
    for oz in range(3 if dim == 3 else 1):
        for oy in range(-2 if oz > 0 else 0, 3):
            jy, sy = _wrap(iy + oy, ny, periodic[1], length[1])
            jz, sz = _wrap(iz + oz, nz, periodic[2], length[2])
            if jy < 0 or jz < 0:
                continue
            base = nx * (jy + ny * jz)
            own_row = oy == 0 and oz == 0
            first_x = 0 if own_row else -2
            if periodic[0] and (ix + first_x < 0 or ix + 2 >= nx):
                for ox in range(first_x, 3):  # the row wraps: cell by cell
                    jx, sx = _wrap(ix + ox, nx, True, length[0])
                    lo = a + 1 if own_row and ox == 0 else cell_start[base + jx]
                    ra = _link_run(a, ra, (lo, cell_start[base + jx + 1]), (sx, sy, sz),
                                   points, radius2, parent, window)
                continue
            lo = a + 1 if own_row else cell_start[base + max(ix - 2, 0)]
            hi = cell_start[base + min(ix + 2, nx - 1) + 1]
            ra = _link_run(a, ra, (lo, hi), (0.0, sy, sz), points, radius2, parent, window)


@numba.njit(cache=True, parallel=True)
def _union_pairs(points, cells, radius2, parent, bounds):
    """Union-find over the member pairs closer than ``sqrt(radius2)``, ``points`` in cell
    order. The cells are cut into slabs along the last axis (contiguous in cell order),
    ``bounds`` their particle ranges: the pairs inside each slab are joined in parallel
    (each slab's trees stay inside it), then those that cross two slabs serially, from the
    particles of the 2 cell layers at the top of each slab (the half stencil reaches no
    further)."""
    cell, ncell = cells[0], cells[2]
    layer = ncell[0] * ncell[1] if points[0].shape[1] == 3 else ncell[0]
    for k in numba.prange(bounds.size - 1):
        for a in range(bounds[k], bounds[k + 1]):
            _link_particle(a, points, cells, radius2, parent, (bounds[k], bounds[k + 1], False))
    for k in range(bounds.size - 1):
        if bounds[k + 1] == bounds[k]:
            continue
        top = cell[bounds[k + 1] - 1] // layer  # the slab's last layer of cells
        for a in range(bounds[k], bounds[k + 1]):
            if cell[a] // layer >= top - 1:
                _link_particle(a, points, cells, radius2, parent,
                               (bounds[k], bounds[k + 1], True))


def _slab_bounds(cell_start, ncell, dimension):
    """Particle ranges of the slabs :func:`_union_pairs` works on in parallel: 2 per
    thread, each at least 3 cell layers thick, or one slab."""
    layers = int(ncell[dimension - 1])
    layer = int(ncell[0] * ncell[1]) if dimension == 3 else int(ncell[0])
    slabs = max(1, min(2 * numba.get_num_threads(), layers // 3))
    edges = np.linspace(0, layers, slabs + 1).astype(np.int64)
    return np.ascontiguousarray(cell_start[edges * layer])


@numba.njit(cache=True)
def _component_ids(parent, original_index):
    """Component of every member (0..ncomp-1, in order of first appearance in the original
    particle order), the components' sizes and lowest original particle index."""
    n = parent.size
    root_id = np.full(n, -1, dtype=np.int64)
    comp = np.empty(n, dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    first = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
    ncomp = 0
    for a in range(n):
        r = _find(parent, a)
        if root_id[r] < 0:
            root_id[r] = ncomp
            ncomp += 1
        comp[a] = root_id[r]
        size[comp[a]] += 1
        first[comp[a]] = min(first[comp[a]], original_index[a])
    return comp, size[:ncomp], first[:ncomp]


def connected_components(position, sense, box, radius, min_particles, *, owned=False):
    """Labels (int32, ``-1`` for none) of the points ``position`` (m, d) linked within
    ``radius``, ordered by size (see the module docstring). ``sense`` (m, k), k = 0 for no
    sense rule; ``box`` a :class:`~flowstruct.gradients.periodic.PeriodicBox`. ``owned``: the caller
    gives away ``position`` (float64), which is then wrapped in place (saves a copy)."""
    m, dim = position.shape
    labels = np.full(m, -1, dtype=np.int32)
    if m == 0:
        return labels
    given = position
    position = np.asarray(position, dtype=np.float64)
    periodic = np.asarray(box.periodic, dtype=bool)
    lower = np.zeros(dim)
    upper = np.zeros(dim)
    for k in range(dim):  # column by column: the bounds, and periodic axes wrapped
        if periodic[k]:
            if position is given and not owned:
                position = position.copy()  # the caller's array stays as it was
            lower[k], upper[k] = box.lower[k], box.upper[k]
            column = position[:, k]
            np.mod(column - lower[k], upper[k] - lower[k], out=column)
            column += lower[k]
        else:
            lower[k], upper[k] = position[:, k].min(), position[:, k].max()
    upper = np.where(upper > lower, upper, lower + radius)
    grid = make_grid(lower, upper, periodic, radius)
    cell, order, cell_start = build_cells(position, grid)
    in_cells = np.ascontiguousarray(position[order])
    sense_cells = np.ascontiguousarray(np.asarray(sense, dtype=np.float64)[order])
    parent = np.arange(m, dtype=np.int64)
    cells = (np.ascontiguousarray(cell[order]), cell_start, grid.ncell, grid.periodic,
             grid.length)
    _union_pairs((in_cells, sense_cells), cells, radius * radius, parent,
                 _slab_bounds(cell_start, grid.ncell, dim))
    comp, size, first = _component_ids(parent, order)
    kept = size >= min_particles
    rank = np.lexsort((first, -size))  # largest first, then lowest particle index
    new_id = np.full(size.size, -1, dtype=np.int32)
    kept_rank = rank[kept[rank]]
    new_id[kept_rank] = np.arange(kept_rank.size, dtype=np.int32)
    labels[order] = new_id[comp]
    return labels


# -- frames and Datasets --------------------------------------------------------------------


def _label_block(position, member, sense, *, box, radius, min_particles):
    """apply_ufunc body: frames ``(..., particle, space)`` -> labels ``(..., particle)``."""
    # A classification of one frame may be given for a history of one frame, or the
    # other way round: broadcast the leading (time) dims.
    lead = np.broadcast_shapes(position.shape[:-2], member.shape[:-1], sense.shape[:-2])
    n = member.shape[-1]
    position = np.broadcast_to(position, lead + position.shape[-2:])
    member = np.broadcast_to(member, lead + member.shape[-1:])
    sense = np.broadcast_to(sense, lead + sense.shape[-2:])
    frames = int(np.prod(lead))  # not -1 in reshape: ``sense`` may have no columns
    position = position.reshape((frames, n, position.shape[-1]))
    member = member.reshape((frames, n))
    sense = sense.reshape((frames, n, sense.shape[-1]))
    out = np.full(member.shape, -1, dtype=np.int32)
    for f in range(member.shape[0]):
        rows = np.flatnonzero(member[f] & np.isfinite(position[f]).all(axis=1))
        out[f, rows] = connected_components(
            np.asarray(position[f, rows], dtype=np.float64), sense[f, rows], box, radius,
            min_particles, owned=True)  # a fresh gather of the members: wrapped in place
    return out.reshape(lead + (n,))


def _classes(ds, source, eps_A, method, vgt):
    A = vgt if vgt is not None else _vgt(ds, eps_A, method)
    inv = invariants(normalise_vgt(A))
    return classify_flow(inv) if source == "flow" else classify_topology(inv)


def _vgt(ds, eps_A, method):
    """The VGT the classification uses: ``method``'s estimate, smoothed by eq. 28."""
    A = velocity_gradient(ds, method=method)
    return smooth_vgt(A, ds, eps_A) if eps_A else A


def _sense(A, dimension):
    """Vorticity as an (..., particle, k) array-like DataArray with the core dim ``sense``."""
    omega = vorticity(A)
    if dimension == 2:
        omega = omega.expand_dims("sense", axis=-1)
    else:
        omega = omega.rename(space="sense")
    return omega.drop_vars([c for c in omega.coords if c not in omega.dims])


@public(accessor="dataset", fields=("structure",))
def label_structures(ds, kind="rotation", *, eps_A=0.5, method="corrected", classes=None,
                     vgt=None, min_particles=None, same_sense=None, link_radius=None):
    """Connected structures of particles of one flow class, frame by frame.

    Parameters
    ----------
    ds : xarray.Dataset
        A history (:func:`flowstruct.open_history`, :func:`flowstruct.from_arrays`); lazy
        (dask) histories give lazy labels computed one frame per task.
    kind : str
        ``"rotation"``, ``"strain"`` or any name in the ``flag_meanings`` of
        :func:`flowstruct.classify_flow` (``rotation_dominated``, ``strain_dominated``,
        ``neither``) or :func:`flowstruct.classify_topology` (``S1_UF_C`` ... ``S8_UN_UN_UN``
        in 3D, ``unstable_focus`` ... ``saddle`` in 2D, ``sector_boundary``).
    eps_A, method :
        The VGT estimate and its eq. 28 smoothing the classes are computed from (the chain
        of :func:`flowstruct.pick_core`: estimate, smooth, normalise (eq. 29), classify).
    classes : xarray.DataArray, optional
        An existing classification (same ``time``/``particle`` dims), reused instead.
    vgt : xarray.DataArray, optional
        The (smoothed) VGT to classify and to take the sense of rotation from; computed
        from ``eps_A`` and ``method`` when needed and not given.
    min_particles : int, optional
        Smaller components are not structures (default
        :func:`default_min_particles`: 8 in 2D, 27 in 3D).
    same_sense : bool, optional
        Link only co-rotating particles (default: True for rotation kinds; see the module
        docstring).
    link_radius : float, optional
        Pair distance that links two members [m] (default the kernel support ``2 h``).

    Returns
    -------
    xarray.DataArray
        ``structure`` (int32, dims of ``ds.density``): the structure of each particle,
        ``0, 1, ...`` by decreasing size, ``-1`` for none; CF attributes and the rule.
    """
    dimension = int(ds.attrs.get("dimension", ds.sizes["space"]))
    source, code = kind_codes(kind, dimension)
    name = KIND_ALIASES.get(kind, kind)
    if same_sense is None:
        same_sense = name in _ROTATING
    if (same_sense or classes is None) and vgt is None:
        vgt = _vgt(ds, eps_A, method)
    if classes is None:
        classes = _classes(ds, source, eps_A, method, vgt)
    if min_particles is None:
        min_particles = default_min_particles(dimension)
    radius = float(link_radius) if link_radius else 2.0 * float(ds.attrs["smoothing_length"])
    box = periodic_box(ds.attrs, dimension)
    member = (classes == code) & (ds.kind == KIND_FLUID)
    position = ds.position
    if same_sense:
        sense = _sense(vgt, dimension)
    else:
        sense = xr.zeros_like(ds.density, dtype=np.float64).expand_dims("sense", axis=-1)
        sense = sense.isel(sense=slice(0, 0))
    if position.chunks is not None:
        position = position.chunk({"particle": -1, "space": -1})
        chunks = dict(zip(position.dims, position.chunks))
        member = member.chunk({d: chunks[d] for d in member.dims})
        sense = sense.chunk({d: chunks.get(d, -1) for d in sense.dims})
    labels = xr.apply_ufunc(
        _label_block, position, member, sense,
        input_core_dims=[["particle", "space"], ["particle"], ["particle", "sense"]],
        output_core_dims=[["particle"]], dask="parallelized", output_dtypes=[np.int32],
        kwargs={"box": box, "radius": radius, "min_particles": int(min_particles)})
    labels = labels.drop_vars([c for c in labels.coords if c not in ("time", "particle")])
    labels.name = "structure"
    labels.attrs = {
        "long_name": f"flow structure label ({name} particles connected within the kernel "
                     "support)",
        "units": "1",
        "comment": "-1: the particle is in no structure",
        "kind": name,
        "eps_A": float(eps_A),
        "method": method,
        "min_particles": int(min_particles),
        "link_radius": radius,
        "same_sense": int(bool(same_sense)),
        "rule": "connected components of the neighbour graph (pairs closer than link_radius"
                + (", co-rotating: omega_a . omega_b > 0" if same_sense else "")
                + "), labels by decreasing size; see flowstruct.structures.labels",
    }
    return labels
