"""CPU backend: numba-parallel particle loops over the shared SPH primitives.

Each pair loop visits one particle ``a`` per iteration (``numba.prange``, so threads never
write to the same particle) and gathers from its neighbours ``b`` through the Verlet list
of :func:`solver.core.neighbours.build_neighbour_list`. The loop bodies are not written
here: they are the per-particle functions of :mod:`solver.backends.passes`, which the CUDA
backend compiles too, and numba inlines them into the shells below. Loops write into
preallocated arrays, so a step allocates nothing.

Particle kinds are those of :mod:`solver.core.schema` (fluid, boundary, tracer, inlet). A
scene without tracers or an inlet has no rows of those kinds, and the loops skip their
branches at the cost of one integer test per particle.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..core.neighbours import minimum_image
from ..core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER
from .passes import (
    concentration_gradient_at,
    continuity_at,
    density_at,
    equation_of_state_at,
    forces_at,
    tracer_velocity_at,
    wall_state_at,
)

# The prange shells around the per-particle bodies of solver.backends.passes: a pass is
# its body applied to every particle (the body skips the kinds it does not update).


@numba.njit(cache=True, parallel=True)
def density_pass(particles, fluid, kernel, neighbours):
    """Summation density (24) and Tait pressure (25): :func:`passes.density_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        density_at(a, particles, fluid, kernel, neighbours)


@numba.njit(cache=True, parallel=True)
def equation_of_state_pass(particles, fluid):
    """Tait pressure (25) of the carried density: :func:`passes.equation_of_state_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        equation_of_state_at(a, particles, fluid)


@numba.njit(cache=True, parallel=True)
def continuity_pass(particles, fluid, kernel, diffusion, neighbours, drho):
    """Continuity and delta-SPH density diffusion: :func:`passes.continuity_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        continuity_at(a, particles, fluid, kernel, diffusion, neighbours, drho)


@numba.njit(cache=True, parallel=True)
def wall_pass(particles, fluid, kernel, neighbours):
    """Wall pressure from the fluid (Adami 2012): :func:`passes.wall_state_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        wall_state_at(a, particles, fluid, kernel, neighbours)


@numba.njit(cache=True, parallel=True)
def force_pass(particles, kernel, terms, neighbours, acceleration, xsph):
    """Momentum equation and XSPH (26): :func:`passes.forces_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        forces_at(a, particles, kernel, terms, neighbours, acceleration, xsph)


@numba.njit(cache=True, parallel=True)
def concentration_gradient(particles, kernel, neighbours, grad_c):
    """Particle shifting's ``grad C``: :func:`passes.concentration_gradient_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        concentration_gradient_at(a, particles, kernel, neighbours, grad_c)


@numba.njit(cache=True, parallel=True)
def tracer_velocity_pass(particles, kernel, neighbours, transport):
    """Tracer velocities (Shepard interpolation): :func:`passes.tracer_velocity_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        tracer_velocity_at(a, particles, kernel, neighbours, transport)


@numba.njit(cache=True, parallel=True)
def apply_shifting(position, grad_c, kind, coefficient, h, vmax, dt):
    """Fickian particle shifting: ``x_a -= A h |v|max dt grad C_a``.

    Skillen et al. (2013) scale the diffusion by each particle's own speed; the global
    maximum is used here instead (as Sun et al. 2017 do with the Mach number), because the
    lattice degrades first at stagnation points, where the local speed is zero. Moves
    particles, not fluid: velocities are left as they are, so momentum stays exactly
    conserved (a Taylor correction of the velocity, Xu et al. 2009, was tried and changed
    the Taylor-Green error by less than 1%).
    """
    n, dim = position.shape
    d = coefficient * h * vmax * dt
    for a in numba.prange(n):
        if kind[a] != KIND_FLUID:
            continue
        for k in range(dim):
            position[a, k] -= d * grad_c[a, k]


@numba.njit(cache=True)
def add_gravity(acceleration, kind, gravity):
    """``dv/dt += g`` for fluid particles; only called when the scene declares gravity.

    This and the integration updates are serial: they stream through memory once, and
    a parallel launch costs more than the loop itself below ~10^5 particles.
    """
    n, dim = acceleration.shape
    for a in range(n):
        if kind[a] == KIND_FLUID:
            for k in range(dim):
                acceleration[a, k] += gravity[k]


@numba.njit(cache=True)
def advance(x0, v0, acceleration, xsph, kind, dt, x_out, v_out):
    """One explicit update of length ``dt`` from ``(x0, v0)``, by kind:

    - fluid: ``v = v0 + dt a``, ``x = x0 + dt (v + xsph)``;
    - tracer: ``x = x0 + dt u``, ``v = u``, with ``u`` the interpolated fluid velocity that
      :func:`tracer_velocity_pass` left in ``xsph`` (a tracer has no momentum of its own);
    - inlet: ``x = x0 + dt v0`` (the nozzle's prescribed velocity);
    - boundary: fixed.

    The predictor and the corrector of :mod:`solver.integrator` are both this update with
    ``dt/2``; the corrector's velocity enters the position update, as in Monaghan (1989).
    """
    n, dim = x0.shape
    for a in range(n):
        ka = kind[a]
        if ka == KIND_FLUID:
            for k in range(dim):
                v = v0[a, k] + dt * acceleration[a, k]
                v_out[a, k] = v
                x_out[a, k] = x0[a, k] + dt * (v + xsph[a, k])
        elif ka == KIND_TRACER:
            for k in range(dim):
                v_out[a, k] = xsph[a, k]
                x_out[a, k] = x0[a, k] + dt * xsph[a, k]
        elif ka == KIND_INLET:
            for k in range(dim):
                v_out[a, k] = v0[a, k]
                x_out[a, k] = x0[a, k] + dt * v0[a, k]
        else:
            for k in range(dim):
                x_out[a, k] = x0[a, k]
                v_out[a, k] = v0[a, k]


@numba.njit(cache=True)
def advance_density(rho0, drho, kind, dt, rho_out):
    """``rho = rho0 + dt drho/dt`` for fluid; other rows keep ``rho0`` (walls' density is
    the wall pass's, the others carry none). The "delta" scheme's density update."""
    for a in range(rho0.shape[0]):
        if kind[a] == KIND_FLUID:
            rho_out[a] = rho0[a] + dt * drho[a]
        else:
            rho_out[a] = rho0[a]


@numba.njit(cache=True)
def extrapolate(x0, v0, x_half, v_half, kind, x_out, v_out):
    """The corrector's last stage: ``x = 2 x_half - x0`` for every moving particle and
    ``v = 2 v_half - v0`` for fluid (tracers and inlet particles keep ``v_half``, their
    velocity is not integrated); boundary particles keep ``x0, v0``. Every row of the
    outputs is written, so the caller needs no copy of the state first."""
    n, dim = x0.shape
    for a in range(n):
        ka = kind[a]
        if ka == KIND_BOUNDARY:
            for k in range(dim):
                x_out[a, k] = x0[a, k]
                v_out[a, k] = v0[a, k]
            continue
        for k in range(dim):
            x_out[a, k] = 2.0 * x_half[a, k] - x0[a, k]
            if ka == KIND_FLUID:
                v_out[a, k] = 2.0 * v_half[a, k] - v0[a, k]
            else:
                v_out[a, k] = v_half[a, k]


@numba.njit(cache=True)
def step_limits(velocity, acceleration, kind):
    """``(max |v|, max |a|, all finite)`` over fluid particles, in one pass."""
    n, dim = velocity.shape
    vmax2 = 0.0
    amax2 = 0.0
    finite = True
    for a in range(n):
        if kind[a] != KIND_FLUID:
            continue
        v2 = 0.0
        a2 = 0.0
        for k in range(dim):
            v2 += velocity[a, k] * velocity[a, k]
            a2 += acceleration[a, k] * acceleration[a, k]
        if not (math.isfinite(v2) and math.isfinite(a2)):
            finite = False
        vmax2 = max(vmax2, v2)
        amax2 = max(amax2, a2)
    return math.sqrt(vmax2), math.sqrt(amax2), finite


@numba.njit(cache=True)
def wrap_and_check(position, kind, lower, upper, periodic):
    """Wrap moving particles on periodic axes; return the first escaped particle or -1.

    A moving (fluid, tracer or inlet) particle outside the domain on a non-periodic axis,
    or with a non-finite coordinate, has escaped: the caller stops the run with a clear
    message.
    """
    n, dim = position.shape
    for a in range(n):
        if kind[a] == KIND_BOUNDARY:
            continue
        for k in range(dim):
            x = position[a, k]
            if not math.isfinite(x):
                return a
            if periodic[k]:
                span = upper[k] - lower[k]
                if x < lower[k] or x >= upper[k]:
                    x = lower[k] + (x - lower[k]) % span
                    if x >= upper[k]:  # round-off of the modulo
                        x = lower[k]
                    position[a, k] = x
            elif x < lower[k] or x > upper[k]:
                return a
    return -1


@numba.njit(cache=True)
def max_displacement(x0, x1, kind, periodic, length):
    """Largest distance a moving particle moved between two states (periodic-aware)."""
    n, dim = x0.shape
    worst = 0.0
    for a in range(n):
        if kind[a] == KIND_BOUNDARY:
            continue
        d2 = 0.0
        for k in range(dim):
            d = minimum_image(x1[a, k] - x0[a, k], periodic[k], length[k])
            d2 += d * d
        worst = max(worst, d2)
    return math.sqrt(worst)


def permute(order: np.ndarray, *arrays: np.ndarray) -> list[np.ndarray]:
    """The arrays re-ordered by ``order`` (new storage order = cell order)."""
    return [np.ascontiguousarray(arr[order]) for arr in arrays]
