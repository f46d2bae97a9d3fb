"""Closed-form velocity fields for validating the FTLE, and advection of seed points.

The FTLE of :mod:`flowstruct.lagrangian.ftle` (eq. 31's field version, ``docs/method.md`` §5) is
checked against flows whose Lagrangian structure is known: the time-periodic double gyre of
Shadden, Lekien & Marsden (2005, eq. 39), whose FTLE ridges the literature maps, and steady
linear flows ``v = G x``, whose flow map, and so FTLE, is known in closed form.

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
    twice as fast (``tests/flowstruct_tests/lagrangian/test_ftle.py``, ``benchmarks/ftle_throughput.py``).

Every name here is also importable from :mod:`flowstruct.lagrangian.ftle` and :mod:`flowstruct`.

References
----------
Shadden, S. C., Lekien, F. & Marsden, J. E. (2005). Definition and properties of Lagrangian
coherent structures from finite-time Lyapunov exponents in two-dimensional aperiodic flows.
Physica D 212, 271-304.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..api import public

__all__ = ["AnalyticFlow", "advect", "double_gyre", "linear_flow"]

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


@numba.njit(cache=True, inline="always")
def _rk4_stage_point(y, x, h, k):
    """``y = x + h k``: the point where the next RK4 stage evaluates the velocity."""
    for i in range(x.shape[0]):
        y[i] = x[i] + h * k[i]


@numba.njit(cache=True, inline="always")
def _rk4_update(x, dt, k1, k2, k3, k4):
    """``x += dt/6 (k1 + 2 k2 + 2 k3 + k4)``, the classical RK4 step, in place."""
    for i in range(x.shape[0]):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@numba.njit(cache=True, inline="always")
def _rk4_scratch(d):
    """The stage point and the four slopes of one particle's RK4 steps."""
    return np.empty(d), np.empty(d), np.empty(d), np.empty(d), np.empty(d)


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
        y, k1, k2, k3, k4 = _rk4_scratch(d)
        for s in range(steps):
            _flow_velocity(flow_id, params, x, factors[s, 0], k1)
            _rk4_stage_point(y, x, 0.5 * dt, k1)
            _flow_velocity(flow_id, params, y, factors[s, 1], k2)
            _rk4_stage_point(y, x, 0.5 * dt, k2)
            _flow_velocity(flow_id, params, y, factors[s, 1], k3)
            _rk4_stage_point(y, x, dt, k3)
            _flow_velocity(flow_id, params, y, factors[s, 2], k4)
            _rk4_update(x, dt, k1, k2, k3, k4)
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
        y, k1, k2, k3, k4 = _rk4_scratch(d)
        for s in range(steps):
            t = t0 + s * dt
            f(x, t, k1)
            _rk4_stage_point(y, x, 0.5 * dt, k1)
            f(y, t + 0.5 * dt, k2)
            _rk4_stage_point(y, x, 0.5 * dt, k2)
            f(y, t + 0.5 * dt, k3)
            _rk4_stage_point(y, x, dt, k3)
            f(y, t + dt, k4)
            _rk4_update(x, dt, k1, k2, k3, k4)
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


@public
def double_gyre(A=0.1, epsilon=0.25, omega=2.0 * math.pi / 10.0):
    """The time-periodic double gyre (Shadden, Lekien & Marsden 2005, eq. 39) on [0,2]x[0,1].

    ``u = -pi A sin(pi f) cos(pi y)``, ``v = pi A cos(pi f) sin(pi y) df/dx`` with
    ``f(x, t) = a x^2 + (1 - 2 a) x`` and ``a = epsilon sin(omega t)``. The defaults are the
    paper's (and the FTLE literature's usual) parameters.
    """
    return AnalyticFlow("double_gyre", _DOUBLE_GYRE, (float(A), float(epsilon), float(omega)), 2)


@public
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


@public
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
    steps = _step_count(T, steps, dt)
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
    return _rk4_vectorised(velocity, x0, float(t0), h, steps)


def _step_count(T, steps, dt):
    """Equal RK4 steps over ``T``: ``steps`` as given, else ``ceil(|T| / dt)`` (dt 0.05)."""
    if steps is None:
        dt = 0.05 if dt is None else float(dt)
        if not dt > 0:
            raise ValueError(f"advect: dt must be positive, got {dt}")
        steps = max(1, math.ceil(abs(T) / dt - 1e-9))
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"advect: steps must be at least 1, got {steps}")
    return steps


def _rk4_vectorised(velocity, x0, t0, h, steps):
    """RK4 stepped from Python through a vectorised ``velocity(x, t)`` on ``(n, d)``."""
    x = x0.copy()
    for s in range(steps):
        t = t0 + s * h
        k1 = np.asarray(velocity(x, t))
        k2 = np.asarray(velocity(x + 0.5 * h * k1, t + 0.5 * h))
        k3 = np.asarray(velocity(x + 0.5 * h * k2, t + 0.5 * h))
        k4 = np.asarray(velocity(x + h * k3, t + h))
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
