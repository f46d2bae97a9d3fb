"""Velocity and velocity gradient interpolated at arbitrary points (e.g. passive tracers).

:func:`velocity_gradient_at` evaluates, at any positions, the velocity and the VGT
``A^ij = d v^i / d x^j`` carried by the fluid particles of one frame, with the solver's own
kernels (:mod:`solver.core.kernels`, parameters from the Dataset's ``kernel``,
``smoothing_length`` attributes), its cell grid and pairs API
(:func:`solver.core.neighbours.make_grid`, :func:`solver.core.neighbours.point_pairs`) and
its validity rule: the points see the same interpolation the solver and
:func:`flowstruct.velocity_gradient` use.

With ``x`` the point, ``x_b`` the fluid particles, ``V_b = m_b / rho_b`` their volumes,
``W_b = W(x - x_b)`` and ``grad W_b`` its gradient with respect to ``x``:

``"sph"``
    Shepard-normalised SPH interpolation (Shepard 1968) of the velocity,
    ``v = sum_b V_b v_b W_b / sum_b V_b W_b``, and eq. 27 of the seed paper taken at the
    point, ``A^ij = sum_b V_b (v_b - v)^i d_j W_b``. Zeroth-order consistent only:
    constants are reproduced, linear fields are not where the neighbours are not
    symmetric about the point (any point that is not on a regular lattice's symmetry point).
``"corrected"`` (default)
    The first-order consistent corrected SPH of Chen, Beraun & Carney (1999, CSPM) and
    Bonet & Lok (1999): the velocity ``c`` and gradient ``G`` at the point are the ones for
    which the linear field ``c + G (x_b - x)`` has the same Shepard sum and the same
    kernel-gradient sum as the particle velocities::

        sum_b V_b (v_b - c - G (x_b - x)) W_b      = 0
        sum_b V_b (v_b - c - G (x_b - x)) d_k W_b  = 0     (k = 1 .. d)

    a ``(d+1) x (d+1)`` linear system per point, one right-hand side per velocity component.
    A linear velocity field is reproduced exactly (to round-off) whatever the particle
    arrangement, also near a free surface where the kernel is truncated. With the neighbours
    symmetric about the point, ``c`` is the Shepard velocity and ``G`` is the corrected VGT of
    :func:`flowstruct.velocity_gradient` (``A_sph M^-1``) with ``v_a`` replaced by ``c``.

A point is ``valid`` when it has at least ``min_neighbours`` fluid particles within the
kernel support (``2 h``) and the point's moment matrix (the system's lower-right block
``M = sum_b V_b (x_b - x) (x) grad W_b``, dimensionless, the identity for a full support)
passes the solver's validity rule ``det M > 0.1 (tr M / d)^d``
(:func:`solver.core.operators.moment_valid`; docs/method.md, "SPH operators"), the rule of
:func:`flowstruct.velocity_gradient` too; elsewhere (points outside the fluid, in a gap, or
seeing one line of particles) velocity and gradient are set to NaN explicitly, without
dividing by a vanishing sum, and ``valid`` is False. The ``"sph"`` method is flagged by the
same test.

Neighbour search: the core's pairs API (:func:`solver.core.neighbours.point_pairs` over the
solver's cell grid, :func:`~solver.core.neighbours.search_bounds`,
:func:`~solver.core.neighbours.wrap_into_period`), including its periodic wrapping
(distances by :func:`solver.core.neighbours.minimum_image`), rather than a second search
structure:
:class:`scipy.spatial.cKDTree` would handle periodicity only on all axes at once
(``boxsize``), not on the mixed periodic/walled domains the solver runs. Periodic axes
(attributes ``periodic``, ``domain_lower``, ``domain_upper``) are respected: points and
particles are wrapped into the period and interact with the nearest images.

References
----------
Shepard, D. (1968). A two-dimensional interpolation function for irregularly-spaced data.
Proc. 23rd ACM National Conference, 517-524.

Chen, J. K., Beraun, J. E. & Carney, T. C. (1999). A corrective smoothed particle method
for boundary value problems in heat conduction. Int. J. Numer. Meth. Eng. 46, 231-252.

Bonet, J. & Lok, T.-S. L. (1999). Variational and momentum preservation aspects of Smooth
Particle Hydrodynamic formulations. Comput. Methods Appl. Mech. Eng. 180, 97-115.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numba
import numpy as np
import xarray as xr

from solver.core import schema
from solver.core.kernels import (
    KernelConstants,
    kernel_shape_any,
    kernel_shape_dq_any,
    pair_kernel,
)
from solver.core.linalg import sym_det
from solver.core.neighbours import (
    PairBox,
    make_grid,
    minimum_image,
    point_pairs,
    search_bounds,
    wrap_into_period,
)
from solver.core.operators import moment_valid

from ..api import public
from .search import _geometry
from .vgt import _labels

METHODS = ("corrected", "sph")


class Particles(NamedTuple):
    """The interpolating particles: positions (wrapped into the period), velocities and
    volumes ``m/rho``."""

    position: np.ndarray
    velocity: np.ndarray
    volume: np.ndarray


@numba.njit(cache=True, inline="always")
def _add_particle(p, b, points, particles, kernel, box, sums, scratch):
    """Add particle ``b``'s terms to point ``p``'s CSPM sums ``sums = (L, B)``; returns 1 if
    ``b`` is within the support, else 0. ``scratch = (phi, row, d)``: the point's work
    arrays, ``phi = (W, h d_1 W, ..., h d_d W)`` of ``b`` times its volume, ``row = (1,
    (x_b - x) / h)`` and ``d = x_b - x``."""
    big_l, rhs = sums
    phi, row, d = scratch
    dim = points.shape[1]
    r2 = 0.0
    for k in range(dim):
        d[k] = minimum_image(particles.position[b, k] - points[p, k], box.periodic[k],
                             box.length[k])
        r2 += d[k] * d[k]
    if r2 >= kernel.support2:
        return 0
    r = math.sqrt(r2)
    q = r * kernel.inv_h
    vb = particles.volume[b]
    phi[0] = vb * kernel.w_factor * kernel_shape_any(kernel.kernel_id, q)
    # d W(x - x_b) / d x_k = dW/dr (x - x_b)_k / r = -dW/dr d_k / r
    g = 0.0
    if r > 0.0:
        g = -vb * kernel.dw_factor * kernel_shape_dq_any(kernel.kernel_id, q) * kernel.h / r
    row[0] = 1.0
    for k in range(dim):
        phi[1 + k] = g * d[k]
        row[1 + k] = d[k] * kernel.inv_h
    for e in range(dim + 1):
        for u in range(dim + 1):
            big_l[p, e, u] += phi[e] * row[u]
        for i in range(dim):
            rhs[p, e, i] += phi[e] * particles.velocity[b, i]
    return 1


@numba.njit(cache=True, parallel=True)
def _point_sums(points, particles, pairs, kernel, box):
    """Per point: the CSPM matrix ``L`` ((d+1) x (d+1)), right-hand side ``B``
    ((d+1) x d) and the number of particles within the support, over the point's list
    ``pairs`` (a :class:`solver.core.neighbours.PairList` of :func:`point_pairs`).

    Row 0 is the Shepard (``W``) equation, rows ``1 + k`` the ``d_k W`` equations; column
    0 multiplies ``c``, columns ``1 + j`` multiply ``G[:, j]``. Lengths are in units of
    ``h`` and gradients times ``h``, so that ``L`` is dimensionless (the identity for a full
    support) and its moment block is the ``M`` of the validity rule.
    """
    n, dim = points.shape
    sums = (np.zeros((n, dim + 1, dim + 1)), np.zeros((n, dim + 1, dim)))
    count = np.zeros(n, dtype=np.int64)
    for p in numba.prange(n):
        scratch = (np.zeros(dim + 1), np.zeros(dim + 1), np.zeros(dim))
        for j in range(pairs.count[p]):
            count[p] += _add_particle(p, pairs.index[p, j], points, particles, kernel, box,
                                      sums, scratch)
    return sums[0], sums[1], count


@numba.njit(cache=True)
def _moment_rule(big_l):
    """Whether each point's moment block ``L[1:, 1:]`` passes the core's validity rule
    (:func:`solver.core.operators.moment_valid`), read as its upper triangle."""
    n, dim = big_l.shape[0], big_l.shape[1] - 1
    ok = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        if dim == 2:
            m = (big_l[p, 1, 1], big_l[p, 1, 2], 0.0, big_l[p, 2, 2], 0.0, 0.0)
        else:
            m = (big_l[p, 1, 1], big_l[p, 1, 2], big_l[p, 1, 3], big_l[p, 2, 2],
                 big_l[p, 2, 3], big_l[p, 3, 3])
        ok[p] = moment_valid(m, sym_det(m, dim), dim)
    return ok


def _frame(ds):
    """One frame's arrays: refuse a Dataset with several frames."""
    t = schema.TIME_DIM
    if t in ds.dims:
        if ds.sizes[t] != 1:
            raise ValueError(
                f"velocity_gradient_at needs one frame; this Dataset has {ds.sizes[t]} "
                f"along {t!r}: select one, e.g. ds.isel({t}=-1)")
        ds = ds.isel({t: 0})
    return ds


def _points(points, dim, labels):
    """``(n, dim)`` float64 array and the ``point`` coordinate of the output."""
    if isinstance(points, xr.DataArray):
        if set(points.dims) != {"point", schema.SPACE_DIM}:
            raise ValueError(f"points must have dims ('point', 'space'), got {points.dims}")
        coord = points["point"].values if "point" in points.coords else None
        values = points.transpose("point", schema.SPACE_DIM).values
    else:
        coord = None
        values = np.asarray(points)
        if values.ndim == 1 and values.size == dim:
            values = values[None]
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != dim:
        raise ValueError(f"points must have shape (n, {dim}), got {values.shape}")
    if coord is None:
        coord = np.arange(values.shape[0])
    return values, coord


@public(accessor="after")
def velocity_gradient_at(points, ds_frame, method="corrected", *, include_boundary=False,
                         min_neighbours=None, max_condition=None):
    """Velocity and velocity gradient tensor interpolated at arbitrary points.

    Parameters
    ----------
    points : array_like, shape (n, d), or xarray.DataArray with dims (point, space)
        Positions [m], e.g. of passive tracers; NaN rows give invalid points.
    ds_frame : xarray.Dataset
        One frame of a particle history (``open_history``/``from_arrays`` layout, no
        ``time`` dimension or one of size 1): ``position``, ``velocity``, ``density``,
        ``mass``, ``kind`` and the attributes ``kernel`` and ``smoothing_length``;
        ``periodic``, ``domain_lower``, ``domain_upper`` are used when present. A
        dask-backed frame is loaded (one frame's particles are needed at once).
    method : {"corrected", "sph"}
        ``"corrected"``: first-order consistent (CSPM), exact for linear fields;
        ``"sph"``: Shepard velocity and eq. 27 at the point. See the module docstring.
    include_boundary : bool, default False
        Interpolate from boundary (wall) particles as well as fluid ones. Off by default:
        the values are those of the fluid; walls carry the no-slip wall velocity, which
        makes a point's gradient next to a wall see the wall shear (as
        ``velocity_gradient(include_boundary=True)`` does).
    min_neighbours : int, optional
        Fewest particles within the support for a valid point; default ``d + 1``, the
        fewest that determine a linear field.
    max_condition : float, optional
        Deprecated (a ``DeprecationWarning`` where given; the old default was 1e6): validity
        is the solver's rule on the point's moment matrix (see the module docstring).
        Given, it is applied on top of it: the largest 2-norm condition number of the
        (dimensionless) system matrix for a valid point.

    Returns
    -------
    xarray.Dataset
        Over dims ``point``, ``space``, ``i``, ``j``: ``velocity`` (point, space) [m s-1],
        ``velocity_gradient`` (point, i, j) [s-1], ``valid`` (point, bool),
        ``neighbours`` (point, int, particles within the support), and the coordinate
        ``position`` (point, space), the points as given. NaN velocity and gradient
        exactly where ``valid`` is False. The gradient has the layout of
        :func:`flowstruct.velocity_gradient`, so the invariants and criteria apply to it.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    ds = _frame(ds_frame)
    labels = _labels(ds)
    dim = len(labels)
    geometry = _geometry(ds.attrs, dim)
    xp, coord = _points(points, dim, labels)
    if min_neighbours is None:
        min_neighbours = dim + 1
    k = KernelConstants(geometry["kernel"], geometry["h"], dim)
    big_l, rhs, count, finite_point = _sums_at(xp, _interpolating(ds, include_boundary),
                                              geometry, k)
    valid = finite_point & (count >= min_neighbours) & _moment_rule(big_l)
    if max_condition is not None:
        valid &= _within_condition(big_l, valid, max_condition)
    vel, grad = _solve(big_l, rhs, valid, method, k.h)
    valid &= np.all(np.isfinite(vel), axis=1)  # a singular system despite a valid M
    vel[~valid], grad[~valid] = np.nan, np.nan
    out = _result(xp, coord, labels, vel, grad, valid, count, method)
    out.attrs = {"method": method, "include_boundary": int(bool(include_boundary)),
                 "min_neighbours": int(min_neighbours),
                 "max_condition": math.inf if max_condition is None else float(max_condition)}
    if "time" in ds.coords and ds["time"].size == 1:
        out = out.assign_coords(time=ds["time"].values.reshape(()))
    return out


def _within_condition(big_l, valid, max_condition):
    """The deprecated ``max_condition`` test (2-norm condition number of the system), with
    its ``DeprecationWarning``; True where not valid anyway."""
    warnings.warn("velocity_gradient_at: max_condition is deprecated; validity is the "
                  "solver's rule det M > 0.1 (tr M / d)^d (docs/method.md, 'SPH operators'), "
                  "and the value given is applied on top of it", DeprecationWarning,
                  stacklevel=3)
    ok = np.ones(valid.shape, dtype=bool)
    if valid.any():
        with np.errstate(all="ignore"):
            cond = np.linalg.cond(big_l[valid])
        ok[valid] = np.isfinite(cond) & (cond <= max_condition)
    return ok


def _interpolating(ds, include_boundary):
    """The particles that interpolate: fluid (and walls if asked), present in the frame
    (finite position, velocity and volume)."""
    position = np.asarray(ds.position.values, dtype=np.float64)
    velocity = np.asarray(ds.velocity.values, dtype=np.float64)
    kind = np.asarray(ds.kind.values)
    with np.errstate(all="ignore"):
        volume = np.asarray(ds.mass.values, dtype=np.float64) / np.asarray(
            ds.density.values, dtype=np.float64)
    use = kind == schema.KIND_FLUID
    if include_boundary:
        use |= kind == schema.KIND_BOUNDARY
    use &= np.all(np.isfinite(position), axis=1) & np.all(np.isfinite(velocity), axis=1)
    use &= np.isfinite(volume)
    return Particles(np.ascontiguousarray(position[use]), np.ascontiguousarray(velocity[use]),
                     np.ascontiguousarray(volume[use]))


def _sums_at(xp, particles, geometry, k):
    """``(L, B, count, finite_point)`` of :func:`_point_sums` at the points ``xp``, over
    the core's pairs API: the grid of :func:`solver.core.neighbours.search_bounds` (the
    history's domain where it gives one; points outside it are clamped into an edge cell,
    which is harmless: those beyond one support from the edge cells have no neighbours
    anyway), points and particles wrapped into the period on periodic axes, the lists of
    :func:`solver.core.neighbours.point_pairs`. NaN points are put anywhere and flagged."""
    periodic = geometry["periodic"]
    finite_point = np.all(np.isfinite(xp), axis=1)
    lower, upper = search_bounds(particles.position, periodic, k.support, geometry["lower"],
                                 geometry["upper"])
    length = upper - lower
    position = np.ascontiguousarray(
        wrap_into_period(particles.position, lower, length, periodic))
    xq = np.where(finite_point[:, None], xp, lower)
    xq = np.ascontiguousarray(wrap_into_period(xq, lower, length, periodic))
    grid = make_grid(lower, upper, periodic, k.support)
    big_l, rhs, count = _point_sums(
        xq, particles._replace(position=position), point_pairs(xq, position, grid, k.support),
        pair_kernel(k), PairBox(grid.periodic, grid.length))
    return big_l, rhs, count, finite_point


def _solve(big_l, rhs, valid, method, h):
    """Velocity and gradient at the valid points (NaN elsewhere): the CSPM solve
    (``"corrected"``) or the Shepard velocity and eq. 27 at the point (``"sph"``)."""
    n, dim = rhs.shape[0], rhs.shape[2]
    vel = np.full((n, dim), np.nan)
    grad = np.full((n, dim, dim), np.nan)
    if not valid.any():
        return vel, grad
    lv, rv = big_l[valid], rhs[valid]
    if method == "corrected":
        solution = np.linalg.solve(lv, rv)  # (n, d+1, d): row 0 = c, rows 1+j = G^T
        vel[valid] = solution[:, 0, :]
        grad[valid] = np.swapaxes(solution[:, 1:, :], -1, -2) / h
    else:
        shepard = rv[:, 0, :] / lv[:, 0, 0][:, None]
        vel[valid] = shepard
        # eq. 27: sum V (v_b - v) d_j W = rhs[1 + j] - v * L[1 + j, 0], per component i
        a_sph = rv[:, 1:, :] - lv[:, 1:, 0][:, :, None] * shepard[:, None, :]
        grad[valid] = np.swapaxes(a_sph, -1, -2) / h
    return vel, grad


def _result(xp, coord, labels, vel, grad, valid, count, method):
    """The Dataset :func:`velocity_gradient_at` returns (without its attributes)."""
    p, s = "point", schema.SPACE_DIM
    return xr.Dataset(
        {
            "velocity": ((p, s), vel, {"units": "m s-1",
                                       "long_name": "velocity interpolated at the points"}),
            "velocity_gradient": ((p, "i", "j"), grad, {
                "units": "s-1", "method": method,
                "long_name": "velocity gradient tensor d v_i / d x_j at the points"}),
            "valid": (p, valid, {
                "long_name": "point has enough particles within the kernel support and a "
                             "well-conditioned interpolation"}),
            "neighbours": (p, count, {
                "units": "1", "long_name": "particles within the kernel support (2 h)"}),
        },
        coords={p: coord, s: labels, "i": labels, "j": labels,
                "position": ((p, s), xp, {"units": "m", "long_name": "point position"})},
    )
