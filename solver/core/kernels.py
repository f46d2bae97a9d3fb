"""SPH smoothing kernels, written once as plain scalar functions.

Every kernel here has compact support of radius ``RADIUS_SCALE[kernel] h`` (2 h for the
cubic spline and the Wendland functions, 3 h for the quintic spline and the Gaussians, as
PySPH's ``radius_scale``) and is written in terms of ``q = r / h``::

    W(r, h)     = sigma_d / h**d * f(q)
    dW/dr(r, h) = sigma_d / h**(d+1) * f'(q)

so that a pair loop computes ``f`` and ``f'`` and multiplies by a per-run constant. The
functions take only scalars and call only ``math``, which lets the same source be compiled
by ``numba.njit`` for the CPU loops and by ``numba.cuda.jit(device=True)`` for the GPU
kernels (see :mod:`solver.core.jit`). Each is PySPH 1.0b2's kernel of the same name
(``pysph.base.kernels``: ``f``, ``sigma_d`` and ``h`` alike, checked against PySPH's own
values and gradients in tests/solver_tests/test_kernels.py); docs/method.md §1 lists them.

Kernels are identified in compiled code by a small integer (``KERNEL_IDS``), because a
branch on an integer costs nothing next to a pair's arithmetic and keeps the compiled
loops cacheable. The super-Gaussian's shape depends on the dimension, so its 3D form has an
id of its own (:func:`shape_id`, which :class:`KernelConstants` uses).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .jit import sph_function

#: Kernel name -> integer id used inside compiled loops (for ``super_gaussian`` the 2D
#: shape's; :func:`shape_id` gives the 3D one).
KERNEL_IDS = {"wendland_c2": 0, "cubic_spline": 1, "wendland_c4": 2, "wendland_c6": 3,
              "quintic_spline": 4, "gaussian": 5, "super_gaussian": 6}

#: Id of the super-Gaussian's 3D shape ``exp(-q^2) (5/2 - q^2)``.
SUPER_GAUSSIAN_3D_ID = 7

#: Support radius in units of h of every kernel (PySPH's ``radius_scale``).
RADIUS_SCALE = {"wendland_c2": 2.0, "cubic_spline": 2.0, "wendland_c4": 2.0,
                "wendland_c6": 2.0, "quintic_spline": 3.0, "gaussian": 3.0,
                "super_gaussian": 3.0}

#: Support radius in units of h of the kernels the solver runs with (its neighbour lists,
#: ``smoothing_length`` and the periodic-box check assume it).
SUPPORT = 2.0

#: The kernels a solver scene may name (``kernel``): the two it has always run with. The
#: others are here for analysing other codes' output; Wendland C4 and C6 (support 2h) would
#: run in the solver as they are, but no solver test covers them yet.
SOLVER_KERNELS = ("wendland_c2", "cubic_spline")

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


def _check_kernel(kernel: str) -> None:
    if kernel not in KERNEL_IDS:
        raise ValueError(f"unknown kernel {kernel!r}; expected one of {sorted(KERNEL_IDS)}")


def normalisation(kernel: str, dimension: int) -> float:
    """The constant ``sigma_d`` of ``W = sigma_d / h^d f(q)``: PySPH 1.0b2's ``fac``.

    It makes ``W`` integrate to one over its support, except for the two Gaussians, which
    PySPH normalises over all space and truncates at ``3 h``: over the support they
    integrate to ``1 - e^-9`` (Gaussian, 2D), ``erf 3 - 6 e^-9 / sqrt(pi)`` (3D),
    ``1 + 8 e^-9`` (super-Gaussian, 2D) and ``erf 3 + 48 e^-9 / sqrt(pi)`` (3D), all
    within 5e-4 of one.
    """
    _check_kernel(kernel)
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension!r}")
    pi = math.pi
    table = {
        # Wendland (1995) C2 in the (1 - q/2)^4 (2q + 1) form, e.g. Dehnen & Aly (2012).
        "wendland_c2": (7.0 / (4.0 * pi), 21.0 / (16.0 * pi)),
        # Monaghan & Lattanzio (1985) M4 spline.
        "cubic_spline": (10.0 / (7.0 * pi), 1.0 / pi),
        # Wendland C4 and C6 in the same (1 - q/2) form (Dehnen & Aly 2012).
        "wendland_c4": (9.0 / (4.0 * pi), 495.0 / (256.0 * pi)),
        "wendland_c6": (78.0 / (28.0 * pi), 1365.0 / (512.0 * pi)),
        # Schoenberg's M6 quintic spline, support 3h (Liu & Liu 2010).
        "quintic_spline": (7.0 / (478.0 * pi), 1.0 / (120.0 * pi)),
        # pi^(-d/2), as PySPH (Liu & Liu 2010; Monaghan 1992 for the super-Gaussian).
        "gaussian": (1.0 / pi, pi ** -1.5),
        "super_gaussian": (1.0 / pi, pi ** -1.5),
    }
    return table[kernel][dimension - 2]


def shape_id(kernel: str, dimension: int) -> int:
    """The id of ``kernel``'s shape ``f(q)`` in ``dimension`` (the compiled loops' id)."""
    _check_kernel(kernel)
    if kernel == "super_gaussian" and dimension == 3:
        return SUPER_GAUSSIAN_3D_ID
    return KERNEL_IDS[kernel]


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


# -- PySPH's other kernels: Wendland C4 and C6 (support 2h), quintic spline and Gaussians (3h)


@sph_function
def wendland_c4(q):
    """Shape ``f(q) = (1 - q/2)^6 (35/12 q^2 + 3 q + 1)`` for ``q < 2``, else 0 (no branch,
    as :func:`wendland_c2`)."""
    t = max(1.0 - 0.5 * q, 0.0)
    t2 = t * t
    return t2 * t2 * t2 * ((35.0 / 12.0) * q * q + 3.0 * q + 1.0)


@sph_function
def wendland_c4_dq_over_q(q):
    """``f'(q) / q = -14/3 (1 + 5/2 q) (1 - q/2)^5`` for ``q < 2``, else 0."""
    t = max(1.0 - 0.5 * q, 0.0)
    t2 = t * t
    return (-14.0 / 3.0) * (1.0 + 2.5 * q) * t2 * t2 * t


@sph_function
def wendland_c6(q):
    """Shape ``f(q) = (1 - q/2)^8 (4 q^3 + 25/4 q^2 + 4 q + 1)`` for ``q < 2``, else 0."""
    t = max(1.0 - 0.5 * q, 0.0)
    t2 = t * t
    t4 = t2 * t2
    return t4 * t4 * (((4.0 * q + 6.25) * q + 4.0) * q + 1.0)


@sph_function
def wendland_c6_dq_over_q(q):
    """``f'(q) / q = -11/2 (1 - q/2)^7 (1 + 7/2 q + 4 q^2)`` for ``q < 2``, else 0."""
    t = max(1.0 - 0.5 * q, 0.0)
    t2 = t * t
    return -5.5 * t2 * t2 * t2 * t * ((4.0 * q + 3.5) * q + 1.0)


@sph_function
def quintic_spline(q):
    """Schoenberg's M6: ``f(q) = (3-q)^5 - 6 (2-q)^5 + 15 (1-q)^5``, each term only
    while its bracket is positive; 0 for ``q >= 3``."""
    if q >= 3.0:
        return 0.0
    t = 3.0 - q
    t2 = t * t
    f = t2 * t2 * t
    if q > 2.0:
        return f
    t = 2.0 - q
    t2 = t * t
    f -= 6.0 * t2 * t2 * t
    if q > 1.0:
        return f
    t = 1.0 - q
    t2 = t * t
    return f + 15.0 * t2 * t2 * t


@sph_function
def quintic_spline_dq(q):
    """``f'(q) = -5 (3-q)^4 + 30 (2-q)^4 - 75 (1-q)^4`` (terms as in
    :func:`quintic_spline`)."""
    if q >= 3.0:
        return 0.0
    t = 3.0 - q
    t2 = t * t
    d = -5.0 * t2 * t2
    if q > 2.0:
        return d
    t = 2.0 - q
    t2 = t * t
    d += 30.0 * t2 * t2
    if q > 1.0:
        return d
    t = 1.0 - q
    t2 = t * t
    return d - 75.0 * t2 * t2


@sph_function
def quintic_spline_dq_over_q(q):
    """``f'(q) / q``; for ``q <= 1`` the expanded ``-120 + 120 q^2 - 50 q^3`` (the three
    brackets' constant and quadratic terms cancel), finite at ``q = 0``."""
    if q > 1.0:
        return quintic_spline_dq(q) / q
    return -120.0 + q * q * (120.0 - 50.0 * q)


@sph_function
def gaussian(q):
    """Shape ``f(q) = exp(-q^2)`` for ``q < 3``, else 0 (PySPH's truncation)."""
    if q >= 3.0:
        return 0.0
    return math.exp(-q * q)


@sph_function
def gaussian_dq_over_q(q):
    """``f'(q) / q = -2 exp(-q^2)`` for ``q < 3``, else 0."""
    if q >= 3.0:
        return 0.0
    return -2.0 * math.exp(-q * q)


@sph_function
def super_gaussian(q, half_dimension):
    """Monaghan's (1992) super-Gaussian ``f(q) = exp(-q^2) (1 + d/2 - q^2)`` for
    ``q < 3``, else 0 (``half_dimension = d/2``); negative beyond ``q^2 = 1 + d/2``."""
    if q >= 3.0:
        return 0.0
    q2 = q * q
    return math.exp(-q2) * (1.0 + half_dimension - q2)


@sph_function
def super_gaussian_dq_over_q(q, half_dimension):
    """``f'(q) / q = (2 q^2 - d - 4) exp(-q^2)`` for ``q < 3``, else 0."""
    if q >= 3.0:
        return 0.0
    q2 = q * q
    return (2.0 * q2 - 2.0 * half_dimension - 4.0) * math.exp(-q2)


@sph_function
def other_shape(kernel_id, q):
    """``f(q)`` of the kernels with ids 2 to 7 (kept out of :func:`kernel_shape`, so that
    its Wendland C2 and cubic branches compile as before)."""
    if kernel_id == 2:
        return wendland_c4(q)
    if kernel_id == 3:
        return wendland_c6(q)
    if kernel_id == 4:
        return quintic_spline(q)
    if kernel_id == 5:
        return gaussian(q)
    if kernel_id == 6:
        return super_gaussian(q, 1.0)
    return super_gaussian(q, 1.5)


@sph_function
def other_shape_dq_over_q(kernel_id, q):
    """``f'(q) / q`` of the kernels with ids 2 to 7."""
    if kernel_id == 2:
        return wendland_c4_dq_over_q(q)
    if kernel_id == 3:
        return wendland_c6_dq_over_q(q)
    if kernel_id == 4:
        return quintic_spline_dq_over_q(q)
    if kernel_id == 5:
        return gaussian_dq_over_q(q)
    if kernel_id == 6:
        return super_gaussian_dq_over_q(q, 1.0)
    return super_gaussian_dq_over_q(q, 1.5)


@sph_function
def other_shape_dq(kernel_id, q):
    """``f'(q)`` of the kernels with ids 2 to 7: ``q f'(q)/q``, except the quintic
    spline's, whose direct form has no cancellation near ``q = 1``."""
    if kernel_id == 4:
        return quintic_spline_dq(q)
    return q * other_shape_dq_over_q(kernel_id, q)


# -- dispatch on the kernel id: the solver's two kernels, and every kernel


@sph_function
def kernel_shape(kernel_id, q):
    """``f(q)`` of the solver's kernel with id ``kernel_id`` (``SOLVER_KERNELS``: 0 Wendland
    C2, else the cubic spline). Its pair loops call these two-kernel forms, whose compiled
    code is what it was before the other kernels came; :func:`kernel_shape_any` takes
    every id."""
    if kernel_id == 0:
        return wendland_c2(q)
    return cubic_spline(q)


@sph_function
def kernel_shape_dq(kernel_id, q):
    """``f'(q)`` of the solver's kernel with id ``kernel_id`` (as :func:`kernel_shape`)."""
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
    the VGT sums of 1M particles). The solver's kernels (as :func:`kernel_shape`)."""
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
    ``grad_a W_ab = dw_factor / h f'(q)/q x_ab``, with no division by ``r``. The solver's
    kernels (as :func:`kernel_shape`)."""
    if kernel_id == 0:
        return wendland_c2_value_and_slope(q)
    return cubic_spline(q), cubic_spline_dq_over_q(q)


# The analysis' forms take every id: the solver's two kernels called directly (one call
# deep, as the pair loops had them), the others through ``other_*``.


@sph_function
def kernel_shape_any(kernel_id, q):
    """``f(q)`` of any kernel: ``kernel_id`` from :func:`shape_id` (``KernelConstants``).
    What the analysis' pair loops call (flowstruct's VGT and interpolation)."""
    if kernel_id == 0:
        return wendland_c2(q)
    return cubic_spline(q) if kernel_id == 1 else other_shape(kernel_id, q)


@sph_function
def kernel_shape_dq_any(kernel_id, q):
    """``f'(q)`` of any kernel (as :func:`kernel_shape_any`)."""
    if kernel_id == 0:
        return wendland_c2_dq(q)
    return cubic_spline_dq(q) if kernel_id == 1 else other_shape_dq(kernel_id, q)


@sph_function
def kernel_shape_dq_over_q_any(kernel_id, q):
    """``f'(q) / q`` of any kernel (as :func:`kernel_shape_any`), finite at ``q = 0``."""
    if kernel_id == 0:
        return wendland_c2_dq_over_q(q)
    return cubic_spline_dq_over_q(q) if kernel_id == 1 else other_shape_dq_over_q(kernel_id, q)


@sph_function
def kernel_value_and_slope_any(kernel_id, q):
    """``(f(q), f'(q) / q)`` of any kernel (as :func:`kernel_shape_any`)."""
    if kernel_id < 2:
        return kernel_value_and_slope(kernel_id, q)
    return other_shape(kernel_id, q), other_shape_dq_over_q(kernel_id, q)


class KernelConstants:
    """Per-run kernel constants, so compiled loops get plain scalars.

    Attributes
    ----------
    kernel_id : int
        The shape's id in compiled code (:func:`shape_id`).
    h : float
        Smoothing length [m].
    radius_scale : float
        Support radius in units of h (``RADIUS_SCALE``: 2 or 3).
    support : float
        ``radius_scale h`` [m].
    support2 : float
        ``support^2`` [m2], formed as ``radius_scale^2 h h`` (for scale 2 the ``4 h h``
        the pair loops formed before, to the bit).
    w_factor : float
        ``sigma_d / h^d``: ``W = w_factor * f(q)``.
    dw_factor : float
        ``sigma_d / h^(d+1)``: ``dW/dr = dw_factor * f'(q)``.
    """

    def __init__(self, kernel: str, h: float, dimension: int):
        _check_kernel(kernel)
        if not h > 0:
            raise ValueError(f"smoothing length must be > 0, got {h!r}")
        sigma = normalisation(kernel, dimension)
        self.kernel = kernel
        self.kernel_id = shape_id(kernel, dimension)
        self.h = float(h)
        self.dimension = int(dimension)
        self.radius_scale = RADIUS_SCALE[kernel]
        self.support = self.radius_scale * self.h
        self.support2 = self.radius_scale * self.radius_scale * self.h * self.h
        self.w_factor = sigma / self.h**dimension
        self.dw_factor = sigma / self.h ** (dimension + 1)

    def value(self, r):
        """W(r) for scalar or numpy ``r`` (for analysis code and tests; not a hot path)."""
        import numpy as np

        q = np.asarray(r, dtype=float) / self.h
        f = np.vectorize(lambda x: kernel_shape_any(self.kernel_id, x), otypes=[float])
        return self.w_factor * f(q)

    def gradient_magnitude(self, r):
        """dW/dr for scalar or numpy ``r``."""
        import numpy as np

        q = np.asarray(r, dtype=float) / self.h
        f = np.vectorize(lambda x: kernel_shape_dq_any(self.kernel_id, x), otypes=[float])
        return self.dw_factor * f(q)


class PairKernel(NamedTuple):
    """The one kernel record compiled pair loops take (the solver's passes, flowstruct's
    VGT, smoothing and interpolation): :class:`KernelConstants` as scalars.

    ``W = w_factor f(q)``, ``dW/dr = dw_factor f'(q)`` and ``dW/dr / r = dw_over_h
    f'(q)/q`` with ``q = r inv_h``; ``support2 = (radius_scale h)^2``. Built by
    :func:`pair_kernel`.
    """

    kernel_id: int
    h: float
    inv_h: float
    support2: float
    w_factor: float
    dw_factor: float
    dw_over_h: float


def pair_kernel(k: KernelConstants, gradient_moment: float = 1.0) -> PairKernel:
    """The :class:`PairKernel` of ``k``; ``dW/dr`` divided by ``gradient_moment`` (the
    solver's lattice normalisation, :func:`lattice_gradient_moment`; 1 for the analysis).
    Each constant is the expression its loops formed before (``dw_factor / h`` as
    ``dw_factor * (1 / h)``), so their sums are unchanged to the bit."""
    inv_h = 1.0 / k.h
    dw_factor = float(k.dw_factor) if gradient_moment == 1.0 else k.dw_factor / gradient_moment
    return PairKernel(int(k.kernel_id), float(k.h), inv_h, float(k.support2),
                      float(k.w_factor), dw_factor, dw_factor * inv_h)
