"""The pair terms of the SPH equations, one function each, and the geometry they share.

A pair loop (a *sweep*) visits each neighbour ``b`` of a particle ``a`` once: it takes the
pair's geometry from :func:`pair_geometry` (whether the neighbour is inside the support,
whether it is fluid, the separation ``x_ab``, its length, ``W_ab`` and ``dW/dr / r``),
the two particles' states from
:func:`particle_state` and their relative motion from :func:`pair_motion`, and then sums
what each of its *terms* gives. A term is one plain Python function with one signature,

    ``term(sa, sb, pair, c, fields) -> value``

(``sa``, ``sb``: :func:`particle_state`; ``pair``: the tuple of :data:`PAIR_FIELDS`;
``c``: the :class:`Coefficients`; ``fields``: a record of per-particle arrays a term reads,
such as the correction matrix, or None), wrapped in a :class:`PairTerm` record that says
which sum (*channel*) its value enters, its *symmetry*, the switch that turns it on and
whether it acts between fluid particles only. A scheme is a tuple of these records
(:data:`PAPER`, :data:`DELTA`, :data:`CORRECTED`), which
:mod:`solver.backends.sweeps` fuses into one loop with register accumulators, gathered
(the CUDA backend; the CPU's parity mode) or each fluid pair visited once and added to
both particles (the CPU), from the same terms. Adding a term is one function here, one
entry in a scheme's tuple and its test (docs/method.md, "Pair terms").

Channels (the value is per unit mass of ``b``, unless it is a rate):

* ``gradient``: a scalar ``s``; ``dv_a/dt += m_b s grad_a W_ab`` (pressure, Monaghan's
  viscosity);
* ``velocity``: ``dv_a/dt += m_b s v_ab`` (Morris's viscosity);
* ``vector``: a 3-tuple ``e``; ``dv_a/dt += m_b e`` (the corrected pressure);
* ``xsph``: ``xsph_a -= eps m_b s v_ab`` (XSPH, eq. 26);
* ``rate``: the whole term of ``drho_a/dt`` (continuity, density diffusion).

Symmetry, what the one-visit (scatter) form does with ``b``'s share:

* :data:`ANTISYMMETRIC`: the pair's scalar ``s`` is the same for ``b`` while ``x_ab`` and
  ``v_ab`` change sign, so ``b`` receives ``-m_a`` times ``a``'s vector (Newton's third
  law), computed once;
* :data:`SYMMETRIC`: the formula holds for ``b`` with the roles swapped
  (:func:`swap_pair`), and is evaluated a second time so (continuity, diffusion);
* :data:`GATHER_ONLY`: neither (a term that reads ``a``'s correction matrix alone): only the
  gather can run it.

Every function is registered with :func:`solver.core.jit.sph_function` (inlined on the
CPU, compiled as a CUDA device function for the GPU): the two targets run one source.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .jit import sph_function
from .kernels import kernel_value_and_slope
from .linalg import sym_load
from .neighbours import minimum_image, neighbour
from .operators import corrected_kernel_gradient
from .physics import (
    artificial_viscosity_pair,
    continuity_pair,
    density_diffusion_pair,
    inverse_mean_density,
    laminar_viscosity_pair,
    xsph_pair,
)
from .schema import KIND_FLUID

ANTISYMMETRIC, SYMMETRIC, GATHER_ONLY = "antisymmetric", "symmetric", "gather only"
#: ``PairTerm.fluid_only`` of a term that acts only where ``b`` is not fluid (a wall).
WALLS_ONLY = "walls only"
CHANNELS = ("gradient", "velocity", "vector", "xsph", "rate")

#: The members of a term's ``pair`` tuple, in order: the separation ``x_ab`` (``d2 = 0``
#: in 2D), ``r^2``, ``W_ab``, ``grad = dW/dr / r``, ``v_ab``, ``v_ab . x_ab`` and
#: ``1 / rho_ab`` (:func:`solver.core.physics.inverse_mean_density`).
PAIR_FIELDS = ("d0", "d1", "d2", "r2", "w", "grad", "u0", "u1", "u2", "vdotx", "inv_rho_ab")

#: The members of :func:`particle_state`'s tuple.
STATE_FIELDS = ("index", "mass", "density", "pressure", "sound", "pressure_term",
                "v0", "v1", "v2")


class PairTerm(NamedTuple):
    """One term of a sweep: its ``function`` (``term(sa, sb, pair, c, fields)``), the
    ``channel`` its value enters (:data:`CHANNELS`), its ``symmetry``, the ``switch``
    (``switch(c) -> bool``, None: always on) and whether it acts only when ``b`` is fluid
    (``fluid_only`` True) or only when it is not (:data:`WALLS_ONLY`)."""

    name: str
    function: object
    channel: str
    symmetry: str
    switch: object
    fluid_only: bool | str


class Coefficients(NamedTuple):
    """The scalars the terms read: the smoothing length ``h``, Monaghan's ``alpha`` and
    ``beta``, the kinematic viscosity ``nu`` and Morris's regularisation ``eta2``, XSPH's
    ``xsph_eps``, the density diffusion ``diffusion = delta h c_s``, ``hydrostatic``
    (3-tuple, ``-rho0 g / c_s^2``: its product with ``x_ab`` is ``rho_ba^H``) and whether
    the sweep sums the density rate (``rate``)."""

    h: float
    alpha: float
    beta: float
    nu: float
    eta2: float
    xsph_eps: float
    diffusion: float
    hydrostatic: tuple
    rate: bool


# ---- what every sweep computes per pair ------------------------------------------------


@sph_function(inline=True)
def separation(position, a, b, periodic, length):
    """``(d0, d1, d2, r2)``: the minimum-image ``x_a - x_b`` (``d2 = 0`` in 2D) and its
    squared length."""
    d0 = minimum_image(position[a, 0] - position[b, 0], periodic[0], length[0])
    d1 = minimum_image(position[a, 1] - position[b, 1], periodic[1], length[1])
    d2 = 0.0
    r2 = d0 * d0 + d1 * d1
    if position.shape[1] == 3:
        d2 = minimum_image(position[a, 2] - position[b, 2], periodic[2], length[2])
        r2 += d2 * d2
    return d0, d1, d2, r2


@sph_function(inline=True)
def pair_separation(a, b, position, kind, periodic, length, kernel, half):
    """Neighbour ``b`` of ``a`` (``b = neighbour(nbr, a, j)``): ``(inside, fluid_b, d0, d1,
    d2, r2)``.

    ``inside`` is false beyond the kernel's support, for ``b = a``, and, with ``half``
    (the one-visit sweeps), for a fluid ``b < a``, whose pair is done from ``b``'s row;
    the separation (:func:`separation`; ``periodic`` and ``length`` of the
    ``NeighbourList``) is computed only where that last test passes. The arrays are the
    caller's locals, taken from their records once per particle: taken per pair, they cost
    the force sweep a third of its speed."""
    fluid_b = kind[b] == KIND_FLUID
    if half and fluid_b and b < a:
        return False, fluid_b, 0.0, 0.0, 0.0, 0.0
    d0, d1, d2, r2 = separation(position, a, b, periodic, length)
    inside = not (r2 >= 4.0 * kernel.h * kernel.h or r2 == 0.0)
    return inside, fluid_b, d0, d1, d2, r2


@sph_function(inline=True)
def neighbour_in_support(a, j, nbr, position, kind, periodic, length, kernel):
    """``(b, inside, d0, d1, d2, r)``: the ``j``-th neighbour of ``a`` in list ``nbr``
    (:func:`solver.core.neighbours.neighbour`), whether it is inside the support and not
    ``a`` (:func:`pair_separation`, every pair), ``x_ab`` and, inside, ``r = |x_ab|``: the
    prologue of the gathers that take the kernel's slope themselves."""
    b = neighbour(nbr, a, j)
    inside, _, d0, d1, d2, r2 = pair_separation(a, b, position, kind, periodic, length,
                                                kernel, False)
    return b, inside, d0, d1, d2, math.sqrt(r2) if inside else 0.0


@sph_function(inline=True)
def pair_geometry(a, b, position, kind, periodic, length, kernel, half):
    """Neighbour ``b`` of ``a``: ``(inside, fluid_b, d0, d1, d2, r2, w, grad)``,
    :func:`pair_separation` and, inside the support only, the kernel: ``W_ab =
    w_factor f(q)`` and ``grad = dW/dr / r = dw_factor / h f'(q)/q``, from one evaluation
    of :func:`solver.core.kernels.kernel_value_and_slope` (no division by ``r``)."""
    inside, fluid_b, d0, d1, d2, r2 = pair_separation(a, b, position, kind, periodic, length,
                                                      kernel, half)
    if not inside:
        return False, fluid_b, d0, d1, d2, r2, 0.0, 0.0
    inv_h = 1.0 / kernel.h  # loop-invariant: hoisted out of the caller's pair loop
    f, slope = kernel_value_and_slope(kernel.kernel_id, math.sqrt(r2) * inv_h)
    return (True, fluid_b, d0, d1, d2, r2, kernel.w_factor * f,
            kernel.dw_factor * inv_h * slope)


@sph_function(inline=True)
def particle_state(a, mass, density, pressure, sound, pressure_term, velocity):
    """What the terms read of particle ``a``, in the order of :data:`STATE_FIELDS`:
    ``(a, m, rho, p, c, p / rho^2, v0, v1, v2)`` (``v2 = 0`` in 2D), from the particle
    arrays (the caller's locals, as in :func:`pair_separation`). Read once per particle
    ``a`` and once per pair for ``b``; what no term reads is never loaded."""
    v2 = velocity[a, 2] if velocity.shape[1] == 3 else 0.0
    return (a, mass[a], density[a], pressure[a], sound[a], pressure_term[a], velocity[a, 0],
            velocity[a, 1], v2)


@sph_function(inline=True)
def pair_motion(sa, sb, d0, d1, d2):
    """``(u0, u1, u2, vdotx, inv_rho_ab)``: ``v_ab``, ``v_ab . x_ab`` and ``1 / rho_ab``
    (the one division per pair Monaghan's viscosity and XSPH share)."""
    u0 = sa[6] - sb[6]
    u1 = sa[7] - sb[7]
    u2 = sa[8] - sb[8]
    return u0, u1, u2, u0 * d0 + u1 * d1 + u2 * d2, inverse_mean_density(sa[2], sb[2])


@sph_function(inline=True)
def swap_pair(pair):
    """The pair seen from ``b``: ``x_ba = -x_ab`` and ``v_ba = -v_ab``; the rest is
    symmetric (the scatter form's second evaluation of a :data:`SYMMETRIC` term)."""
    d0, d1, d2, r2, w, grad, u0, u1, u2, vdotx, inv_rho_ab = pair
    return -d0, -d1, -d2, r2, w, grad, -u0, -u1, -u2, vdotx, inv_rho_ab


@sph_function(inline=True)
def hydrostatic_difference(c, d0, d1, d2):
    """``rho_ba^H = -rho0 g . x_ab / c_s^2``: the density difference between ``b`` and
    ``a`` that the hydrostatic pressure alone gives (Tait linearised, exact to
    ``O(g h / c_s^2)``; Fourtakas et al. 2019)."""
    hg = c.hydrostatic
    return hg[0] * d0 + hg[1] * d1 + hg[2] * d2


# ---- switches ---------------------------------------------------------------------------


@sph_function(inline=True)
def monaghan_on(c):
    """Monaghan's viscosity is on when ``alpha`` or ``beta`` is positive."""
    return c.alpha > 0.0 or c.beta > 0.0


@sph_function(inline=True)
def morris_on(c):
    """Morris's viscosity is on when ``nu`` is positive."""
    return c.nu > 0.0


@sph_function(inline=True)
def xsph_on(c):
    """XSPH is on when ``xsph_eps`` is positive."""
    return c.xsph_eps > 0.0


@sph_function(inline=True)
def rate_on(c):
    """The density-rate terms are on when the sweep sums the carried density's rate."""
    return c.rate


# ---- the terms (docs/method.md §1 and "Pair terms") -------------------------------------


@sph_function(inline=True)
def pressure_value(sa, sb, pair, c, fields):
    """Symmetric pressure (eq. 26's momentum equation), per unit mass of ``b``:
    ``-(p_a / rho_a^2 + p_b / rho_b^2)`` in front of ``grad_a W_ab``
    (:func:`solver.core.physics.pressure_pair` with the stored ``p / rho^2``)."""
    return -(sa[5] + sb[5])


@sph_function(inline=True)
def monaghan_av_value(sa, sb, pair, c, fields):
    """Monaghan (1992) artificial viscosity in front of ``grad_a W_ab``
    (:func:`solver.core.physics.artificial_viscosity_pair`)."""
    return artificial_viscosity_pair(1.0, pair[9], pair[3], c.h, sa[4], sb[4], pair[10],
                                     c.alpha, c.beta)


@sph_function(inline=True)
def morris_viscosity_value(sa, sb, pair, c, fields):
    """Morris, Fox & Zhu (1997) laminar viscosity in front of ``v_ab``
    (:func:`solver.core.physics.laminar_viscosity_pair`; ``x_ab . grad_a W_ab = grad
    r^2``)."""
    return laminar_viscosity_pair(1.0, sa[2], sb[2], c.nu, pair[3], pair[5] * pair[3],
                                  c.eta2)


@sph_function(inline=True)
def wall_no_slip_value(sa, sb, pair, c, fields):
    """No-slip at a wall neighbour ``b``: Morris's term once more, so that the wall's pair
    sums ``2 v_ab = v_a - (2 v_b - v_a)``, the viscous term against the mirrored ghost
    velocity ``2 v_w - v_a`` (Morris, Fox & Zhu 1997's mirror with equal distances; the
    pairwise form of Adami, Hu & Adams 2012's ``2 v_w - v~``). With the wall's own velocity
    alone the wall holds the fluid's shear at about half a spacing's slip (docs/method.md
    §1, "Walls")."""
    return morris_viscosity_value(sa, sb, pair, c, fields)


@sph_function(inline=True)
def xsph_value(sa, sb, pair, c, fields):
    """XSPH (26): ``W_ab / rho_ab`` in front of ``-eps m_b v_ab``
    (:func:`solver.core.physics.xsph_pair`)."""
    return xsph_pair(1.0, pair[10], pair[4])


@sph_function(inline=True)
def continuity_value(sa, sb, pair, c, fields):
    """Continuity: ``m_b v_ab . grad_a W_ab`` (:func:`solver.core.physics.continuity_pair`)."""
    return continuity_pair(sb[1], pair[9], pair[5])


@sph_function(inline=True)
def delta_diffusion_value(sa, sb, pair, c, fields):
    """delta-SPH density diffusion (Molteni & Colagrossi 2009) with the hydrostatic part
    removed (:func:`solver.core.physics.density_diffusion_pair`,
    :func:`hydrostatic_difference`)."""
    return density_diffusion_pair(sb[1], sa[2], sb[2],
                                  hydrostatic_difference(c, pair[0], pair[1], pair[2]),
                                  pair[5], c.diffusion)


@sph_function(inline=True)
def antuono_diffusion_value(sa, sb, pair, c, fields):
    """Antuono et al. (2010)'s full delta-SPH diffusion, the term of fluid neighbour ``b``:

    ``drho_a/dt += delta h c_s psi_ab . grad_a W_ab V_b``,
    ``psi_ab = 2 (rho_b - rho_a) x_ba / r^2 - (<grad rho>_a^L + <grad rho>_b^L)``,

    i.e. ``diffusion (2 (rho_a - rho_b) - (G_a + G_b) . x_ab) grad V_b``, with the
    renormalised density gradients ``G = <grad rho>^L`` of ``fields.grad_rho`` (N, 3)
    (``sum_b V_b (rho_b - rho_a) L_a grad_a W_ab``, as
    :func:`solver.backends.passes.shifting_gradients_at` writes it). The gradients cancel
    the first-order part of the density difference, so the term vanishes on a linear
    density field on any arrangement (the hydrostatic column included), where Molteni's
    form needs the hydrostatic correction."""
    g = fields.grad_rho
    a, b = sa[0], sb[0]
    slope = ((g[a, 0] + g[b, 0]) * pair[0] + (g[a, 1] + g[b, 1]) * pair[1]
             + (g[a, 2] + g[b, 2]) * pair[2])
    return c.diffusion * (2.0 * (sa[2] - sb[2]) - slope) * pair[5] * sb[1] / sb[2]


@sph_function(inline=True)
def corrected_pair_gradient(L, a, dwdr_over_r, d0, d1, d2):
    """``G_ab = L_a grad_a W_ab`` with ``grad_a W_ab = x_ab dW/dr / r`` (``d = x_ab``) and
    ``L_a`` the symmetric 3x3 block ``L[a]``
    (:func:`solver.core.operators.corrected_kernel_gradient`)."""
    return corrected_kernel_gradient(sym_load(L, a), dwdr_over_r, d0, d1, d2)


@sph_function(inline=True)
def cut_support_pressure_value(sa, sb, pair, c, fields):
    """The "corrected" scheme's pressure where ``a``'s support is cut
    (``fields.complete[a]`` is 0): the symmetric one (:func:`pressure_value`), whose
    kernel deficit holds a free surface at zero pressure; 0 elsewhere."""
    return 0.0 if fields.complete[sa[0]] > 0.0 else -(sa[5] + sb[5])


@sph_function(inline=True)
def corrected_pressure_value(sa, sb, pair, c, fields):
    """The "corrected" scheme's pressure where ``a``'s support is complete (Negi &
    Ramachandran 2022): ``-(p_b - p_a) / (rho_a rho_b) G_ab`` per unit mass of ``b``
    (``G_ab = L_a grad_a W_ab``, :func:`corrected_pair_gradient`), exact for a linear pressure
    on any arrangement; 0 where the support is cut."""
    a = sa[0]
    if fields.complete[a] <= 0.0:
        return 0.0, 0.0, 0.0
    G0, G1, G2 = corrected_pair_gradient(fields.matrix, a, pair[5], pair[0], pair[1], pair[2])
    dp = (sb[3] - sa[3]) / (sa[2] * sb[2])
    return -dp * G0, -dp * G1, -dp * G2


@sph_function(inline=True)
def corrected_continuity_value(sa, sb, pair, c, fields):
    """The "corrected" scheme's continuity: ``rho_a V_b v_ab . G_ab``, exact for a linear
    velocity on any arrangement."""
    G0, G1, G2 = corrected_pair_gradient(fields.matrix, sa[0], pair[5], pair[0], pair[1],
                                    pair[2])
    return sa[2] * (sb[1] / sb[2]) * (pair[6] * G0 + pair[7] * G1 + pair[8] * G2)


# ---- the term records and the schemes ---------------------------------------------------


pressure = PairTerm("pressure", pressure_value, "gradient", ANTISYMMETRIC, None, False)
monaghan_av = PairTerm("monaghan_av", monaghan_av_value, "gradient", ANTISYMMETRIC,
                       monaghan_on, False)
morris_viscosity = PairTerm("morris_viscosity", morris_viscosity_value, "velocity",
                            ANTISYMMETRIC, morris_on, False)
wall_no_slip = PairTerm("wall_no_slip", wall_no_slip_value, "velocity", ANTISYMMETRIC,
                        morris_on, WALLS_ONLY)
xsph = PairTerm("xsph", xsph_value, "xsph", ANTISYMMETRIC, xsph_on, True)
continuity = PairTerm("continuity", continuity_value, "rate", SYMMETRIC, rate_on, False)
delta_diffusion = PairTerm("delta_diffusion", delta_diffusion_value, "rate", SYMMETRIC,
                           rate_on, True)
antuono_diffusion = PairTerm("antuono_diffusion", antuono_diffusion_value, "rate",
                             SYMMETRIC, rate_on, True)
cut_support_pressure = PairTerm("cut_support_pressure", cut_support_pressure_value,
                                "gradient", GATHER_ONLY, None, False)
corrected_pressure = PairTerm("corrected_pressure", corrected_pressure_value, "vector",
                              GATHER_ONLY, None, False)
corrected_continuity = PairTerm("corrected_continuity", corrected_continuity_value, "rate",
                                GATHER_ONLY, None, False)

#: The paper's momentum equation and XSPH (eq. 26), its density summed (24).
PAPER = (pressure, monaghan_av, morris_viscosity, xsph)
#: The density rate of the "delta" scheme: continuity with Molteni-Colagrossi diffusion.
DELTA_RATE = (continuity, delta_diffusion)
#: The "delta" scheme's sweep: the paper's terms and the carried density's rate.
DELTA = PAPER + DELTA_RATE
#: The "corrected" scheme (Negi & Ramachandran 2022), with the mirrored no-slip wall
#: velocity: gather only.
CORRECTED = (cut_support_pressure, corrected_pressure, monaghan_av, morris_viscosity,
             wall_no_slip, xsph, corrected_continuity, delta_diffusion)
#: A scheme no scene selects yet: the paper's terms with Antuono's full delta-SPH
#: diffusion, which reads the renormalised density gradient (``fields.grad_rho``).
DELTA_ANTUONO = PAPER + (continuity, antuono_diffusion)
