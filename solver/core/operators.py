"""The SPH operators, written once for the solver and the analysis.

docs/method.md, "SPH operators", defines them and the correction's validity rule.

With ``V_b = m_b / rho_b``, ``x_ab = x_a - x_b`` and ``grad_a W_ab = dW/dr x_ab / r``:

* interpolation: ``<f>_a = sum_b V_b f_b W_ab``, Shepard-normalised by ``sum_b V_b W_ab``
  (:func:`shepard`; the solver's tracers, flowstruct's points);
* gradient, eq. 27 of the paper: ``(grad f)_a = sum_b V_b (f_b - f_a) (x) grad_a W_ab``
  (:func:`gradient_pair`);
* moment (renormalisation) matrix ``M_a = sum_b V_b x_ba (x) grad_a W_ab`` (Bonet & Lok
  1999; Randles & Libersky 1996), symmetric for a radial kernel (:func:`moment_pair`);
* corrected gradient: eq. 27 times ``L_a = M_a^-1`` (:func:`corrected_gradient`,
  :func:`corrected_kernel_gradient`), exact for every linear field on any arrangement
  where ``M_a`` is invertible.

One validity rule decides where ``M_a`` is inverted (:func:`moment_valid`), for the
solver's corrected scheme and for flowstruct's VGT alike: ``det M > MOMENT_SHAPE_MIN
(tr M / d)^d``. Elsewhere ``L_a`` is the identity, the plain kernel gradient of eq. 27.

The functions take and return scalars and tuples (the layouts of :mod:`solver.core.linalg`)
so that a pair loop keeps its sums in registers on both targets; the loops themselves, which
read their own neighbour lists and records, stay with their callers.
"""

from __future__ import annotations

from .jit import sph_function
from .linalg import (
    mat_times_sym,
    sym_add_outer,
    sym_det,
    sym_identity,
    sym_inverse,
    sym_smallest_eigenvalue,
    sym_times_vector,
    sym_trace,
)

#: The validity rule's threshold: ``M_a`` is inverted where ``det M > MOMENT_SHAPE_MIN
#: (tr M / d)^d``. The ratio is ``(geometric / arithmetic mean of the eigenvalues)^d``, 1
#: for an isotropic support, 0.89 at a flat free surface in 2D (eigenvalues 1 and 1/2), and
#: 0.1 at an eigenvalue ratio of 38 in 2D (in 3D: 32 for eigenvalues 1, 1, 1/32, and 13 for
#: 1, 1/13, 1/13): the solver's rule since its corrected scheme came, which keeps its free
#: surfaces stable (tests/solver_tests/test_scheme.py), now the analysis' too.
MOMENT_SHAPE_MIN = 0.1

#: The smallest eigenvalue of ``M_a`` from which a particle's support counts as complete
#: (:func:`support_complete`; 1 inside the fluid, about 0.5 at a flat free surface): Marrone
#: et al. (2010) mark the particles below 0.75 as near the surface. The solver's corrected
#: scheme uses it to choose the pressure force.
COMPLETE_SUPPORT = 0.75


@sph_function(inline=True)
def moment_pair(m, volume_dwdr_over_r, d0, d1, d2):
    """``M_a`` plus neighbour ``b``'s term ``V_b x_ba (x) grad_a W_ab = -V_b dW/dr / r
    x_ab (x) x_ab`` (symmetric 6-tuple, :mod:`solver.core.linalg`).

    Parameters
    ----------
    m : tuple of 6 float
        The sum so far (start from zeros).
    volume_dwdr_over_r : float
        ``V_b dW/dr (r_ab) / r_ab`` (negative inside the support of a decreasing kernel).
    d0, d1, d2 : float
        ``x_ab`` (``d2 = 0`` in 2D), minimum image on periodic axes.
    """
    return sym_add_outer(m, -volume_dwdr_over_r, d0, d1, d2)


@sph_function(inline=True)
def moment_valid(m, det, dim):
    """The one validity rule of the correction (docs/method.md, "SPH operators"): whether
    ``M_a`` (the symmetric 6-tuple ``m`` with determinant ``det``) is inverted.

    ``det M > MOMENT_SHAPE_MIN (tr M / d)^d``. Invariant under ``M -> c M`` (a scaled
    volume or kernel) and, ``M`` being dimensionless, under any change of length unit; it
    measures the shape of the neighbourhood, not how full it is. False for an isolated
    particle (``M = 0``), collinear (coplanar in 3D) neighbours (``det M = 0``), an
    indefinite ``M`` (``det M < 0``) and any NaN.
    """
    if dim == 3:
        scale = sym_trace(m, 3) / 3.0
        return det > MOMENT_SHAPE_MIN * scale * scale * scale
    scale = 0.5 * sym_trace(m, 2)
    return det > MOMENT_SHAPE_MIN * scale * scale


@sph_function(inline=True)
def moment_inverse(m, dim):
    """``(valid, L_a)``: whether ``M_a`` passes :func:`moment_valid`, and ``L_a = M_a^-1``
    where it does, else the identity (eq. 27 uncorrected), as a symmetric 6-tuple (2D: the
    identity in z, the solver's layout)."""
    det = sym_det(m, dim)
    if moment_valid(m, det, dim):
        return True, sym_inverse(m, det, dim)
    return False, sym_identity()


@sph_function(inline=True)
def support_complete(m, dim):
    """Whether the smallest eigenvalue of ``M_a`` reaches :data:`COMPLETE_SUPPORT`: the
    kernel support is full (Marrone et al. 2010's free-surface test)."""
    return sym_smallest_eigenvalue(m, dim) >= COMPLETE_SUPPORT


@sph_function(inline=True)
def corrected_kernel_gradient(L, dwdr_over_r, d0, d1, d2):
    """``G_ab = L_a grad_a W_ab`` with ``grad_a W_ab = dW/dr / r x_ab``: the kernel
    gradient of the corrected operators (the solver's pressure force, continuity and
    shifting), a 3-tuple."""
    return sym_times_vector(L, dwdr_over_r * d0, dwdr_over_r * d1, dwdr_over_r * d2)


@sph_function(inline=True)
def gradient_pair(t, f0, f1, f2, g0, g1, g2, dim):
    """Eq. 27's sum plus one pair: ``T + (f_b - f_a) (x) V_b grad_a W_ab`` for the
    row-major 9-tuple ``t``, the difference ``(f0, f1, f2) = f_b - f_a`` of a vector field
    and ``(g0, g1, g2) = V_b grad_a W_ab`` (``T[i, j]`` is ``d f_i / d x_j``; in 2D the
    upper-left 2x2)."""
    if dim == 2:
        return (t[0] + f0 * g0, t[1] + f0 * g1, t[2], t[3] + f1 * g0, t[4] + f1 * g1,
                t[5], t[6], t[7], t[8])
    return (t[0] + f0 * g0, t[1] + f0 * g1, t[2] + f0 * g2,
            t[3] + f1 * g0, t[4] + f1 * g1, t[5] + f1 * g2,
            t[6] + f2 * g0, t[7] + f2 * g1, t[8] + f2 * g2)


@sph_function(inline=True)
def corrected_gradient(t, L, dim):
    """The corrected gradient ``T L_a = T M_a^-1`` of eq. 27's sum ``T`` (row-major
    9-tuple; ``L`` from :func:`moment_inverse`): for ``f = f0 + G x`` eq. 27 gives
    ``T = G M_a`` on any arrangement, so this is ``G`` to round-off."""
    return mat_times_sym(t, L, dim)


@sph_function(inline=True)
def shepard(weighted_sum, weight_sum):
    """The Shepard-normalised interpolation ``sum_b V_b f_b W_ab / sum_b V_b W_ab``; 0 where
    no neighbour has weight (a lone tracer stops, as the solver's do)."""
    return weighted_sum / weight_sum if weight_sum > 0.0 else 0.0
