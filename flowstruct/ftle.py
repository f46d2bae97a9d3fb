"""Finite-time Lyapunov exponent (FTLE) fields from flow maps, and advection of seed points.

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
:func:`flowstruct.lagrangian.pair_ftle`; this module adds the field version of METHOD.md
section 5, which SPH gives directly because its particles are Lagrangian.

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
    ``tests/test_ftle.py``).

Degenerate neighbourhoods
    A particle is *invalid* (FTLE NaN, ``ftle_valid`` False) when it has fewer than
    ``min_neighbours`` (default ``d``, the fewest that span the space) neighbours within
    ``radius``, when ``M`` is ill-conditioned (its eigenvalue ratio exceeds
    ``max_condition``: coplanar or collinear neighbours, e.g. one sheet of particles), or
    when any position involved is not finite (a particle absent from a frame).

Advection
    :func:`advect` integrates seed points through an analytic velocity with the classical
    fourth-order Runge-Kutta method at a fixed step (``steps`` equal steps over ``T``).
    :func:`double_gyre` and :func:`linear_flow` return compiled flows (the whole integration
    runs in one parallel numba loop); any vectorised callable ``f(x, t) -> v`` on ``(n, d)``
    arrays and any numba ``@njit`` point function ``f(x, t, out)`` work too.
    For the double gyre (A = 0.1, eps = 0.25, omega = 2 pi / 10, T = 10) the default
    step ``dt = 0.05`` (200 steps) gives final positions within 5e-8 (median) and 4e-5
    (worst, seeds on the FTLE ridges, where errors grow like exp(FTLE T) ~ 200) of a half
    step, and FTLEs within 1e-8 (median); ``dt = 0.1`` is 16x less accurate in position and
    twice as fast (``tests/test_ftle.py``, ``benchmarks/ftle_throughput.py``).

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
from dataclasses import dataclass

import numba
import numpy as np
import xarray as xr
from scipy.spatial import cKDTree

from solver.core import schema

#: Particles per neighbour query block: bounds the memory of the (block, k) index arrays.
_BLOCK = 200_000

# -- analytic flows ----------------------------------------------------------------------

_DOUBLE_GYRE = 0
_LINEAR = 1


@numba.njit(cache=True)
def _flow_time_factor(flow_id, params, t):
    """The part of a built-in flow that depends on time only (the same for every point,
    so computed once per stage rather than once per point and stage)."""
    if flow_id == _DOUBLE_GYRE:
        return params[1] * math.sin(params[2] * t)  # a(t) = epsilon sin(omega t)
    return 0.0


@numba.njit(cache=True)
def _flow_velocity(flow_id, params, x, factor, out):
    """Velocity of a built-in analytic flow at one point (``out`` is written); ``factor``
    is :func:`_flow_time_factor` at the time wanted."""
    if flow_id == _DOUBLE_GYRE:
        amplitude = params[0]
        a = factor
        b = 1.0 - 2.0 * a
        f = a * x[0] * x[0] + b * x[0]
        dfdx = 2.0 * a * x[0] + b
        out[0] = -math.pi * amplitude * math.sin(math.pi * f) * math.cos(math.pi * x[1])
        out[1] = math.pi * amplitude * math.cos(math.pi * f) * math.sin(math.pi * x[1]) * dfdx
    else:  # linear: v = G x, G stored row-major in params
        d = x.shape[0]
        for i in range(d):
            s = 0.0
            for j in range(d):
                s += params[i * d + j] * x[j]
            out[i] = s


@numba.njit(cache=True, parallel=True)
def _rk4_builtin(flow_id, params, x0, t0, dt, steps):
    n, d = x0.shape
    # Time factors at each step's start, midpoint and end. Times are t0 + s dt, not
    # accumulated: no drift of the clock over many steps.
    factors = np.empty((steps, 3))
    for s in range(steps):
        t = t0 + s * dt
        factors[s, 0] = _flow_time_factor(flow_id, params, t)
        factors[s, 1] = _flow_time_factor(flow_id, params, t + 0.5 * dt)
        factors[s, 2] = _flow_time_factor(flow_id, params, t + dt)
    x1 = np.empty_like(x0)
    for p in numba.prange(n):
        x = x0[p].copy()
        y = np.empty(d)
        k1 = np.empty(d)
        k2 = np.empty(d)
        k3 = np.empty(d)
        k4 = np.empty(d)
        for s in range(steps):
            _flow_velocity(flow_id, params, x, factors[s, 0], k1)
            for k in range(d):
                y[k] = x[k] + 0.5 * dt * k1[k]
            _flow_velocity(flow_id, params, y, factors[s, 1], k2)
            for k in range(d):
                y[k] = x[k] + 0.5 * dt * k2[k]
            _flow_velocity(flow_id, params, y, factors[s, 1], k3)
            for k in range(d):
                y[k] = x[k] + dt * k3[k]
            _flow_velocity(flow_id, params, y, factors[s, 2], k4)
            for k in range(d):
                x[k] += dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        x1[p] = x
    return x1


@numba.njit(parallel=True)
def _rk4_point_function(f, x0, t0, dt, steps):
    # No cache=True: numba cannot cache a function whose argument is another function
    # (each session compiles it once per user function).
    n, d = x0.shape
    x1 = np.empty_like(x0)
    for p in numba.prange(n):
        x = x0[p].copy()
        y = np.empty(d)
        k1 = np.empty(d)
        k2 = np.empty(d)
        k3 = np.empty(d)
        k4 = np.empty(d)
        for s in range(steps):
            t = t0 + s * dt
            f(x, t, k1)
            for k in range(d):
                y[k] = x[k] + 0.5 * dt * k1[k]
            f(y, t + 0.5 * dt, k2)
            for k in range(d):
                y[k] = x[k] + 0.5 * dt * k2[k]
            f(y, t + 0.5 * dt, k3)
            for k in range(d):
                y[k] = x[k] + dt * k3[k]
            f(y, t + dt, k4)
            for k in range(d):
                x[k] += dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        x1[p] = x
    return x1


@numba.njit(cache=True, parallel=True)
def _evaluate_builtin(flow_id, params, x, t):
    n, d = x.shape
    v = np.empty_like(x)
    factor = _flow_time_factor(flow_id, params, t)
    for p in numba.prange(n):
        out = np.empty(d)
        _flow_velocity(flow_id, params, x[p], factor, out)
        v[p] = out
    return v


@dataclass(frozen=True)
class AnalyticFlow:
    """A compiled analytic velocity field ``v(x, t)``, for :func:`advect`.

    Calling it, ``flow(x, t)``, evaluates the velocity at the points ``x`` (shape ``(n, d)``).
    Build one with :func:`double_gyre` or :func:`linear_flow`.
    """

    name: str
    flow_id: int
    params: tuple
    dimension: int

    def __call__(self, x, t):
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=np.float64)))
        if x.shape[1] != self.dimension:
            raise ValueError(f"{self.name}: points must have shape (n, {self.dimension}), "
                             f"got {x.shape}")
        return _evaluate_builtin(self.flow_id, np.asarray(self.params, dtype=np.float64), x,
                                 float(t))


def double_gyre(A=0.1, epsilon=0.25, omega=2.0 * math.pi / 10.0):
    """The time-periodic double gyre (Shadden, Lekien & Marsden 2005, eq. 39) on [0,2]x[0,1].

    ``u = -pi A sin(pi f) cos(pi y)``, ``v = pi A cos(pi f) sin(pi y) df/dx`` with
    ``f(x, t) = a x^2 + (1 - 2 a) x`` and ``a = epsilon sin(omega t)``. The defaults are the
    paper's (and the FTLE literature's usual) parameters.
    """
    return AnalyticFlow("double_gyre", _DOUBLE_GYRE, (float(A), float(epsilon), float(omega)), 2)


def linear_flow(gradient):
    """The steady linear flow ``v = G x`` of a constant velocity gradient ``G`` (d x d).

    ``G = [[s, 0], [0, -s]]`` is a pure strain (FTLE ``s``), ``[[0, -w], [w, 0]]`` a solid
    rotation (FTLE 0), ``[[0, g], [0, 0]]`` a simple shear.
    """
    gradient = np.asarray(gradient, dtype=np.float64)
    if gradient.ndim != 2 or gradient.shape[0] != gradient.shape[1] or gradient.shape[0] not in (
            2, 3):
        raise ValueError(f"linear_flow: gradient must be 2x2 or 3x3, got shape {gradient.shape}")
    return AnalyticFlow("linear", _LINEAR, tuple(gradient.ravel()), gradient.shape[0])


def _is_numba_dispatcher(obj):
    return isinstance(obj, numba.core.registry.CPUDispatcher)


def advect(velocity, x0, t0, T, *, steps=None, dt=None, method="rk4"):
    """Positions of seed points advected through an analytic velocity field.

    Parameters
    ----------
    velocity : AnalyticFlow, numba dispatcher or callable
        * an :class:`AnalyticFlow` (:func:`double_gyre`, :func:`linear_flow`): integrated in
          one compiled, parallel loop;
        * a numba ``@njit`` point function ``f(x, t, out)`` writing the velocity at one point
          ``x`` (1-D, length d) into ``out``: also compiled (once per session and function);
        * any other callable ``f(x, t) -> v`` on ``(n, d)`` arrays (vectorised numpy):
          stepped from Python, four calls per step.
    x0 : array_like, shape (n, d)
        Seed positions at ``t0``.
    t0, T : float
        Start time and integration time; ``T < 0`` integrates backwards.
    steps, dt : int or float, optional
        Number of equal steps over ``T``, or the largest step (``steps = ceil(|T| / dt)``);
        default ``dt = 0.05``.
    method : {"rk4"}
        Classical fourth-order Runge-Kutta at a fixed step (global error ``O(dt^4)``).

    Returns
    -------
    numpy.ndarray, shape (n, d)
        Positions at ``t0 + T``.
    """
    if method != "rk4":
        raise ValueError(f"advect: method must be 'rk4', got {method!r}")
    x0 = np.ascontiguousarray(np.atleast_2d(np.asarray(x0, dtype=np.float64)))
    if x0.ndim != 2 or x0.shape[1] not in (2, 3):
        raise ValueError(f"advect: x0 must have shape (n, 2) or (n, 3), got {x0.shape}")
    T = float(T)
    if steps is None:
        dt = 0.05 if dt is None else float(dt)
        if not dt > 0:
            raise ValueError(f"advect: dt must be positive, got {dt}")
        steps = max(1, math.ceil(abs(T) / dt - 1e-9))
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"advect: steps must be at least 1, got {steps}")
    h = T / steps  # signed
    if isinstance(velocity, AnalyticFlow):
        if x0.shape[1] != velocity.dimension:
            raise ValueError(f"advect: {velocity.name} is {velocity.dimension}D but x0 has "
                             f"{x0.shape[1]} components")
        return _rk4_builtin(velocity.flow_id, np.asarray(velocity.params, dtype=np.float64),
                            x0, float(t0), h, steps)
    if _is_numba_dispatcher(velocity):
        return _rk4_point_function(velocity, x0, float(t0), h, steps)
    if not callable(velocity):
        raise TypeError(f"advect: velocity must be callable, got {type(velocity).__name__}")
    x = x0.copy()
    for s in range(steps):
        t = float(t0) + s * h
        k1 = np.asarray(velocity(x, t))
        k2 = np.asarray(velocity(x + 0.5 * h * k1, t + 0.5 * h))
        k3 = np.asarray(velocity(x + 0.5 * h * k2, t + 0.5 * h))
        k4 = np.asarray(velocity(x + h * k3, t + h))
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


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


@numba.njit(cache=True)
def _minimum_image(delta, period):
    if period > 0.0:
        return delta - period * math.floor(delta / period + 0.5)
    return delta


@numba.njit(cache=True, parallel=True)
def _ftle_block_2d(x0, x1, start, nbr, period, abs_t, min_neighbours, max_condition, out,
                   valid, count_out):
    """FTLE of particles ``start .. start + len(nbr)`` in 2D; ``nbr`` their neighbour
    indices (``len(x0)`` marks a missing neighbour). Scalar code: no allocation per
    particle."""
    n_total = x0.shape[0]
    n_block, k = nbr.shape
    px, py = period[0], period[1]
    for r in numba.prange(n_block):
        a = start + r
        m00 = m01 = m11 = 0.0
        b00 = b01 = b10 = b11 = 0.0
        count = 0
        for s in range(k):
            b = nbr[r, s]
            if b >= n_total or b == a:
                continue
            dx0 = _minimum_image(x0[b, 0] - x0[a, 0], px)
            dx1 = _minimum_image(x0[b, 1] - x0[a, 1], py)
            dy0 = _minimum_image(x1[b, 0] - x1[a, 0], px)
            dy1 = _minimum_image(x1[b, 1] - x1[a, 1], py)
            count += 1
            m00 += dx0 * dx0
            m01 += dx0 * dx1
            m11 += dx1 * dx1
            b00 += dy0 * dx0
            b01 += dy0 * dx1
            b10 += dy1 * dx0
            b11 += dy1 * dx1
        count_out[a] = count
        out[a] = np.nan
        valid[a] = False
        if count < min_neighbours:
            continue
        lo, hi = _sym2_extremes(m00, m01, m11)
        if not (hi > 0.0) or lo <= hi / max_condition:
            continue  # collinear neighbours: F is not determined
        det = m00 * m11 - m01 * m01
        i00, i01, i11 = m11 / det, -m01 / det, m00 / det
        f00 = b00 * i00 + b01 * i01
        f01 = b00 * i01 + b01 * i11
        f10 = b10 * i00 + b11 * i01
        f11 = b10 * i01 + b11 * i11
        c00 = f00 * f00 + f10 * f10
        c01 = f00 * f01 + f10 * f11
        c11 = f01 * f01 + f11 * f11
        _, lam = _sym2_extremes(c00, c01, c11)
        if lam > 0.0:
            out[a] = 0.5 * math.log(lam) / abs_t
            valid[a] = True


@numba.njit(cache=True, parallel=True)
def _ftle_block_3d(x0, x1, start, nbr, period, abs_t, min_neighbours, max_condition, out,
                   valid, count_out):
    """As :func:`_ftle_block_2d`, in 3D."""
    n_total = x0.shape[0]
    n_block, k = nbr.shape
    px, py, pz = period[0], period[1], period[2]
    for r in numba.prange(n_block):
        a = start + r
        m00 = m01 = m02 = m11 = m12 = m22 = 0.0
        b00 = b01 = b02 = b10 = b11 = b12 = b20 = b21 = b22 = 0.0
        count = 0
        for s in range(k):
            b = nbr[r, s]
            if b >= n_total or b == a:
                continue
            u0 = _minimum_image(x0[b, 0] - x0[a, 0], px)
            u1 = _minimum_image(x0[b, 1] - x0[a, 1], py)
            u2 = _minimum_image(x0[b, 2] - x0[a, 2], pz)
            w0 = _minimum_image(x1[b, 0] - x1[a, 0], px)
            w1 = _minimum_image(x1[b, 1] - x1[a, 1], py)
            w2 = _minimum_image(x1[b, 2] - x1[a, 2], pz)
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
        count_out[a] = count
        out[a] = np.nan
        valid[a] = False
        if count < min_neighbours:
            continue
        lo, hi = _sym3_extremes(m00, m01, m02, m11, m12, m22)
        if not (hi > 0.0) or lo <= hi / max_condition:
            continue  # coplanar or collinear neighbours: F is not determined
        # Inverse of the symmetric M by its adjugate.
        c00 = m11 * m22 - m12 * m12
        c01 = m02 * m12 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        c11 = m00 * m22 - m02 * m02
        c12 = m01 * m02 - m00 * m12
        c22 = m00 * m11 - m01 * m01
        det = m00 * c00 + m01 * c01 + m02 * c02
        i00, i01, i02 = c00 / det, c01 / det, c02 / det
        i11, i12, i22 = c11 / det, c12 / det, c22 / det
        # F = B M^-1
        f00 = b00 * i00 + b01 * i01 + b02 * i02
        f01 = b00 * i01 + b01 * i11 + b02 * i12
        f02 = b00 * i02 + b01 * i12 + b02 * i22
        f10 = b10 * i00 + b11 * i01 + b12 * i02
        f11 = b10 * i01 + b11 * i11 + b12 * i12
        f12 = b10 * i02 + b11 * i12 + b12 * i22
        f20 = b20 * i00 + b21 * i01 + b22 * i02
        f21 = b20 * i01 + b21 * i11 + b22 * i12
        f22 = b20 * i02 + b21 * i12 + b22 * i22
        # C = F^T F
        s00 = f00 * f00 + f10 * f10 + f20 * f20
        s01 = f00 * f01 + f10 * f11 + f20 * f21
        s02 = f00 * f02 + f10 * f12 + f20 * f22
        s11 = f01 * f01 + f11 * f11 + f21 * f21
        s12 = f01 * f02 + f11 * f12 + f21 * f22
        s22 = f02 * f02 + f12 * f12 + f22 * f22
        _, lam = _sym3_extremes(s00, s01, s02, s11, s12, s22)
        if lam > 0.0:
            out[a] = 0.5 * math.log(lam) / abs_t
            valid[a] = True


def _periods(period, d):
    if period is None:
        return np.zeros(d)
    period = np.asarray(period, dtype=np.float64).reshape(-1)
    if period.size != d:
        raise ValueError(f"period must have {d} entries (0 for a non-periodic axis), got {period}")
    return np.where(np.isfinite(period) & (period > 0), period, 0.0)


def _neighbour_tree(x0, period, finite=None):
    """A cKDTree of the finite start positions, periodic on the axes with a period."""
    if finite is None:
        finite = np.all(np.isfinite(x0), axis=1)
    index = np.flatnonzero(finite)
    points = x0[finite]
    if np.any(period > 0):
        # cKDTree's boxsize wraps every axis: give non-periodic axes a box much larger than
        # the data, so that they never wrap.
        lower = points.min(axis=0) if points.size else np.zeros(x0.shape[1])
        extent = (points.max(axis=0) - lower) if points.size else np.ones(x0.shape[1])
        box = np.where(period > 0, period, 4.0 * extent + 1.0)
        shifted = np.where(period > 0, np.mod(points - lower, np.where(period > 0, period, 1.0)),
                           points - lower)
        return cKDTree(shifted, boxsize=box), index, lower, box
    return cKDTree(points), index, None, None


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
    x0 = np.asarray(x0, dtype=np.float64)
    x1 = np.asarray(x1, dtype=np.float64)
    if x0.ndim != 2 or x0.shape[1] not in (2, 3):
        raise ValueError(f"x0 must have shape (n, 2) or (n, 3), got {x0.shape}")
    if x1.shape != x0.shape:
        raise ValueError(f"x1 must have the shape of x0 {x0.shape}, got {x1.shape}")
    T = float(T)
    if not (math.isfinite(T) and T != 0.0):
        raise ValueError(f"T must be finite and non-zero, got {T}")
    n, d = x0.shape
    k = 3 ** d - 1 if neighbours is None else int(neighbours)
    if k < d:
        raise ValueError(f"neighbours must be at least the dimension {d}, got {k}")
    min_neighbours = d if min_neighbours is None else int(min_neighbours)
    periods = _periods(period, d)
    # Work in a spatially sorted order (points of one cell together): the tree query and
    # the kernel then read neighbours that sit close in memory, which matters for large
    # sets stored in random order (a history ordered by id after the flow has mixed).
    order = _spatial_order(x0)
    x0 = np.ascontiguousarray(x0[order])
    x1 = np.ascontiguousarray(x1[order])
    out = np.full(n, np.nan)
    valid = np.zeros(n, dtype=bool)
    count = np.zeros(n, dtype=np.int64)
    # Points absent from either end are nobody's neighbour.
    usable = np.all(np.isfinite(x0), axis=1) & np.all(np.isfinite(x1), axis=1)
    tree, index, lower, _box = _neighbour_tree(x0, periods, usable)
    m = tree.n
    kernel = _ftle_block_2d if d == 2 else _ftle_block_3d
    if m > 0:
        kq = min(k + 1, m)
        bound = np.inf if radius is None else float(radius)
        for start in range(0, n, _BLOCK):
            stop = min(start + _BLOCK, n)
            finite = usable[start:stop]
            query = np.where(finite[:, None], x0[start:stop], 0.0)
            if lower is not None:
                query = np.where(periods > 0, np.mod(query - lower, np.where(
                    periods > 0, periods, 1.0)), query - lower)
            _, idx = tree.query(query, k=kq, distance_upper_bound=bound, workers=workers)
            idx = np.asarray(idx).reshape(stop - start, kq)
            # Tree indices -> point indices; "missing" (== tree.n) -> n.
            nbr = np.where(idx < m, index[np.minimum(idx, m - 1)], n).astype(np.int64)
            nbr[~finite] = n
            kernel(x0, x1, start, nbr, periods, abs(T), min_neighbours, float(max_condition),
                   out, valid, count)
    result = np.empty_like(out)
    result[order] = out
    valid_out = np.empty_like(valid)
    valid_out[order] = valid
    count_out = np.empty_like(count)
    count_out[order] = count
    return result, valid_out, count_out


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


def _nearest_frame(ds, t, name):
    times = np.asarray(ds["time"].values, dtype=np.float64)
    if times.size == 0:
        raise ValueError("ftle_field: the Dataset has no frames")
    k = int(np.argmin(np.abs(times - float(t))))
    return k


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
    k0 = _nearest_frame(ds, t0, "t0")
    k1 = _nearest_frame(ds, t1, "t1")
    if k0 == k1:
        raise ValueError(f"ftle_field: t0={t0} and t1={t1} select the same frame "
                         f"(time {float(ds['time'][k0])}); the FTLE needs two frames")
    time0 = float(ds["time"].values[k0])
    time1 = float(ds["time"].values[k1])
    T = time1 - time0
    p0 = np.asarray(ds["position"].isel(time=k0).values, dtype=np.float64)
    p1 = np.asarray(ds["position"].isel(time=k1).values, dtype=np.float64)
    kind = np.asarray(ds["kind"].values)
    use = np.isin(kind, np.asarray(kinds))
    use &= np.all(np.isfinite(p0), axis=1) & np.all(np.isfinite(p1), axis=1)
    d = p0.shape[1]
    period = np.zeros(d)
    if "periodic" in ds.attrs:
        periodic = np.atleast_1d(np.asarray(ds.attrs["periodic"])).astype(bool)
        if periodic.any():
            try:
                length = (np.asarray(ds.attrs["domain_upper"], dtype=np.float64)
                          - np.asarray(ds.attrs["domain_lower"], dtype=np.float64))
            except KeyError as error:
                raise ValueError("ftle_field: a periodic Dataset needs the attributes "
                                 "'domain_lower' and 'domain_upper'") from error
            period = np.where(periodic, length, 0.0)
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
