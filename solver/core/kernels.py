"""SPH smoothing kernels, written once as plain scalar functions.

Every kernel here has compact support of radius ``2 h`` and is written in terms of
``q = r / h`` in ``[0, 2]``::

    W(r, h)     = sigma_d / h**d * f(q)
    dW/dr(r, h) = sigma_d / h**(d+1) * f'(q)

so that a pair loop computes ``f`` and ``f'`` and multiplies by a per-run constant. The
functions take only scalars and call only ``math``, which lets the same source be compiled
by ``numba.njit`` for the CPU loops and by ``numba.cuda.jit(device=True)`` for the GPU
kernels (see :mod:`solver.core.jit`).

Kernels are identified in compiled code by a small integer (``KERNEL_IDS``), because a
branch on an integer costs nothing next to a pair's arithmetic and keeps the compiled
loops cacheable.
"""

from __future__ import annotations

import math

from .jit import sph_function

#: Kernel name -> integer id used inside compiled loops.
KERNEL_IDS = {"wendland_c2": 0, "cubic_spline": 1}

#: Support radius in units of h, for every kernel here.
SUPPORT = 2.0

#: Default target neighbour counts (particles inside the support, self included, on a
#: lattice). 55 in 3D follows the paper (docs/method.md §1, h ~ 1.18 dx). In 2D the same h/dx
#: would give 18, but with so few neighbours still water develops a slowly growing
#: layer-pairing mode at the free surface (measured: mean speed 4e-4 -> 7e-3 m/s over 1 s);
#: 24 (h ~ 1.38 dx) settles instead, so 24 is the 2D default.
DEFAULT_NEIGHBOURS = {2: 24.0, 3: 55.0}


def smoothing_length(spacing: float, neighbours: float, dimension: int) -> float:
    """Smoothing length h for a lattice of spacing ``dx`` holding ``neighbours`` particles
    inside the kernel support (a disc or ball of radius 2 h).

    3D: ``N = (4/3) pi (2h)^3 / dx^3``  ->  ``h = dx/2 (3N / 4pi)^(1/3)``;
    2D: ``N = pi (2h)^2 / dx^2``        ->  ``h = dx/2 sqrt(N / pi)``.
    """
    if dimension == 3:
        return 0.5 * spacing * (3.0 * neighbours / (4.0 * math.pi)) ** (1.0 / 3.0)
    if dimension == 2:
        return 0.5 * spacing * math.sqrt(neighbours / math.pi)
    raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")


def lattice_volume(kernel: str, h: float, spacing: float, dimension: int) -> float:
    """The particle volume ``V`` for which summation density is exact on a full lattice.

    On a square (cubic) lattice of spacing ``dx`` the sum ``dx^d sum_b W_ab`` is not exactly
    one: for Wendland C2 with h ~ 1.2 dx it is about 1.03 in 2D. Since the Tait EOS turns a
    1 % density error into ``gamma c_s^2 rho0 / 100`` of pressure, particle masses are set
    from ``V = 1 / sum_b W_ab`` (``rho = rho0`` on the initial lattice) rather than ``dx^d``.
    """
    k = KernelConstants(kernel, h, dimension)
    m = math.ceil(k.support / spacing) + 1
    import numpy as np

    axis = np.arange(-m, m + 1) * spacing
    grid = np.meshgrid(*([axis] * dimension), indexing="ij")
    r = np.sqrt(sum(g * g for g in grid)).ravel()
    return 1.0 / float(np.sum(k.value(r[r < k.support])))


def lattice_gradient_moment(kernel: str, h: float, spacing: float, dimension: int) -> float:
    """``M = -(1/d) sum_b V x_ab . grad_a W_ab`` over a full lattice (1 in the continuum).

    An SPH gradient of a linear field on the lattice is ``M`` times the exact gradient: for
    Wendland C2 with h ~ 1.2 dx, M = 0.947 in 2D and 0.970 in 3D, so hydrostatic pressure
    would have to exceed ``rho0 g H`` by 5% (2D) to hold the water up. The solver divides
    dW/dr by ``M`` (a constant, so every pair force stays antisymmetric and momentum stays
    conserved), which makes pressure gradients exact on the initial lattice.
    """
    k = KernelConstants(kernel, h, dimension)
    volume = lattice_volume(kernel, h, spacing, dimension)
    m = math.ceil(k.support / spacing) + 1
    import numpy as np

    axis = np.arange(-m, m + 1) * spacing
    grid = np.meshgrid(*([axis] * dimension), indexing="ij")
    r = np.sqrt(sum(g * g for g in grid)).ravel()
    r = r[(r > 0) & (r < k.support)]
    return float(-np.sum(volume * r * k.gradient_magnitude(r)) / dimension)


def normalisation(kernel: str, dimension: int) -> float:
    """The constant ``sigma_d`` so that ``W = sigma_d / h^d f(q)`` integrates to one."""
    if kernel == "wendland_c2":
        # Wendland (1995) C2 in the (1 - q/2)^4 (2q + 1) form, e.g. Dehnen & Aly (2012).
        return {2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)}[dimension]
    if kernel == "cubic_spline":
        # Monaghan & Lattanzio (1985) M4 spline.
        return {2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}[dimension]
    raise ValueError(f"unknown kernel {kernel!r}; expected one of {sorted(KERNEL_IDS)}")


@sph_function
def wendland_c2(q):
    """Shape ``f(q) = (1 - q/2)^4 (2q + 1)`` for ``q < 2``, else 0.

    Without a branch (``t = max(1 - q/2, 0)`` is 0 outside the support): a pair loop can
    then sum over every list entry, where a test of the support, false at random for the
    entries in the Verlet skin, cost more than the arithmetic it skipped
    (benchmarks/solver_throughput.py).
    """
    t = max(1.0 - 0.5 * q, 0.0)
    t2 = t * t
    return t2 * t2 * (2.0 * q + 1.0)


@sph_function
def wendland_c2_dq(q):
    """Derivative ``f'(q) = -5 q (1 - q/2)^3`` for ``q < 2``, else 0 (no branch, as
    :func:`wendland_c2`)."""
    t = max(1.0 - 0.5 * q, 0.0)
    return -5.0 * q * t * t * t


@sph_function
def cubic_spline(q):
    """Shape ``f(q) = 1 - 3/2 q^2 + 3/4 q^3`` (q < 1), ``(2 - q)^3 / 4`` (1 <= q < 2)."""
    if q >= 2.0:
        return 0.0
    if q >= 1.0:
        t = 2.0 - q
        return 0.25 * t * t * t
    return 1.0 - 1.5 * q * q + 0.75 * q * q * q


@sph_function
def cubic_spline_dq(q):
    """Derivative ``f'(q) = -3 q + 9/4 q^2`` (q < 1), ``-3/4 (2 - q)^2`` (1 <= q < 2)."""
    if q >= 2.0:
        return 0.0
    if q >= 1.0:
        t = 2.0 - q
        return -0.75 * t * t
    return -3.0 * q + 2.25 * q * q


@sph_function
def kernel_shape(kernel_id, q):
    """``f(q)`` of the kernel with id ``kernel_id`` (see ``KERNEL_IDS``)."""
    if kernel_id == 0:
        return wendland_c2(q)
    return cubic_spline(q)


@sph_function
def kernel_shape_dq(kernel_id, q):
    """``f'(q)`` of the kernel with id ``kernel_id`` (see ``KERNEL_IDS``)."""
    if kernel_id == 0:
        return wendland_c2_dq(q)
    return cubic_spline_dq(q)


@sph_function
def wendland_c2_dq_over_q(q):
    """``f'(q) / q = -5 (1 - q/2)^3`` for ``q < 2``, else 0 (finite at ``q = 0``; no
    branch, as :func:`wendland_c2`)."""
    t = max(1.0 - 0.5 * q, 0.0)
    return -5.0 * t * t * t


@sph_function
def cubic_spline_dq_over_q(q):
    """``f'(q) / q = -3 + 9/4 q`` (q < 1), ``-3/4 (2 - q)^2 / q`` (1 <= q < 2)."""
    if q >= 2.0:
        return 0.0
    if q >= 1.0:
        t = 2.0 - q
        return -0.75 * t * t / q
    return -3.0 + 2.25 * q


@sph_function
def kernel_shape_dq_over_q(kernel_id, q):
    """``f'(q) / q``, so that ``grad_a W_ab = dw_factor / h f'(q)/q (x_a - x_b)``
    needs no division by ``r`` per pair (Wendland C2's is a polynomial: 0.5 -> 0.42 s for
    the VGT sums of 1M particles)."""
    if kernel_id == 0:
        return wendland_c2_dq_over_q(q)
    return cubic_spline_dq_over_q(q)


@sph_function
def wendland_c2_value_and_slope(q):
    """``(f(q), f'(q) / q)`` of Wendland C2 from one ``t = max(1 - q/2, 0)``."""
    t = max(1.0 - 0.5 * q, 0.0)
    t3 = t * t * t
    return t3 * t * (2.0 * q + 1.0), -5.0 * t3


@sph_function
def kernel_value_and_slope(kernel_id, q):
    """``(f(q), f'(q) / q)`` of the kernel with id ``kernel_id``: what a pair that needs
    both ``W`` and ``grad W`` (the force pass's XSPH and pressure terms) computes once.
    ``grad_a W_ab = dw_factor / h f'(q)/q x_ab``, with no division by ``r``."""
    if kernel_id == 0:
        return wendland_c2_value_and_slope(q)
    return cubic_spline(q), cubic_spline_dq_over_q(q)


class KernelConstants:
    """Per-run kernel constants, so compiled loops get plain scalars.

    Attributes
    ----------
    kernel_id : int
    h : float
        Smoothing length [m].
    support : float
        ``2 h`` [m].
    w_factor : float
        ``sigma_d / h^d``: ``W = w_factor * f(q)``.
    dw_factor : float
        ``sigma_d / h^(d+1)``: ``dW/dr = dw_factor * f'(q)``.
    """

    def __init__(self, kernel: str, h: float, dimension: int):
        if kernel not in KERNEL_IDS:
            raise ValueError(f"unknown kernel {kernel!r}; expected one of {sorted(KERNEL_IDS)}")
        if not h > 0:
            raise ValueError(f"smoothing length must be > 0, got {h!r}")
        sigma = normalisation(kernel, dimension)
        self.kernel = kernel
        self.kernel_id = KERNEL_IDS[kernel]
        self.h = float(h)
        self.dimension = int(dimension)
        self.support = SUPPORT * self.h
        self.w_factor = sigma / self.h**dimension
        self.dw_factor = sigma / self.h ** (dimension + 1)

    def value(self, r):
        """W(r) for scalar or numpy ``r`` (for analysis code and tests; not a hot path)."""
        import numpy as np

        q = np.asarray(r, dtype=float) / self.h
        f = np.vectorize(lambda x: kernel_shape(self.kernel_id, x), otypes=[float])
        return self.w_factor * f(q)

    def gradient_magnitude(self, r):
        """dW/dr for scalar or numpy ``r``."""
        import numpy as np

        q = np.asarray(r, dtype=float) / self.h
        f = np.vectorize(lambda x: kernel_shape_dq(self.kernel_id, x), otypes=[float])
        return self.dw_factor * f(q)
