"""The weakly compressible SPH equations, one scalar function per idea.

Equation numbers refer to the paper the project grows from, as ``docs/method.md`` §1
restates it. Notation: ``a`` is the particle being updated, ``b`` a neighbour,
``x_ab = x_a - x_b``, ``v_ab = v_a - v_b``, ``r = |x_ab|``, and
``grad_a W_ab = x_ab / r * dW/dr``. Each function returns a scalar that the pair loop
multiplies by a vector (``x_ab`` or ``v_ab``), so the same source serves 2D and 3D and
compiles for both numba targets (see :mod:`solver.core.jit`).
"""

from __future__ import annotations

import math

from .jit import sph_function


@sph_function
def power(x, exponent):
    """``x ** exponent``: by repeated squaring (at most 10 multiplications) when the
    exponent is a whole number from 0 to 16, such as Tait's ``gamma = 7`` and its sound
    speed's ``(gamma - 1) / 2 = 3``, else ``math.pow``. The equation of state runs once per
    particle and evaluation, and ``math.pow`` costs several times the multiplications.
    They round a few times instead of once: 2 ulps from NumPy's at x^7, within 8 up to
    x^16 (tests/solver_tests/test_physics.py), far below the weak compressibility's own
    error."""
    if 0.0 <= exponent <= 16.0 and exponent == math.floor(exponent):
        n = int(exponent)
        result = 1.0
        base = x
        while n > 0:
            if n & 1:
                result *= base
            base *= base
            n >>= 1
        return result
    return math.pow(x, exponent)


@sph_function
def tait_pressure(rho, rho0, tait_b, gamma, background):
    """Tait equation of state (25): ``p = B ((rho/rho0)^gamma - 1) + p_bg``.

    ``B = c_s^2 rho0 / gamma`` is passed precomputed as ``tait_b``; ``background`` is a
    constant background pressure (0 unless the scene declares one).
    """
    return tait_b * (power(rho / rho0, gamma) - 1.0) + background


@sph_function
def tait_density(p, rho0, tait_b, gamma, background):
    """Inverse of :func:`tait_pressure`: the density at which the fluid has pressure ``p``.

    Pressures below ``background - B`` (which no density reaches) give density 0.
    """
    ratio = 1.0 + (p - background) / tait_b
    if ratio <= 0.0:
        return 0.0
    return rho0 * ratio ** (1.0 / gamma)


@sph_function
def pressure_pair(m_b, p_a, rho_a, p_b, rho_b):
    """Symmetric SPH pressure force: ``dv_a/dt += -m_b (p_a/rho_a^2 + p_b/rho_b^2) grad_a W``.

    Returns the scalar in front of ``grad_a W_ab``. Being antisymmetric in a <-> b (with
    ``grad_a W_ab = -grad_b W_ba``), it conserves linear momentum exactly.
    """
    return -m_b * (p_a / (rho_a * rho_a) + p_b / (rho_b * rho_b))


@sph_function
def inverse_mean_density(rho_a, rho_b):
    """``1 / rho_ab``, ``rho_ab = (rho_a + rho_b) / 2``: the one division per pair that
    :func:`artificial_viscosity_pair` and :func:`xsph_pair` share."""
    return 2.0 / (rho_a + rho_b)


@sph_function
def artificial_viscosity_pair(m_b, vdotx, r2, h, c_a, c_b, inv_rho_ab, alpha, beta):
    """Monaghan (1992) artificial viscosity, the scalar in front of ``grad_a W_ab``.

    ``Pi_ab = (-alpha c_ab mu_ab + beta mu_ab^2) / rho_ab`` with
    ``mu_ab = h v_ab.x_ab / (r^2 + 0.01 h^2)`` for approaching pairs (``v_ab.x_ab < 0``)
    and 0 otherwise; ``dv_a/dt += -m_b Pi_ab grad_a W_ab``. ``inv_rho_ab`` is
    :func:`inverse_mean_density`, which the pair's XSPH term takes too.

    Written without a branch: a receding pair takes ``mu = 0`` and returns (minus) zero,
    so adding it changes nothing; an approaching pair gets ``m_b mu (alpha c_ab - beta mu)
    / rho_ab``, the same value to round-off. Half the pairs approach, at random, so a
    branch was mispredicted about every other pair (``benchmarks/solver_throughput.py``).
    """
    mu = h * min(vdotx, 0.0) / (r2 + 0.01 * h * h)
    c_ab = 0.5 * (c_a + c_b)
    return m_b * mu * (alpha * c_ab - beta * mu) * inv_rho_ab  # -m_b Pi_ab


@sph_function
def laminar_viscosity_pair(m_b, rho_a, rho_b, nu, r2, dwdr_r, eta2):
    """Morris, Fox & Zhu (1997) laminar viscosity, the scalar in front of ``v_ab``.

    ``dv_a/dt += m_b (mu_a + mu_b) / (rho_a rho_b) * (x_ab . grad_a W_ab) / (r^2 + eta^2) v_ab``
    with ``mu = rho nu``; ``x_ab . grad_a W_ab = r dW/dr``, passed as ``dwdr_r``. Negative
    (dW/dr < 0), so it damps relative motion; symmetric in a <-> b. ``eta2`` keeps the
    denominator away from zero: Morris's ``0.01 h^2`` in the paper scheme, which lowers
    the viscosity of the nearest pairs (``r ~ 0.7 h``) by about 2%; the "corrected" scheme
    takes ``1e-4 h^2`` (docs/method.md §1).
    """
    return m_b * nu * (rho_a + rho_b) / (rho_a * rho_b) * dwdr_r / (r2 + eta2)


@sph_function
def xsph_pair(m_b, inv_rho_ab, w):
    """XSPH (26): ``dx_a/dt = v_a + eps sum_b m_b / rho_ab (v_b - v_a) W_ab``.

    Returns ``m_b / rho_ab W_ab``, the scalar in front of ``(v_b - v_a)`` (times eps);
    ``inv_rho_ab`` is :func:`inverse_mean_density`.
    """
    return m_b * w * inv_rho_ab


@sph_function
def sound_speed(rho, rho0, c_s, gamma):
    """Local sound speed of the Tait fluid, ``c = c_s (rho/rho0)^((gamma-1)/2)``."""
    if rho <= 0.0:
        return c_s
    return c_s * power(rho / rho0, 0.5 * (gamma - 1.0))


@sph_function
def interpolation_weight(m_b, rho_b, w):
    """Weight ``V_b W_ab = (m_b / rho_b) W_ab`` of neighbour ``b`` in an SPH interpolation
    (Shepard-normalised by the sum of these weights for passive tracers)."""
    return m_b / rho_b * w


@sph_function
def continuity_pair(m_b, vdotx, grad):
    """Continuity equation, the term of neighbour ``b``:
    ``drho_a/dt += m_b v_ab . grad_a W_ab = m_b (v_ab . x_ab) dW/dr / r``, with
    ``grad = dW/dr / r`` (Monaghan 1992; the "delta" scheme integrates density with it
    instead of summing it). Symmetric in ``a <-> b``: ``b`` receives ``m_a`` times the
    same ``vdotx grad``."""
    return m_b * vdotx * grad


@sph_function
def density_diffusion_pair(m_b, rho_a, rho_b, hydrostatic_ba, grad, diffusion):
    """delta-SPH density diffusion (Molteni & Colagrossi 2009; Antuono et al. 2010), the
    term of fluid neighbour ``b``:

    ``drho_a/dt += delta h c_s psi_ab . grad_a W_ab V_b``,
    ``psi_ab = 2 (rho_ba - rho_ba^H) x_ba / r^2``, ``V_b = m_b / rho_b``,

    with ``rho_ba = rho_b - rho_a`` and ``x_ba . grad_a W_ab = -r dW/dr``, so the term is
    ``2 diffusion (rho_a - rho_b + rho_ba^H) dW/dr / r V_b`` (``diffusion = delta h c_s``,
    ``grad = dW/dr / r``). ``b``'s term is this one with ``a`` and ``b`` swapped
    (``rho_ab^H = -rho_ba^H``): the pair exchanges density in proportion to
    ``V_b`` and ``V_a``.
    ``hydrostatic_ba`` is the density difference the hydrostatic pressure alone gives
    between ``b`` and ``a`` (Fourtakas et al. 2019, as DualSPHysics ships it): diffusing
    only the dynamic part keeps a column at rest from drifting. It smooths the
    high-frequency density noise of the continuity equation and is second order in ``h``
    where the density is smooth (Antuono et al. 2010).
    """
    return 2.0 * diffusion * (rho_a - rho_b + hydrostatic_ba) * grad * m_b / rho_b
