"""Finite-time Lyapunov exponent (FTLE) fields from flow maps (eq. 31, ``docs/method.md`` §5).

The FTLE of the flow map ``phi: x0 -> x1`` over the time ``T = t1 - t0`` is (Haller 2001;
Shadden, Lekien & Marsden 2005, eq. 9)::

    F = d x1 / d x0                 (deformation gradient)
    C = F^T F                       (right Cauchy-Green tensor)
    FTLE = ln( sqrt(lambda_max(C)) ) / |T|

``T > 0`` is the forward FTLE, whose ridges are repelling Lagrangian coherent structures;
``T < 0`` the backward FTLE (attracting structures), computed the same way from the flow map
``x1 -> x0`` run backwards: :func:`ftle_from_flow_map` is given the positions at the start of
the integration (``x0``, where the field lives) and at its end (``x1``), whatever the sign of
``T``. The seed paper (section IV, eq. 31) uses only the two-particle FTLE of
:func:`flowstruct.lagrangian.pairs.pair_ftle`; this module adds the field version of
``docs/method.md`` §5, which SPH gives directly because its particles are Lagrangian.

Deformation gradient on scattered points
    For each particle ``a``, the ``k`` nearest particles ``b`` at the start (a
    :class:`scipy.spatial.cKDTree` query, optionally bounded by a ``radius``) give offsets
    ``dX_b = x0_b - x0_a`` and ``dY_b = x1_b - x1_a``; ``F`` is the least-squares fit
    ``dY ~ F dX`` (uniform weights)::

        M = sum_b dX_b dX_b^T,  B = sum_b dY_b dX_b^T,  F = B M^-1

    which is exact for any affine flow map, whatever the particle arrangement. On a lattice
    with the ``2 d`` axis neighbours (``neighbours=2 * d``) it *is* the central difference
    ``(x1(i+1) - x1(i-1)) / (2 dx)`` of the grid method; the default ``3**d - 1`` neighbours
    (the full lattice stencil) averages three such differences per direction, which is
    more robust on disordered SPH particles and slightly smooths sharp ridges (quantified in
    ``tests/flowstruct_tests/lagrangian/test_ftle.py``).

Degenerate neighbourhoods
    A particle is *invalid* (FTLE NaN, ``ftle_valid`` False) when it has fewer than
    ``min_neighbours`` (default ``d``, the fewest that span the space) neighbours within
    ``radius``, when ``M`` is ill-conditioned (its eigenvalue ratio exceeds
    ``max_condition``: coplanar or collinear neighbours, e.g. one sheet of particles), or
    when any position involved is not finite (a particle absent from a frame).

Analytic flows
    The closed-form flows used to validate this module (:func:`double_gyre`,
    :func:`linear_flow`) and the seed advection :func:`advect` live in
    :mod:`flowstruct.lagrangian.analytic_flows`; they are re-exported here.

References
----------
Haller, G. (2001). Distinguished material surfaces and coherent structures in
three-dimensional fluid flows. Physica D 149, 248-277.

Shadden, S. C., Lekien, F. & Marsden, J. E. (2005). Definition and properties of Lagrangian
coherent structures from finite-time Lyapunov exponents in two-dimensional aperiodic flows.
Physica D 212, 271-304.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np
import xarray as xr

from solver.core import schema
from solver.core.neighbours import minimum_image

from .analytic_flows import AnalyticFlow, advect, double_gyre, linear_flow  # noqa: F401
from ..gradients.periodic import periodic_box, periodic_tree, periods
from .time_window import frame_index
from ..api import public

#: Particles per neighbour query block: bounds the memory of the (block, k) index arrays.
_BLOCK = 200_000

#: The flow map as the compiled kernel reads it: positions at both ends (sorted, (n, d))
#: and the per-axis period (0: not periodic).
_FlowMap = namedtuple("_FlowMap", "x0 x1 period")
#: When a neighbourhood determines F: ``abs_t`` = |T|, at least ``min_neighbours``
#: neighbours and an eigenvalue ratio of M at most ``max_condition``.
_FitLimits = namedtuple("_FitLimits", "abs_t min_neighbours max_condition")
#: Per point results the kernel writes: FTLE, validity flag, neighbours used.
_FtleResult = namedtuple("_FtleResult", "ftle valid count")


# -- FTLE from a scattered flow map ---------------------------------------------------------


@numba.njit(cache=True)
def _sym2_extremes(a00, a01, a11):
    """Smallest and largest eigenvalue of the symmetric 2x2 matrix [[a00, a01], [a01, a11]]."""
    half_trace = 0.5 * (a00 + a11)
    diff = 0.5 * (a00 - a11)
    r = math.sqrt(diff * diff + a01 * a01)
    return half_trace - r, half_trace + r


@numba.njit(cache=True)
def _sym3_extremes(a00, a01, a02, a11, a12, a22):
    """Smallest and largest eigenvalue of a symmetric 3x3 matrix: the trigonometric
    solution of its characteristic cubic (Smith 1961)."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    d00, d11, d22 = a00 - q, a11 - q, a22 - q
    p2 = d00 * d00 + d11 * d11 + d22 * d22 + 2.0 * p1
    if p2 <= 1e-30 * (q * q) or p2 == 0.0:
        return q, q  # a multiple of the identity
    p = math.sqrt(p2 / 6.0)
    b00, b11, b22 = d00 / p, d11 / p, d22 / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
               + b02 * (b01 * b12 - b11 * b02))
    if r <= -1.0:
        phi = math.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = math.acos(r) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return smallest, largest


@numba.njit(cache=True, inline="always")
def _determined(count, m_extremes, limits):
    """Whether the neighbourhood fixes F: enough neighbours, and M = sum dX dX^T not
    near-singular (collinear or coplanar neighbours)."""
    lo, hi = m_extremes
    return count >= limits.min_neighbours and hi > 0.0 and not lo <= hi / limits.max_condition


@numba.njit(cache=True, inline="always")
def _offset_moments_2d(x0, x1, a, neighbours, r, period):
    """Neighbours used, and the sums M = sum dX dX^T (m00, m01, m11) and B = sum dY dX^T
    (b00, b01, b10, b11) over point ``a``'s neighbours ``neighbours[r]`` (minimum
    image)."""
    n_total = x0.shape[0]
    p0, p1 = period[0], period[1]
    m00 = m01 = m11 = 0.0
    b00 = b01 = b10 = b11 = 0.0
    count = 0
    for s in range(neighbours.shape[1]):
        b = neighbours[r, s]
        if b >= n_total or b == a:
            continue
        dx0 = minimum_image(x0[b, 0] - x0[a, 0], p0 > 0.0, p0)
        dx1 = minimum_image(x0[b, 1] - x0[a, 1], p1 > 0.0, p1)
        dy0 = minimum_image(x1[b, 0] - x1[a, 0], p0 > 0.0, p0)
        dy1 = minimum_image(x1[b, 1] - x1[a, 1], p1 > 0.0, p1)
        count += 1
        m00 += dx0 * dx0
        m01 += dx0 * dx1
        m11 += dx1 * dx1
        b00 += dy0 * dx0
        b01 += dy0 * dx1
        b10 += dy1 * dx0
        b11 += dy1 * dx1
    return count, (m00, m01, m11), (b00, b01, b10, b11)


@numba.njit(cache=True, inline="always")
def _cauchy_green_2d(m, b):
    """C = F^T F with F = B M^-1 (2D; M symmetric, given as m00, m01, m11)."""
    m00, m01, m11 = m
    b00, b01, b10, b11 = b
    det = m00 * m11 - m01 * m01
    i00, i01, i11 = m11 / det, -m01 / det, m00 / det
    f00 = b00 * i00 + b01 * i01
    f01 = b00 * i01 + b01 * i11
    f10 = b10 * i00 + b11 * i01
    f11 = b10 * i01 + b11 * i11
    return f00 * f00 + f10 * f10, f00 * f01 + f10 * f11, f01 * f01 + f11 * f11


@numba.njit(cache=True, inline="always")
def _offset_moments_3d(x0, x1, a, neighbours, r, period):
    """As :func:`_offset_moments_2d` in 3D: M as (m00, m01, m02, m11, m12, m22), B row-major."""
    n_total = x0.shape[0]
    p0, p1, p2 = period[0], period[1], period[2]
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    b00 = b01 = b02 = b10 = b11 = b12 = b20 = b21 = b22 = 0.0
    count = 0
    for s in range(neighbours.shape[1]):
        b = neighbours[r, s]
        if b >= n_total or b == a:
            continue
        u0 = minimum_image(x0[b, 0] - x0[a, 0], p0 > 0.0, p0)
        u1 = minimum_image(x0[b, 1] - x0[a, 1], p1 > 0.0, p1)
        u2 = minimum_image(x0[b, 2] - x0[a, 2], p2 > 0.0, p2)
        w0 = minimum_image(x1[b, 0] - x1[a, 0], p0 > 0.0, p0)
        w1 = minimum_image(x1[b, 1] - x1[a, 1], p1 > 0.0, p1)
        w2 = minimum_image(x1[b, 2] - x1[a, 2], p2 > 0.0, p2)
        count += 1
        m00 += u0 * u0
        m01 += u0 * u1
        m02 += u0 * u2
        m11 += u1 * u1
        m12 += u1 * u2
        m22 += u2 * u2
        b00 += w0 * u0
        b01 += w0 * u1
        b02 += w0 * u2
        b10 += w1 * u0
        b11 += w1 * u1
        b12 += w1 * u2
        b20 += w2 * u0
        b21 += w2 * u1
        b22 += w2 * u2
    return count, (m00, m01, m02, m11, m12, m22), (b00, b01, b02, b10, b11, b12, b20, b21, b22)


@numba.njit(cache=True, inline="always")
def _cauchy_green_3d(m, b):
    """C = F^T F with F = B M^-1 (3D; M^-1 by the adjugate of the symmetric M)."""
    m00, m01, m02, m11, m12, m22 = m
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = b
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    i00, i01, i02 = c00 / det, c01 / det, c02 / det
    i11, i12, i22 = c11 / det, c12 / det, c22 / det
    f00 = b00 * i00 + b01 * i01 + b02 * i02
    f01 = b00 * i01 + b01 * i11 + b02 * i12
    f02 = b00 * i02 + b01 * i12 + b02 * i22
    f10 = b10 * i00 + b11 * i01 + b12 * i02
    f11 = b10 * i01 + b11 * i11 + b12 * i12
    f12 = b10 * i02 + b11 * i12 + b12 * i22
    f20 = b20 * i00 + b21 * i01 + b22 * i02
    f21 = b20 * i01 + b21 * i11 + b22 * i12
    f22 = b20 * i02 + b21 * i12 + b22 * i22
    return (f00 * f00 + f10 * f10 + f20 * f20, f00 * f01 + f10 * f11 + f20 * f21,
            f00 * f02 + f10 * f12 + f20 * f22, f01 * f01 + f11 * f11 + f21 * f21,
            f01 * f02 + f11 * f12 + f21 * f22, f02 * f02 + f12 * f12 + f22 * f22)


# The 2D and 3D fits stay two sets of scalar functions (moments, then C) rather than one
# loop over d: the sums live in registers, with no per-particle arrays, which is what makes
# the kernel fast; everything around them (the particle loop, the validity rule, the
# output) is the one _ftle_block below.
@numba.njit(cache=True, inline="always")
def _largest_stretch(flow_map, a, neighbours, r, limits):
    """Neighbours used and lambda_max(C) of point ``a``, whose neighbours are
    ``neighbours[r]`` (0 when F is not determined)."""
    x0, x1, period = flow_map
    if x0.shape[1] == 2:
        count, m, b = _offset_moments_2d(x0, x1, a, neighbours, r, period)
        if not _determined(count, _sym2_extremes(*m), limits):
            return count, 0.0
        return count, _sym2_extremes(*_cauchy_green_2d(m, b))[1]
    count, m, b = _offset_moments_3d(x0, x1, a, neighbours, r, period)
    if not _determined(count, _sym3_extremes(*m), limits):
        return count, 0.0
    return count, _sym3_extremes(*_cauchy_green_3d(m, b))[1]


#: Row ranges the parallel loop hands out: enough for the threads to balance, few enough that
#: the per-range call costs nothing.
_ROW_RANGES = 256


@numba.njit(cache=True)
def _ftle_rows(flow_map, start, neighbours, limits, result, first, stop):
    """FTLE of the rows ``first .. stop`` of a block (:func:`_ftle_block`)."""
    ftle, valid, neighbours_used = result
    for r in range(first, stop):
        a = start + r
        count, lam = _largest_stretch(flow_map, a, neighbours, r, limits)
        neighbours_used[a] = count
        if lam > 0.0:
            ftle[a] = 0.5 * math.log(lam) / limits.abs_t
            valid[a] = True
        else:
            ftle[a] = np.nan
            valid[a] = False


@numba.njit(cache=True, parallel=True)
def _ftle_block(flow_map, start, neighbours, limits, result):
    """FTLE (eq. 31's field form) of points ``start .. start + len(neighbours)``;
    ``neighbours`` their neighbour indices (``len(x0)`` marks a missing neighbour)."""
    # The parallel loop runs over row ranges, each one call of the serial _ftle_rows, where
    # the scalar helpers are inlined into one loop body: inlined into a prange body, the
    # tuples they return fail numba's parfor array analysis (numba 0.68, "Dimension
    # mismatch").
    n_rows = neighbours.shape[0]
    n_ranges = min(n_rows, _ROW_RANGES)
    for c in numba.prange(n_ranges):
        _ftle_rows(flow_map, start, neighbours, limits, result, c * n_rows // n_ranges,
                   (c + 1) * n_rows // n_ranges)


@public
def ftle_from_flow_map(x0, x1, T, *, neighbours=None, radius=None, min_neighbours=None,
                       max_condition=1e8, period=None, workers=-1):
    """FTLE of a flow map given on scattered points (Cauchy-Green, least-squares gradient).

    Parameters
    ----------
    x0, x1 : array_like, shape (n, d)
        Positions of the same points at the start and at the end of the integration
        (for a backward FTLE: at the later time and at the earlier time); NaN rows give
        invalid points (and are nobody's neighbour).
    T : float
        Integration time ``t1 - t0`` (signed; the FTLE divides by ``|T|``).
    neighbours : int, optional
        Neighbours per point (nearest at the start, self excluded); default ``3**d - 1``.
    radius : float, optional
        Neighbours farther than this at the start are not used (default: no bound).
    min_neighbours : int, optional
        Fewest neighbours for a valid point; default ``d``.
    max_condition : float, default 1e8
        Largest eigenvalue ratio of the neighbourhood's second-moment matrix ``M``.
    period : array_like, optional
        Per axis, the period of a periodic domain (0 or NaN for a non-periodic axis):
        offsets are taken by minimum image.
    workers : int, default -1
        Threads for the neighbour query (cKDTree; -1: all).

    Returns
    -------
    ftle : numpy.ndarray, shape (n,)
        ``ln(sqrt(lambda_max(C))) / |T|`` [1/time], NaN where invalid.
    valid : numpy.ndarray of bool, shape (n,)
    count : numpy.ndarray of int, shape (n,)
        Neighbours used.
    """
    x0, x1, T = _checked_flow_map(x0, x1, T)
    n, d = x0.shape
    k = 3 ** d - 1 if neighbours is None else int(neighbours)
    if k < d:
        raise ValueError(f"neighbours must be at least the dimension {d}, got {k}")
    limits = _FitLimits(abs(T), d if min_neighbours is None else int(min_neighbours),
                        float(max_condition))
    # Work in a spatially sorted order (points of one cell together): the tree query and
    # the kernel then read neighbours that sit close in memory, which matters for large
    # sets stored in random order (a history ordered by id after the flow has mixed).
    order = _spatial_order(x0)
    flow_map = _FlowMap(np.ascontiguousarray(x0[order]), np.ascontiguousarray(x1[order]),
                        periods(period, d))
    result = _FtleResult(np.full(n, np.nan), np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64))
    # Points absent from either end are nobody's neighbour.
    usable = (np.all(np.isfinite(flow_map.x0), axis=1)
              & np.all(np.isfinite(flow_map.x1), axis=1))
    tree = periodic_tree(flow_map.x0, flow_map.period, usable)
    if tree.tree.n > 0:
        bound = np.inf if radius is None else float(radius)
        for start in range(0, n, _BLOCK):
            block = slice(start, min(start + _BLOCK, n))
            nbr = _nearest_neighbours(tree, flow_map.x0[block], usable[block], k + 1, bound,
                                      workers, missing=n)
            _ftle_block(flow_map, start, nbr, limits, result)
    return tuple(_unsorted(values, order) for values in result)


def _checked_flow_map(x0, x1, T):
    """``x0``, ``x1`` as float arrays of one shape ``(n, 2 | 3)`` and ``T`` as a finite,
    non-zero float, or ValueError."""
    x0 = np.asarray(x0, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    if x0.ndim != 2 or x0.shape[1] not in (2, 3):
        raise ValueError(f"x0 must have shape (n, 2) or (n, 3), got {x0.shape}")
    if x1.shape != x0.shape:
        raise ValueError(f"x1 must have the shape of x0 {x0.shape}, got {x1.shape}")
    T = float(T)
    if not (math.isfinite(T) and T != 0.0):
        raise ValueError(f"T must be finite and non-zero, got {T}")
    return x0, x1, T


def _nearest_neighbours(tree, points, finite, k, bound, workers, *, missing):
    """Indices (into the points the :class:`~flowstruct.gradients.periodic.PeriodicTree` was built
    from) of the ``k`` nearest tree points of each of ``points`` within ``bound``, self
    included; ``missing`` where there are fewer, and for the rows not ``finite``."""
    m = tree.tree.n
    kq = min(k, m)
    query = tree.wrap(np.where(finite[:, None], points, 0.0))
    _, idx = tree.tree.query(query, k=kq, distance_upper_bound=bound, workers=workers)
    idx = np.asarray(idx).reshape(len(points), kq)
    # Tree indices -> point indices; "missing" (== tree.n) -> missing.
    nbr = np.where(idx < m, tree.index[np.minimum(idx, m - 1)], missing).astype(np.int64)
    nbr[~finite] = missing
    return nbr


def _unsorted(values, order):
    """``values`` given in the sorted order ``order``, back in the caller's order."""
    out = np.empty_like(values)
    out[order] = values
    return out


def _spatial_order(x):
    """A permutation putting points of the same coarse cell together (row-major cells of
    about 4 points each; non-finite points last), stable in the input order."""
    n, d = x.shape
    finite = np.all(np.isfinite(x), axis=1)
    if n < 4096 or not finite.any():
        return np.arange(n)
    lo = x[finite].min(axis=0)
    hi = x[finite].max(axis=0)
    extent = np.maximum(hi - lo, 1e-300)
    per_axis = max(1, round((n / 4.0) ** (1.0 / d)))
    inside = np.where(finite[:, None], x, lo)
    cells = np.minimum(((inside - lo) / extent * per_axis).astype(np.int64), per_axis - 1)
    cells[~finite] = per_axis  # absent points: a cell of their own, after the others
    key = np.zeros(n, dtype=np.int64)
    for axis in range(d - 1, -1, -1):
        key = key * (per_axis + 1) + cells[:, axis]
    return np.argsort(key, kind="stable")


# -- FTLE field of a particle history ----------------------------------------------------------


def nearest_frame_index(ds, t, *, what="time"):
    """Index of the frame of ``ds`` whose time is nearest ``t`` (the first of equals); a
    ``t`` outside the history's time range is refused (:func:`flowstruct.time_window.
    frame_index`)."""
    return frame_index(ds, t, what=what)


@public(accessor="dataset")
def ftle_field(ds, t0, t1, *, kinds=(schema.KIND_FLUID,), neighbours=None, radius=None,
               min_neighbours=None, max_condition=1e8):
    """FTLE field of a particle history's own particles between two frames.

    SPH particles move with the flow, so their positions at two frames are a flow map on
    scattered points: :func:`ftle_from_flow_map` of the positions at the frame nearest ``t0``
    (where the field lives) and at the frame nearest ``t1``. ``t1 > t0`` gives the forward
    FTLE (repelling structures), ``t1 < t0`` the backward FTLE at ``t0`` (attracting ones).

    Parameters
    ----------
    ds : xarray.Dataset
        A particle history (``open_history``/``from_arrays`` layout), eager or dask-backed
        (only the two frames are loaded). Periodic axes (attributes ``periodic``,
        ``domain_lower``, ``domain_upper``) are handled by minimum image.
    t0, t1 : float
        Times [s]; the nearest frames are used (their times are in the result's attrs).
    kinds : sequence of int, default (0,)
        Particle kinds that form the flow map (fluid; add 2 for tracers).
    neighbours, radius, min_neighbours, max_condition
        As in :func:`ftle_from_flow_map`; ``radius`` defaults to the kernel support
        ``2 h`` when the Dataset has ``smoothing_length``.

    Returns
    -------
    xarray.DataArray
        ``ftle`` over ``particle`` [s-1]; NaN for particles of other kinds, absent from
        either frame, or with a degenerate neighbourhood. Coordinates ``ftle_valid`` (bool)
        and ``ftle_neighbours`` (int). Attrs: ``T`` (s, signed), ``t0``, ``t1`` (the frame
        times used), ``direction`` ("forward" or "backward").
    """
    for name in ("position", "kind", "time"):
        if name not in ds.variables:
            raise ValueError(f"ftle_field: the Dataset has no {name!r} (see data_schema.md)")
    k0, k1 = _two_frames(ds, t0, t1)
    time0 = float(ds["time"].values[k0])
    time1 = float(ds["time"].values[k1])
    T = time1 - time0
    p0 = np.asarray(ds["position"].isel(time=k0).values, dtype=np.float64)
    p1 = np.asarray(ds["position"].isel(time=k1).values, dtype=np.float64)
    kind = np.asarray(ds["kind"].values)
    use = np.isin(kind, np.asarray(kinds))
    use &= np.all(np.isfinite(p0), axis=1) & np.all(np.isfinite(p1), axis=1)
    d = p0.shape[1]
    period = periodic_box(ds.attrs, d).period
    if radius is None and "smoothing_length" in ds.attrs:
        radius = 2.0 * float(ds.attrs["smoothing_length"])
    values = np.full(p0.shape[0], np.nan)
    valid = np.zeros(p0.shape[0], dtype=bool)
    count = np.zeros(p0.shape[0], dtype=np.int64)
    if use.any():
        f, v, c = ftle_from_flow_map(p0[use], p1[use], T, neighbours=neighbours, radius=radius,
                                     min_neighbours=min_neighbours, max_condition=max_condition,
                                     period=period)
        values[use], valid[use], count[use] = f, v, c
    p = schema.PARTICLE_DIM
    return xr.DataArray(
        values, dims=(p,), name="ftle",
        coords={p: ds[p].values,
                "ftle_valid": (p, valid, {"long_name": "particle with a well-conditioned "
                                                       "neighbourhood in both frames"}),
                "ftle_neighbours": (p, count, {"units": "1",
                                               "long_name": "neighbours in the fit"})},
        attrs={"units": "s-1",
               "long_name": ("forward" if T > 0 else "backward")
               + " finite-time Lyapunov exponent",
               "T": T, "t0": time0, "t1": time1,
               "direction": "forward" if T > 0 else "backward",
               "neighbours": int(3 ** d - 1 if neighbours is None else neighbours),
               "radius": float("inf") if radius is None else float(radius)},
    )


def _two_frames(ds, t0, t1):
    """The frame indices nearest ``t0`` and ``t1``; ValueError when they are the same."""
    k0 = nearest_frame_index(ds, t0, what="ftle_field: t0")
    k1 = nearest_frame_index(ds, t1, what="ftle_field: t1")
    if k0 == k1:
        raise ValueError(f"ftle_field: t0={t0} and t1={t1} select the same frame "
                         f"(time {float(ds['time'][k0])}); the FTLE needs two frames")
    return k0, k1


def grid_ftle(x1_grid, spacing, T):
    """FTLE of a flow map given on a regular grid, by central differences (np.gradient).

    ``x1_grid`` has shape ``(ny, nx, 2)`` (index ``[j, i]`` for the seed ``(x_i, y_j)``) or
    ``(nz, ny, nx, 3)``; ``spacing`` the grid steps ``(dx, dy[, dz])``. The classical
    grid method of Shadden et al. (2005), given for reference and plotting; one-sided
    differences at the edges.
    """
    x1_grid = np.asarray(x1_grid, dtype=np.float64)
    d = x1_grid.shape[-1]
    axes = list(range(d))[::-1]  # array axis for x is the last spatial one
    f = np.empty(x1_grid.shape[:-1] + (d, d))
    for j in range(d):  # derivative direction j (x, y, z)
        grad = np.gradient(x1_grid, float(spacing[j]), axis=axes[j])
        f[..., :, j] = grad
    c = np.swapaxes(f, -1, -2) @ f
    lam = np.linalg.eigvalsh(c)[..., -1]
    return 0.5 * np.log(lam) / abs(float(T))
