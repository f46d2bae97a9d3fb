"""The per-particle bodies of the pair loops, written once for both backends.

Each function here computes what one particle ``a`` gathers from its neighbours ``b`` in
one pass and writes it into that particle's rows. It is a plain Python function of the
particle index and a few records (below), registered with
:func:`solver.core.jit.sph_function`: numba compiles it for the CPU, where
:mod:`solver.backends.cpu` calls it from a ``numba.prange`` loop, and
:func:`solver.core.jit.cuda_device_functions` compiles the same source as a CUDA device
function, which :mod:`solver.backends.cuda_kernels` calls from one thread per particle.
The two targets therefore run the same operations in the same order (bitwise equal under
the CUDA simulator, tests/solver_tests/test_cuda_backend.py). The neighbours are read
through :func:`solver.core.neighbours.neighbour`, whose CUDA variant reads the device's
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

from ..core.jit import sph_function
from ..core.kernels import kernel_shape, kernel_shape_dq
from ..core.neighbours import minimum_image, neighbour
from ..core.physics import (
    artificial_viscosity_pair,
    continuity_pair,
    density_diffusion_pair,
    interpolation_weight,
    laminar_viscosity_pair,
    pressure_pair,
    sound_speed,
    tait_density,
    tait_pressure,
    xsph_pair,
)
from ..core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_TRACER


class Particles(NamedTuple):
    """The particle state a pass reads (and the density pass and wall pass write):
    ``position`` and ``velocity`` (N, dim), the rest (N,). Walls' ``mass`` is their
    effective mass (see :func:`wall_state_at`)."""

    position: object
    velocity: object
    mass: object
    density: object
    pressure: object
    sound: object
    kind: object


#: Indices of the arrays in :class:`Particles` that passes write (see the module docstring).
VELOCITY, MASS, DENSITY, PRESSURE, SOUND = 1, 2, 3, 4, 5


class NeighbourList(NamedTuple):
    """The Verlet list: ``nbr`` (read through :func:`solver.core.neighbours.neighbour`),
    ``count`` (N,) and the domain's ``periodic`` and ``length`` (3,) for the minimum image."""

    nbr: object
    count: object
    periodic: object
    length: object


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
    support2 = 4.0 * kernel.h * kernel.h
    inv_h = 1.0 / kernel.h
    rho = mass[a] * kernel_shape(kernel.kernel_id, 0.0)
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        _, _, _, r2 = separation(position, a, b, periodic, length)
        if r2 < support2:
            rho += mass[b] * kernel_shape(kernel.kernel_id, math.sqrt(r2) * inv_h)
    rho *= kernel.w_factor
    particles[DENSITY][a] = rho
    p = tait_pressure(rho, fluid.rho0, fluid.tait_b, fluid.gamma, fluid.background)
    if fluid.clamp_negative and p < 0.0:
        p = 0.0
    particles[PRESSURE][a] = p
    particles[SOUND][a] = sound_speed(rho, fluid.rho0, fluid.c_s, fluid.gamma)


@sph_function(inline=True)
def equation_of_state_at(a, particles, fluid):
    """Tait pressure (25) and sound speed of fluid particle ``a`` from the density it
    carries: the "delta" scheme's density stage (its density is integrated by
    :func:`continuity_at`, not summed as in :func:`density_at`). Negative pressures are
    clamped as in :func:`density_at`."""
    if particles.kind[a] != KIND_FLUID:
        return
    rho = particles.density[a]
    p = tait_pressure(rho, fluid.rho0, fluid.tait_b, fluid.gamma, fluid.background)
    if fluid.clamp_negative and p < 0.0:
        p = 0.0
    particles[PRESSURE][a] = p
    particles[SOUND][a] = sound_speed(rho, fluid.rho0, fluid.c_s, fluid.gamma)


@sph_function(inline=True)
def continuity_at(a, particles, fluid, kernel, diffusion, neighbours, drho):
    """``drho_a/dt`` of fluid particle ``a``: the continuity equation with delta-SPH
    density diffusion (the "delta" scheme; Molteni & Colagrossi 2009, Antuono et al.
    2010, Fourtakas et al. 2019; docs/method.md §1):

    ``drho_a/dt = sum_b m_b v_ab . grad_a W_ab
    + delta h c_s sum_{b fluid} psi_ab . grad_a W_ab m_b / rho_b``

    (:func:`solver.core.physics.continuity_pair`,
    :func:`solver.core.physics.density_diffusion_pair`), with ``diffusion = delta h c_s``.
    Walls enter the continuity sum with their effective mass and zero velocity, but not
    the diffusion, whose hydrostatic correction ``rho_ba^H = -rho0 g . x_ab / c_s^2``
    (Tait linearised, exact to O(g h / c_s^2)) needs a fluid on both sides.
    """
    kind = particles.kind
    if kind[a] != KIND_FLUID:
        return
    position, velocity = particles.position, particles.velocity
    mass, density = particles.mass, particles.density
    nbr, count, periodic, length = neighbours
    g = fluid.gravity
    three_d = position.shape[1] == 3
    support2 = 4.0 * kernel.h * kernel.h
    inv_h = 1.0 / kernel.h
    hydro_scale = -fluid.rho0 / (fluid.c_s * fluid.c_s)
    rho_a = density[a]
    rate = 0.0
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        d0, d1, d2, r2 = separation(position, a, b, periodic, length)
        if r2 >= support2 or r2 == 0.0:
            continue
        r = math.sqrt(r2)
        dwdr = kernel.dw_factor * kernel_shape_dq(kernel.kernel_id, r * inv_h)
        vdotx = ((velocity[a, 0] - velocity[b, 0]) * d0
                 + (velocity[a, 1] - velocity[b, 1]) * d1)
        gdotx = g[0] * d0 + g[1] * d1
        if three_d:
            vdotx += (velocity[a, 2] - velocity[b, 2]) * d2
            gdotx += g[2] * d2
        rate += continuity_pair(mass[b], vdotx, dwdr, r)
        if kind[b] == KIND_FLUID:
            rate += density_diffusion_pair(mass[b], rho_a, density[b], hydro_scale * gdotx,
                                           dwdr, r, diffusion)
    drho[a] = rate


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
    support2 = 4.0 * kernel.h * kernel.h
    inv_h = 1.0 / kernel.h
    wsum = 0.0
    psum = 0.0
    hydro = 0.0
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        d0, d1, d2, r2 = separation(position, a, b, periodic, length)
        if r2 >= support2:
            continue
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
    particles[PRESSURE][a] = p
    rho = tait_density(p, fluid.rho0, fluid.tait_b, fluid.gamma, fluid.background)
    particles[DENSITY][a] = rho
    particles[MASS][a] = rho * fluid.volume
    particles[SOUND][a] = sound_speed(rho, fluid.rho0, fluid.c_s, fluid.gamma)


@sph_function(inline=True)
def forces_at(a, particles, kernel, terms, neighbours, acceleration, xsph):
    """Momentum equation and XSPH velocity correction (26) of fluid particle ``a``.

    ``dv_a/dt = sum_b [pressure (symmetric) + artificial viscosity] grad_a W_ab
    + sum_b laminar viscosity v_ab`` (Monaghan 1992; Morris et al. 1997), over fluid and
    boundary neighbours (boundary particles have zero velocity: no-slip). Body forces are
    added by the caller. The viscous terms are evaluated only when their coefficient is
    non-zero, so a scene that declares none pays nothing for them. ``xsph`` receives
    ``eps sum_b m_b/rho_ab (v_b - v_a) W_ab`` over fluid neighbours, the correction added
    to ``v_a`` in the position update; zero when ``xsph_eps == 0``.
    """
    kind = particles.kind
    if kind[a] != KIND_FLUID:
        return
    position, velocity, mass = particles.position, particles.velocity, particles.mass
    density, pressure, sound = particles.density, particles.pressure, particles.sound
    nbr, count, periodic, length = neighbours
    h = kernel.h
    alpha, beta, nu, xsph_eps = terms
    three_d = position.shape[1] == 3
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    rho_a, p_a, c_a = density[a], pressure[a], sound[a]
    f0 = f1 = f2 = 0.0
    s0 = s1 = s2 = 0.0
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        d0, d1, d2, r2 = separation(position, a, b, periodic, length)
        if r2 >= support2 or r2 == 0.0:
            continue
        r = math.sqrt(r2)
        q = r * inv_h
        dwdr = kernel.dw_factor * kernel_shape_dq(kernel.kernel_id, q)
        m_b = mass[b]
        rho_b = density[b]
        u0 = velocity[a, 0] - velocity[b, 0]
        u1 = velocity[a, 1] - velocity[b, 1]
        u2 = velocity[a, 2] - velocity[b, 2] if three_d else 0.0
        coef = pressure_pair(m_b, p_a, rho_a, pressure[b], rho_b)
        if alpha > 0.0 or beta > 0.0:
            vdotx = u0 * d0 + u1 * d1 + u2 * d2
            coef += artificial_viscosity_pair(m_b, vdotx, r2, h, c_a, sound[b], rho_a,
                                              rho_b, alpha, beta)
        # grad_a W_ab = x_ab / r * dW/dr
        g = coef * dwdr / r
        f0 += g * d0
        f1 += g * d1
        f2 += g * d2
        if nu > 0.0:
            lv = laminar_viscosity_pair(m_b, rho_a, rho_b, nu, r2, dwdr * r, h)
            f0 += lv * u0
            f1 += lv * u1
            f2 += lv * u2
        if xsph_eps > 0.0 and kind[b] == KIND_FLUID:
            xw = xsph_pair(m_b, rho_a, rho_b,
                           kernel.w_factor * kernel_shape(kernel.kernel_id, q))
            s0 -= xw * u0
            s1 -= xw * u1
            s2 -= xw * u2
    acceleration[a, 0] = f0
    acceleration[a, 1] = f1
    xsph[a, 0] = xsph_eps * s0
    xsph[a, 1] = xsph_eps * s1
    if three_d:
        acceleration[a, 2] = f2
        xsph[a, 2] = xsph_eps * s2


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
    nbr, count, periodic, length = neighbours
    support2 = 4.0 * kernel.h * kernel.h
    inv_h = 1.0 / kernel.h
    c0 = c1 = c2 = 0.0
    for j in range(count[a]):
        b = neighbour(nbr, a, j)
        d0, d1, d2, r2 = separation(position, a, b, periodic, length)
        if r2 >= support2 or r2 == 0.0:
            continue
        r = math.sqrt(r2)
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
