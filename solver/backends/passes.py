"""The per-particle bodies of the pair loops, written once for both backends.

Each function here computes what one particle ``a`` gathers from its neighbours ``b`` in
one pass and writes it into that particle's rows. It is a plain Python function of the
particle index and a few records (below), registered with
:func:`solver.core.jit.sph_function`: numba compiles it for the CPU, where
:mod:`solver.backends.cpu` calls it from a ``numba.prange`` loop, and
:func:`solver.core.jit.cuda_device_functions` compiles the same source as a CUDA device
function, which :mod:`solver.backends.cuda_kernels` calls from one thread per particle.
The two targets therefore run the same operations in the same order (bitwise equal under
the CUDA simulator, tests/solver_tests/test_cuda_backend.py). The pair sweeps of the
momentum and density equations are not written here: each is fused from a scheme's tuple
of pair terms (:mod:`solver.core.pair_terms`) by :mod:`solver.backends.sweeps`, gathered
per particle (:func:`forces_at`, :func:`continuity_at`, :func:`corrected_forces_at`; the
CUDA backend, and the CPU's parity mode :mod:`solver.backends.cpu_gather`) or with each
fluid pair visited once and added to both particles (:func:`forces_half_at`; the CPU,
which so does half the pair evaluations), and the summation density likewise
(:func:`density_at`, :func:`density_half_at`, one state formula
:func:`store_density_and_pressure`). The two forms sum the same terms in another order:
equal to round-off; the CPU's gathers give the simulator's bits
(tests/solver_tests/test_pair_terms.py). The neighbours are read through
:func:`solver.core.neighbours.neighbour`, whose CUDA variant reads the device's
transposed list.

The pair physics comes from :mod:`solver.core.physics` and :mod:`solver.core.kernels`
(eqs. 24-26; ``docs/method.md`` §1). Particle kinds are those of :mod:`solver.core.schema`:
a body returns at once for a particle of another kind.

Records: NamedTuples of arrays and scalars, which numba's CPU target and numba.cuda both
take as arguments (a CUDA launch flattens a tuple into its members). The arrays are NumPy
arrays for the CPU and device arrays for CUDA.

numba inlines the bodies into the CPU's prange loops (``inline="always"``): called
instead, once per particle, they ran the 3D dam break at less than half the throughput
(likely because each call takes and releases a reference to every array of its records,
atomic updates of counters both threads share). Inside a prange loop
numba drops writes made through a NamedTuple's attribute (``particles.density[a] = ...``
writes nothing; numba issues 5872, 7135, 10338), while writes through a tuple index
work, so the bodies read records by name and write the particle arrays they update by
their index in :class:`Particles` (``particles[DENSITY][a] = ...``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.jit import sph_function
from ..core.kernels import kernel_shape, kernel_shape_dq
from ..core.linalg import sym_store
# NeighbourList and COMPLETE_SUPPORT are re-exported: the passes' record and threshold
from ..core.neighbours import NeighbourList, neighbour  # noqa: F401
from ..core.operators import (  # noqa: F401
    COMPLETE_SUPPORT,
    moment_inverse,
    moment_pair,
    support_complete,
)
from ..core.pair_terms import (
    CORRECTED,
    DELTA,
    DELTA_RATE,
    PAPER,
    Coefficients,
    corrected_pair_gradient,
    neighbour_in_support,
    separation,
)
from ..core.physics import (
    interpolation_weight,
    sound_speed,
    tait_density,
    tait_pressure,
)
from ..core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_TRACER
from .sweeps import sweep

# The schemes' fused pair sweeps (solver.backends.sweeps), compiled for both targets.
paper_gather = sweep("paper_gather", PAPER, outputs=("acceleration", "xsph", None))
delta_rate_gather = sweep("delta_rate_gather", DELTA_RATE, outputs=(None, None, "drho"))
delta_scatter = sweep("delta_scatter", DELTA, "scatter")
#: written into a Rates record (acceleration, drho, xsph)
corrected_gather = sweep("corrected_gather", CORRECTED,
                         outputs=("rates[0]", "rates[2]", "rates[1]"))


class Particles(NamedTuple):
    """The particle state a pass reads (and the density pass and wall pass write):
    ``position`` and ``velocity`` (N, dim), the rest (N,). Walls' ``mass`` is their
    effective mass (see :func:`wall_state_at`). ``pressure_term`` is ``p / rho^2``,
    written beside the pressure by the passes that write it (:func:`store_pressure`), so
    that the symmetric pressure force (:func:`forces_at`) divides once per particle, not
    once per pair. It is permuted with the rest by a sort: the inlet's rows, which no pass
    writes, keep theirs (``p = 0``)."""

    position: object
    velocity: object
    mass: object
    density: object
    pressure: object
    sound: object
    kind: object
    pressure_term: object


#: Indices of the arrays in :class:`Particles` that passes write (see the module docstring).
VELOCITY, MASS, DENSITY, PRESSURE, SOUND, PRESSURE_TERM = 1, 2, 3, 4, 5, 7


class KernelTerms(NamedTuple):
    """The smoothing kernel's per-run constants (:class:`solver.core.kernels.KernelConstants`):
    ``W = w_factor f(q)``, ``dW/dr = dw_factor f'(q)`` (the solver's ``dw_factor`` is
    normalised by the lattice moment)."""

    kernel_id: int
    h: float
    w_factor: float
    dw_factor: float


class FluidTerms(NamedTuple):
    """The equation of state (25) and the wall model: Tait's ``rho0``, ``tait_b``,
    ``gamma`` and ``background`` pressure, whether negative pressures are clamped, the
    sound speed ``c_s``, the wall particles' ``volume`` and ``gravity`` (3,)."""

    rho0: float
    tait_b: float
    gamma: float
    background: float
    clamp_negative: bool
    c_s: float
    volume: float
    gravity: object


class PairTerms(NamedTuple):
    """Coefficients of the optional pair terms: artificial viscosity ``alpha``, ``beta``,
    the kinematic viscosity ``nu`` and the XSPH ``xsph_eps`` (26); zero switches a term
    off."""

    alpha: float
    beta: float
    nu: float
    xsph_eps: float


@sph_function(inline=True)
def store_pressure(particles, a, p, rho):
    """Write pressure ``p`` of particle ``a`` (density ``rho``) and its ``p / rho^2``,
    the very value :func:`solver.core.physics.pressure_pair` computes from them."""
    particles[PRESSURE][a] = p
    # A wall below the Tait curve (p < background - B) has density 0: its term is infinite
    # (the symmetric force then fails the step's finiteness check), not a division by zero.
    particles[PRESSURE_TERM][a] = p / (rho * rho) if rho > 0.0 else -math.inf


@sph_function(inline=True)
def density_at(a, particles, fluid, kernel, neighbours):
    """Summation density (24), the Tait pressure (25) and the sound speed of fluid
    particle ``a``.

    ``rho_a = sum_b m_b W_ab`` over fluid and boundary neighbours, self included. Boundary
    particles enter with their current effective mass (see :func:`wall_state_at`), so
    that a fluid particle next to a wall sees a complete, hydrostatically compressed
    neighbourhood. With ``clamp_negative`` (free-surface scenes) negative pressures are set
    to zero: the kernel deficit at a free surface would otherwise pull surface particles
    together. The sound speed is stored per particle so that pair loops need no power per
    pair.
    """
    if particles.kind[a] != KIND_FLUID:
        return
    position, mass = particles.position, particles.mass
    nbr, count, periodic, length = neighbours
    inv_h = 1.0 / kernel.h
    rho = mass[a] * kernel_shape(kernel.kernel_id, 0.0)
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        _, _, _, r2 = separation(position, a, b, periodic, length)
        # No test of the support: the kernel is 0 beyond it (solver.core.kernels), and
        # the test, false at random for the skin's entries, cost more than it saved.
        rho += mass[b] * kernel_shape(kernel.kernel_id, math.sqrt(r2) * inv_h)
    store_density_and_pressure(particles, a, fluid, kernel.w_factor * rho)


@sph_function(inline=True)
def density_half_at(a, particles, kernel, neighbours, blocks, layer):
    """The pair sum of :func:`density_at` (``sum_b m_b f(q_ab)``, before the kernel's
    factor) with each fluid pair visited once, as :func:`forces_half_at` visits them:
    fluid particle ``a`` takes ``m_b f`` from its boundary neighbours and its fluid
    neighbours ``b > a``, and adds ``m_a f`` to each such ``b`` (``f`` is symmetric). Its
    self term and its sum go into row ``rank[a]`` of ``layer`` of ``blocks``' ``density``
    (:class:`solver.backends.cpu.PairBlocks`, written through the tuple index as there);
    :func:`store_density_and_pressure` takes the layers' sum. Equal to the gather to round-off
    (the same terms in another order)."""
    kind = particles.kind
    if kind[a] != KIND_FLUID:
        return
    position, mass, rank = particles.position, particles.mass, blocks.rank
    nbr, count, periodic, length = neighbours
    inv_h = 1.0 / kernel.h
    m_a = mass[a]  # in a local: the stores into b's rows could alias it for LLVM
    rho = m_a * kernel_shape(kernel.kernel_id, 0.0)
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        fluid_b, skip = lower_fluid_partner(kind, a, b)
        if skip:
            continue
        _, _, _, r2 = separation(position, a, b, periodic, length)
        f = kernel_shape(kernel.kernel_id, math.sqrt(r2) * inv_h)  # 0 beyond the support
        rho += mass[b] * f
        if fluid_b:
            blocks[4][layer, np.uint32(rank[b])] += m_a * f  # unsigned: see neighbour
    blocks[4][layer, rank[a]] += rho


@sph_function(inline=True)
def lower_fluid_partner(kind, a, b):
    """``(fluid_b, skip)`` for neighbour ``b`` of fluid particle ``a`` in the passes that
    visit each fluid pair once (:func:`density_half_at`, :func:`forces_half_at`): whether
    ``b`` is fluid, and whether the pair is left to ``b``'s row (``b < a``). The stepper's
    half list (:func:`solver.core.neighbours.build_neighbour_list`) holds no such entry, so
    this skips nothing there; it keeps the passes right on a full list too."""
    fluid_b = kind[b] == KIND_FLUID
    return fluid_b, fluid_b and b < a


@sph_function(inline=True)
def store_density_and_pressure(particles, a, fluid, rho):
    """Store the density ``rho`` of fluid particle ``a`` (summed (24) or carried) with its
    Tait pressure (25), clamped as :func:`density_at` says, and its sound speed."""
    particles[DENSITY][a] = rho
    p = tait_pressure(rho, fluid.rho0, fluid.tait_b, fluid.gamma, fluid.background)
    if fluid.clamp_negative and p < 0.0:
        p = 0.0
    store_pressure(particles, a, p, rho)
    particles[SOUND][a] = sound_speed(rho, fluid.rho0, fluid.c_s, fluid.gamma)


@sph_function(inline=True)
def equation_of_state_at(a, particles, fluid):
    """Tait pressure (25) and sound speed of fluid particle ``a`` from the density it
    carries: the "delta" scheme's density stage (its density is integrated by
    :func:`continuity_at`, not summed as in :func:`density_at`). Negative pressures are
    clamped as in :func:`density_at`."""
    if particles.kind[a] != KIND_FLUID:
        return
    store_density_and_pressure(particles, a, fluid, particles.density[a])


@sph_function(inline=True)
def continuity_at(a, particles, fluid, kernel, diffusion, neighbours, drho):
    """``drho_a/dt`` of fluid particle ``a``: the continuity equation with delta-SPH
    density diffusion (the "delta" scheme; Molteni & Colagrossi 2009, Antuono et al.
    2010, Fourtakas et al. 2019; docs/method.md §1):

    ``drho_a/dt = sum_b m_b v_ab . grad_a W_ab
    + delta h c_s sum_{b fluid} psi_ab . grad_a W_ab m_b / rho_b``

    the gather of :data:`solver.core.pair_terms.DELTA_RATE`, with ``diffusion = delta h
    c_s``. Walls enter the continuity sum with their effective mass and zero velocity,
    but not the diffusion, whose hydrostatic correction ``rho_ba^H = -rho0 g . x_ab /
    c_s^2`` needs a fluid on both sides.
    """
    scale = -fluid.rho0 / (fluid.c_s * fluid.c_s)
    g = fluid.gravity
    c = Coefficients(kernel.h, 0.0, 0.0, 0.0, 0.0, 0.0, diffusion,
                     (scale * g[0], scale * g[1], scale * g[2]), True)
    delta_rate_gather(a, particles, kernel, c, None, neighbours, drho)


@sph_function(inline=True)
def wall_state_at(a, particles, fluid, kernel, neighbours):
    """Pressure, density, effective mass and sound speed of wall particle ``a``,
    extrapolated from the fluid (Adami, Hu & Adams 2012).

    ``p_w = (sum_f p_f W_wf + g . sum_f rho_f (x_w - x_f) W_wf) / sum_f W_wf`` over fluid
    neighbours ``f`` (a wall lists only those): the wall carries the hydrostatic pressure
    the fluid would have there, so the pressure force stops the fluid at the wall and keeps
    still water still. ``rho_w`` follows from the inverse Tait EOS (25) and the wall's
    effective mass is ``rho_w * volume`` (used by :func:`density_at`). A wall particle with
    no fluid neighbour gets the background state.
    """
    if particles.kind[a] != KIND_BOUNDARY:
        return
    position, density, pressure = particles.position, particles.density, particles.pressure
    nbr, count, periodic, length = neighbours
    g = fluid.gravity
    inv_h = 1.0 / kernel.h
    wsum = 0.0
    psum = 0.0
    hydro = 0.0
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        d0, d1, d2, r2 = separation(position, a, b, periodic, length)
        # w = 0 beyond the support: no test, as in density_at
        gd = g[0] * d0 + g[1] * d1
        if position.shape[1] == 3:
            gd += g[2] * d2
        w = kernel_shape(kernel.kernel_id, math.sqrt(r2) * inv_h)
        wsum += w
        psum += pressure[b] * w
        hydro += density[b] * gd * w
    p = (psum + hydro) / wsum if wsum > 0.0 else fluid.background
    if fluid.clamp_negative and p < 0.0:
        p = 0.0
    rho = tait_density(p, fluid.rho0, fluid.tait_b, fluid.gamma, fluid.background)
    store_pressure(particles, a, p, rho)
    particles[DENSITY][a] = rho
    particles[MASS][a] = rho * fluid.volume
    particles[SOUND][a] = sound_speed(rho, fluid.rho0, fluid.c_s, fluid.gamma)


@sph_function(inline=True)
def paper_coefficients(kernel, terms, continuity):
    """The :class:`solver.core.pair_terms.Coefficients` of the paper and delta schemes'
    sweeps: Morris's ``eta^2 = 0.01 h^2``, and the density rate where ``continuity`` is
    enabled (a :class:`ContinuityTerms`)."""
    hg = continuity.hydrostatic
    h = kernel.h
    return Coefficients(h, terms.alpha, terms.beta, terms.nu, 0.01 * h * h, terms.xsph_eps,
                        continuity.diffusion, (hg[0], hg[1], hg[2]), continuity.enabled)


@sph_function(inline=True)
def forces_at(a, particles, kernel, terms, neighbours, acceleration, xsph):
    """Momentum equation and XSPH velocity correction (26) of fluid particle ``a``, gathered
    from all its neighbours: the gather of :data:`solver.core.pair_terms.PAPER` (the
    CUDA backend's form; the CPU visits each fluid pair once, :func:`forces_half_at`).

    ``dv_a/dt = sum_b [pressure (symmetric) + artificial viscosity] grad_a W_ab
    + sum_b laminar viscosity v_ab``, over fluid and boundary neighbours (boundary
    particles have zero velocity: no-slip). Body forces are added by the caller. ``xsph``
    receives ``eps sum_b m_b/rho_ab (v_b - v_a) W_ab`` over fluid neighbours, the
    correction added to ``v_a`` in the position update; zero when ``xsph_eps == 0``.
    """
    hg = (0.0, 0.0, 0.0)
    h = kernel.h
    c = Coefficients(h, terms.alpha, terms.beta, terms.nu, 0.01 * h * h, terms.xsph_eps,
                     0.0, hg, False)
    paper_gather(a, particles, kernel, c, None, neighbours, acceleration, xsph)


@sph_function(inline=True)
def forces_half_at(a, particles, kernel, terms, continuity, neighbours, blocks, layer):
    """:func:`forces_at` with each fluid pair visited once: the scatter of
    :data:`solver.core.pair_terms.DELTA` (:mod:`solver.backends.sweeps`). Fluid particle
    ``a`` takes the terms from its boundary neighbours and from its fluid neighbours
    ``b > a``, and adds those of each such ``b`` to ``b``'s rows (antisymmetric terms:
    with the other sign and ``m_a`` for ``m_b``, Newton's third law; symmetric ones
    evaluated with the roles swapped). The fluid pair ``b < a`` is done from ``b``'s row,
    so every term of the gather is there once, summed in another order (equal to
    round-off). With ``continuity.enabled`` (the "delta" scheme) the same visit also sums
    :func:`continuity_at`'s rate of the carried density: one sweep instead of two.

    ``blocks`` is the CPU shell's :class:`solver.backends.cpu.PairBlocks`: the pass adds
    (``+=``) into its ``layer`` of ``acceleration``, ``xsph`` and ``drho``, which have one
    row per fluid particle, row ``rank[a]`` for particle ``a``; ``xsph`` gets the sum
    without ``eps``. The CPU shell gives each block of rows its own arrays, so that no
    two threads add into one row, and sums them (:func:`solver.backends.cpu.force_pass`).
    """
    delta_scatter(a, particles, kernel, paper_coefficients(kernel, terms, continuity), None,
                  neighbours, blocks, layer)


@sph_function(inline=True)
def concentration_gradient_at(a, particles, kernel, neighbours, grad_c):
    """``grad C_a = sum_b m_b / rho_b grad_a W_ab`` of fluid particle ``a`` (particle
    shifting).

    Zero on a uniform arrangement; it points towards where particles are denser, so moving
    particles against it evens out their spacing.
    """
    if particles.kind[a] != KIND_FLUID:
        return
    position, mass, density = particles.position, particles.mass, particles.density
    inv_h = 1.0 / kernel.h
    c0 = c1 = c2 = 0.0
    kind = particles.kind
    nbr, count, periodic, length = neighbours
    for j in range(count[a]):
        b, inside, d0, d1, d2, r = neighbour_in_support(a, j, nbr, position, kind, periodic,
                                                        length, kernel)
        if not inside:
            continue
        g = (mass[b] / density[b] * kernel.dw_factor
             * kernel_shape_dq(kernel.kernel_id, r * inv_h) / r)
        c0 += g * d0
        c1 += g * d1
        c2 += g * d2
    grad_c[a, 0] = c0
    grad_c[a, 1] = c1
    if position.shape[1] == 3:
        grad_c[a, 2] = c2


@sph_function(inline=True)
def tracer_velocity_at(a, particles, kernel, neighbours, transport):
    """The velocity of passive tracer ``a``: the Shepard-normalised SPH interpolation

    ``u_t = sum_f (m_f / rho_f) v_f W_tf / sum_f (m_f / rho_f) W_tf``

    over its fluid neighbours ``f`` (a tracer lists only those). Normalising by the kernel
    sum keeps ``u_t`` exact for uniform flow even where the tracer's kernel is cut by a
    free surface or a wall. Written to ``transport`` (what the position update moves it
    with) and to ``velocity`` (recorded in the history). A tracer with no fluid neighbour
    stops: ``u_t = 0``. Tracers never enter any other particle's sums.
    """
    if particles.kind[a] != KIND_TRACER:
        return
    position, velocity = particles.position, particles.velocity
    mass, density = particles.mass, particles.density
    nbr, count, periodic, length = neighbours
    three_d = position.shape[1] == 3
    support2 = 4.0 * kernel.h * kernel.h
    inv_h = 1.0 / kernel.h
    wsum = 0.0
    u0 = u1 = u2 = 0.0
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        _, _, _, r2 = separation(position, a, b, periodic, length)
        if r2 >= support2:
            continue
        w = interpolation_weight(mass[b], density[b],
                                 kernel_shape(kernel.kernel_id, math.sqrt(r2) * inv_h))
        wsum += w
        u0 += w * velocity[b, 0]
        u1 += w * velocity[b, 1]
        if three_d:
            u2 += w * velocity[b, 2]
    scale = 1.0 / wsum if wsum > 0.0 else 0.0
    transport[a, 0] = u0 * scale
    transport[a, 1] = u1 * scale
    particles[VELOCITY][a, 0] = u0 * scale
    particles[VELOCITY][a, 1] = u1 * scale
    if three_d:
        transport[a, 2] = u2 * scale
        particles[VELOCITY][a, 2] = u2 * scale


# ---- the "corrected" scheme (docs/method.md §1, "Schemes") ------------------------------


class ContinuityTerms(NamedTuple):
    """The carried density's rate in the symmetric force pass (the "delta" scheme on the
    CPU, :func:`forces_half_at`): whether it is computed (``enabled``), the density
    diffusion ``diffusion = delta h c_s`` and ``hydrostatic`` (3,), ``-rho0 g / c_s^2``,
    whose product with ``x_ab`` is the hydrostatic density difference ``rho_ba^H``
    (:func:`continuity_at`)."""

    enabled: bool
    diffusion: float
    hydrostatic: object


class CorrectedTerms(NamedTuple):
    """Coefficients of the "corrected" scheme's force sweep: artificial viscosity
    ``alpha``, ``beta``, the kinematic viscosity ``nu``, Morris's regularisation ``eta2``,
    the density diffusion ``diffusion = delta h c_s`` and XSPH's ``xsph_eps``; zero
    switches a term off."""

    alpha: float
    beta: float
    nu: float
    eta2: float
    diffusion: float
    xsph_eps: float


class Rates(NamedTuple):
    """What :func:`corrected_forces_at` writes: ``acceleration`` (N, dim), ``drho`` (N,),
    the rate of the carried density, and ``xsph`` (N, dim), as :func:`forces_at`'s."""

    acceleration: object
    drho: object
    xsph: object


class Correction(NamedTuple):
    """The kernel-gradient correction of each fluid particle (:func:`correction_matrix_at`):
    ``matrix`` (N, 3, 3), ``L_a`` (the identity outside the dimension), and ``complete``
    (N,), 1 where the particle's kernel support is full of fluid (the corrected pressure
    force applies) and 0 near a free surface or a wall (the symmetric one applies)."""

    matrix: object
    complete: object


class ShiftingGradients(NamedTuple):
    """What :func:`shifting_gradients_at` writes: ``grad_c`` (N, 3), ``grad_v`` (N, 3, 3)
    with ``grad_v[a, i, k] = d v_i / d x_k``, and ``grad_rho`` (N, 3)."""

    grad_c: object
    grad_v: object
    grad_rho: object


@sph_function(inline=True)
def correction_matrix_at(a, particles, kernel, neighbours, correction):
    """The kernel-gradient correction of fluid particle ``a`` (Bonet & Lok 1999):
    ``L_a = M_a^{-1}``, ``M_a = sum_b V_b grad_a W_ab (x) x_ba``, ``V_b = m_b / rho_b``,
    over fluid and wall neighbours, so that ``sum_b V_b (f_b - f_a) L_a grad_a W_ab`` is
    exact for every linear ``f`` on any arrangement (docs/method.md §1). ``M_a`` is
    symmetric: ``grad_a W_ab (x) x_ba = -dW/dr / r x_ab (x) x_ab``; it is inverted where
    the one validity rule of :func:`solver.core.operators.moment_inverse` holds (else
    ``L_a`` is the identity). Also whether the support is complete: the smallest
    eigenvalue of ``M_a`` (the identity on a full lattice) reaches
    :data:`solver.core.operators.COMPLETE_SUPPORT` (Marrone et al. 2010's free-surface
    test),
    and no wall particle is in it (at a wall, the extrapolated wall pressure is about the
    fluid's own, so the difference form would not hold the fluid off the wall: the
    symmetric force does, as in the paper scheme)."""
    if particles.kind[a] != KIND_FLUID:
        return
    position, mass, density = particles.position, particles.mass, particles.density
    kernel_id = kernel.kernel_id
    inv_h = 1.0 / kernel.h
    m = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    near_wall = False
    kind = particles.kind
    nbr, count, periodic, length = neighbours
    for j in range(count[a]):
        b, inside, d0, d1, d2, r = neighbour_in_support(a, j, nbr, position, kind, periodic,
                                                        length, kernel)
        if not inside:
            continue
        if kind[b] == KIND_BOUNDARY:
            near_wall = True
        volume = mass[b] / density[b]
        m = moment_pair(m, volume * kernel.dw_factor * kernel_shape_dq(kernel_id, r * inv_h)
                        / r, d0, d1, d2)
    dim = position.shape[1]
    _, inverse = moment_inverse(m, dim)
    sym_store(correction[0], a, inverse)
    correction[1][a] = 1.0 if support_complete(m, dim) and not near_wall else 0.0


@sph_function(inline=True)
def corrected_forces_at(a, particles, fluid, kernel, terms, neighbours, correction, rates):
    """The "corrected" scheme's right-hand side of fluid particle ``a``, one sweep
    (Negi & Ramachandran 2022; docs/method.md §1): the gather of
    :data:`solver.core.pair_terms.CORRECTED`, with ``G_ab = L_a grad_a W_ab``:

    ``dv_a/dt = -1/rho_a sum_b V_b (p_b - p_a) G_ab`` + Morris viscosity (+ Monaghan AV),
    ``drho_a/dt = rho_a sum_b V_b v_ab . G_ab`` + delta-SPH diffusion (as
    :func:`continuity_at`). Both operators are exact for linear fields on any
    arrangement, so particle disorder adds no zeroth-order error (the symmetric form's
    ``2 p_a / rho_a sum_b V_b grad W``), at the price of exact momentum conservation.
    Where the support is cut by a free surface (``correction.complete`` is 0) the
    pressure force is the symmetric one of :func:`forces_at`, whose kernel deficit holds
    the surface at zero pressure. Walls enter with their extrapolated pressure and zero
    velocity. XSPH (26) is :func:`forces_at`'s.
    """
    scale = -fluid.rho0 / (fluid.c_s * fluid.c_s)
    g = fluid.gravity
    c = Coefficients(kernel.h, terms.alpha, terms.beta, terms.nu, terms.eta2,
                     terms.xsph_eps, terms.diffusion,
                     (scale * g[0], scale * g[1], scale * g[2]), True)
    corrected_gather(a, particles, kernel, c, correction, neighbours, rates)


@sph_function(inline=True)
def shifting_gradients_at(a, particles, kernel, neighbours, correction, gradients):
    """What the "corrected" scheme's shifting needs of fluid particle ``a``: the
    concentration gradient ``grad C_a = sum_b V_b grad_a W_ab`` (as
    :func:`concentration_gradient_at`), and the corrected gradients
    ``grad v_a = sum_b V_b (v_b - v_a) (x) G_ab`` and
    ``grad rho_a = sum_b V_b (rho_b - rho_a) G_ab``, with which the shift's Taylor
    correction moves the fluid's fields along with the particle (docs/method.md §1).
    The outputs are written through the record's index (module docstring).
    """
    if particles.kind[a] != KIND_FLUID:
        return
    position, velocity = particles.position, particles.velocity
    mass, density = particles.mass, particles.density
    dim = position.shape[1]
    inv_h = 1.0 / kernel.h
    for i in range(3):
        gradients[0][a, i] = 0.0
        gradients[2][a, i] = 0.0
        for k in range(3):
            gradients[1][a, i, k] = 0.0
    kind = particles.kind
    nbr, count, periodic, length = neighbours
    for j in range(count[a]):
        b, inside, d0, d1, d2, r = neighbour_in_support(a, j, nbr, position, kind, periodic,
                                                        length, kernel)
        if not inside:
            continue
        volume = mass[b] / density[b]
        dwdr_over_r = kernel.dw_factor * kernel_shape_dq(kernel.kernel_id, r * inv_h) / r
        G = corrected_pair_gradient(correction[0], a, dwdr_over_r, d0, d1, d2)
        d = (d0, d1, d2)
        drho = volume * (density[b] - density[a])
        for k in range(3):
            gradients[0][a, k] += volume * dwdr_over_r * d[k]
            gradients[2][a, k] += drho * G[k]
        for i in range(dim):
            dv = volume * (velocity[b, i] - velocity[a, i])
            for k in range(3):
                gradients[1][a, i, k] += dv * G[k]
