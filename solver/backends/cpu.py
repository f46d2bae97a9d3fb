"""CPU backend: numba-parallel particle loops over the shared SPH primitives.

Each loop visits one particle ``a`` per iteration (``numba.prange``, so threads never write
to the same particle) and gathers from its neighbours ``b`` through the per-step Verlet
list of :func:`solver.core.neighbours.build_neighbour_list` (``nbr[a, :count[a]]``). The physics of a pair is not written here: it comes from
:mod:`solver.core.physics` and :mod:`solver.core.kernels`, the same functions the CUDA backend
compiles. Loops write into preallocated arrays, so a step allocates nothing.

Particle kinds (see :mod:`solver.core.schema`): 0 fluid, 1 boundary (fixed), 2 passive
tracer (moved by the interpolated fluid velocity, nobody's neighbour), 3 inlet (fluid inside
a nozzle, moving with the jet's prescribed velocity; a neighbour of the fluid without forces
of its own). A scene without tracers or an inlet has no rows of kinds 2 or 3, and the loops
below skip their branches at the cost of one integer test per particle.

The few lines that open every pair loop (the separation, with the periodic image) are
written out in each loop on purpose: factored into a helper that takes the position array,
they halved the throughput (measured: 9.8e5 -> 4.9e5 particle-steps/s on the 3D dam break).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..core.kernels import kernel_shape, kernel_shape_dq
from ..core.neighbours import minimum_image
from ..core.physics import (
    artificial_viscosity_pair,
    interpolation_weight,
    laminar_viscosity_pair,
    pressure_pair,
    sound_speed,
    tait_density,
    tait_pressure,
    xsph_pair,
)

FLUID = 0
BOUNDARY = 1
TRACER = 2
INLET = 3


@numba.njit(cache=True, parallel=True)
def density_pass(position, mass, kind, nbr, count, periodic, length, kernel_id, h, w_factor,
                 rho0, tait_b, gamma, background, clamp_negative, c_s, density, pressure,
                 sound):
    """Summation density (24), the Tait pressure (25) and the sound speed of each fluid
    particle.

    ``rho_a = sum_b m_b W_ab`` over fluid and boundary neighbours, self included. Boundary
    particles enter with their current effective mass (see :func:`wall_pass`), so that a
    fluid particle next to a wall sees a complete, hydrostatically compressed neighbourhood.
    With ``clamp_negative`` (free-surface scenes) negative pressures are set to zero: the
    kernel deficit at a free surface would otherwise pull surface particles together.
    The sound speed is stored per particle so that pair loops need no power per pair.
    """
    n, dim = position.shape
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    self_w = kernel_shape(kernel_id, 0.0)
    for a in numba.prange(n):
        if kind[a] != FLUID:
            continue
        xa0 = position[a, 0]
        xa1 = position[a, 1]
        xa2 = position[a, 2] if dim == 3 else 0.0
        rho = mass[a] * self_w
        for j in range(count[a]):
            b = nbr[a, j]
            d0 = minimum_image(xa0 - position[b, 0], px, lx)
            d1 = minimum_image(xa1 - position[b, 1], py, ly)
            r2 = d0 * d0 + d1 * d1
            if dim == 3:
                d2 = minimum_image(xa2 - position[b, 2], pz, lz)
                r2 += d2 * d2
            if r2 < support2:
                rho += mass[b] * kernel_shape(kernel_id, math.sqrt(r2) * inv_h)
        rho *= w_factor
        density[a] = rho
        p = tait_pressure(rho, rho0, tait_b, gamma, background)
        if clamp_negative and p < 0.0:
            p = 0.0
        pressure[a] = p
        sound[a] = sound_speed(rho, rho0, c_s, gamma)


@numba.njit(cache=True, parallel=True)
def wall_pass(position, density, pressure, kind, nbr, count, periodic, length, kernel_id, h,
              rho0, tait_b, gamma, background, clamp_negative, gravity, volume, c_s, mass,
              sound):
    """Boundary pressure and density extrapolated from the fluid (Adami, Hu & Adams 2012).

    ``p_w = (sum_f p_f W_wf + g . sum_f rho_f (x_w - x_f) W_wf) / sum_f W_wf`` over fluid
    neighbours ``f`` of a fixed wall particle ``w``: the wall carries the hydrostatic pressure
    the fluid would have there, so the pressure force stops the fluid at the wall and keeps
    still water still. ``rho_w`` follows from the inverse Tait EOS and the wall's effective
    mass is ``rho_w * volume`` (used by :func:`density_pass`). A wall particle with no fluid
    neighbour gets the background state.
    """
    n, dim = position.shape
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    g0 = gravity[0]
    g1 = gravity[1]
    g2 = gravity[2]
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    for a in numba.prange(n):
        if kind[a] != BOUNDARY:
            continue
        xa0 = position[a, 0]
        xa1 = position[a, 1]
        xa2 = position[a, 2] if dim == 3 else 0.0
        wsum = 0.0
        psum = 0.0
        hydro = 0.0
        for j in range(count[a]):
            b = nbr[a, j]  # fluid neighbours only (see build_neighbour_list)
            d0 = minimum_image(xa0 - position[b, 0], px, lx)
            d1 = minimum_image(xa1 - position[b, 1], py, ly)
            r2 = d0 * d0 + d1 * d1
            gd = g0 * d0 + g1 * d1
            if dim == 3:
                d2 = minimum_image(xa2 - position[b, 2], pz, lz)
                r2 += d2 * d2
                gd += g2 * d2
            if r2 >= support2:
                continue
            w = kernel_shape(kernel_id, math.sqrt(r2) * inv_h)
            wsum += w
            psum += pressure[b] * w
            hydro += density[b] * gd * w
        if wsum > 0.0:
            p = (psum + hydro) / wsum
        else:
            p = background
        if clamp_negative and p < 0.0:
            p = 0.0
        pressure[a] = p
        rho = tait_density(p, rho0, tait_b, gamma, background)
        density[a] = rho
        mass[a] = rho * volume
        sound[a] = sound_speed(rho, rho0, c_s, gamma)


@numba.njit(cache=True, parallel=True)
def force_pass(position, velocity, mass, density, pressure, sound, kind, nbr, count,
               periodic, length, kernel_id, h, w_factor, dw_factor, alpha, beta, nu,
               xsph_eps, acceleration, xsph):
    """Momentum equation and XSPH velocity correction of every fluid particle.

    ``dv_a/dt = sum_b [pressure (symmetric) + artificial viscosity] grad_a W_ab
    + sum_b laminar viscosity v_ab`` (Monaghan 1992; Morris et al. 1997), over fluid and
    boundary neighbours (boundary particles have zero velocity: no-slip). Body forces are
    added by the caller. The viscous terms are evaluated only when their coefficient is
    non-zero, so a scene that declares none pays nothing for them.

    ``xsph`` receives ``eps sum_b m_b/rho_ab (v_b - v_a) W_ab`` (26) over fluid neighbours,
    the correction added to ``v_a`` in the position update; zero when ``xsph_eps == 0``.
    """
    n, dim = position.shape
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    use_av = alpha > 0.0 or beta > 0.0
    use_nu = nu > 0.0
    use_xsph = xsph_eps > 0.0
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    for a in numba.prange(n):
        if kind[a] != FLUID:
            continue
        xa0 = position[a, 0]
        xa1 = position[a, 1]
        xa2 = position[a, 2] if dim == 3 else 0.0
        va0 = velocity[a, 0]
        va1 = velocity[a, 1]
        va2 = velocity[a, 2] if dim == 3 else 0.0
        rho_a = density[a]
        p_a = pressure[a]
        c_a = sound[a]
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for j in range(count[a]):
            b = nbr[a, j]
            d0 = minimum_image(xa0 - position[b, 0], px, lx)
            d1 = minimum_image(xa1 - position[b, 1], py, ly)
            d2 = 0.0
            r2 = d0 * d0 + d1 * d1
            if dim == 3:
                d2 = minimum_image(xa2 - position[b, 2], pz, lz)
                r2 += d2 * d2
            if r2 >= support2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            q = r * inv_h
            dwdr = dw_factor * kernel_shape_dq(kernel_id, q)
            m_b = mass[b]
            rho_b = density[b]
            u0 = va0 - velocity[b, 0]
            u1 = va1 - velocity[b, 1]
            u2 = va2 - velocity[b, 2] if dim == 3 else 0.0
            coef = pressure_pair(m_b, p_a, rho_a, pressure[b], rho_b)
            if use_av:
                vdotx = u0 * d0 + u1 * d1 + u2 * d2
                coef += artificial_viscosity_pair(m_b, vdotx, r2, h, c_a, sound[b], rho_a,
                                                  rho_b, alpha, beta)
            # grad_a W_ab = x_ab / r * dW/dr
            g = coef * dwdr / r
            f0 += g * d0
            f1 += g * d1
            f2 += g * d2
            if use_nu:
                lv = laminar_viscosity_pair(m_b, rho_a, rho_b, nu, r2, dwdr * r, h)
                f0 += lv * u0
                f1 += lv * u1
                f2 += lv * u2
            if use_xsph and kind[b] == FLUID:
                xw = xsph_pair(m_b, rho_a, rho_b, w_factor * kernel_shape(kernel_id, q))
                s0 -= xw * u0
                s1 -= xw * u1
                s2 -= xw * u2
        acceleration[a, 0] = f0
        acceleration[a, 1] = f1
        xsph[a, 0] = xsph_eps * s0
        xsph[a, 1] = xsph_eps * s1
        if dim == 3:
            acceleration[a, 2] = f2
            xsph[a, 2] = xsph_eps * s2


@numba.njit(cache=True, parallel=True)
def concentration_gradient(position, mass, density, kind, nbr, count, periodic, length,
                           kernel_id, h, dw_factor, grad_c):
    """``grad C_a = sum_b m_b / rho_b grad_a W_ab`` for fluid particles (particle shifting).

    Zero on a uniform arrangement; it points towards where particles are denser, so moving
    particles against it (:func:`apply_shifting`) evens out their spacing.
    """
    n, dim = position.shape
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    for a in numba.prange(n):
        if kind[a] != FLUID:
            continue
        xa0 = position[a, 0]
        xa1 = position[a, 1]
        xa2 = position[a, 2] if dim == 3 else 0.0
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        for j in range(count[a]):
            b = nbr[a, j]
            d0 = minimum_image(xa0 - position[b, 0], px, lx)
            d1 = minimum_image(xa1 - position[b, 1], py, ly)
            d2 = 0.0
            r2 = d0 * d0 + d1 * d1
            if dim == 3:
                d2 = minimum_image(xa2 - position[b, 2], pz, lz)
                r2 += d2 * d2
            if r2 >= support2 or r2 == 0.0:
                continue
            r = math.sqrt(r2)
            g = mass[b] / density[b] * dw_factor * kernel_shape_dq(kernel_id, r * inv_h) / r
            c0 += g * d0
            c1 += g * d1
            c2 += g * d2
        grad_c[a, 0] = c0
        grad_c[a, 1] = c1
        if dim == 3:
            grad_c[a, 2] = c2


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
        if kind[a] != FLUID:
            continue
        for k in range(dim):
            position[a, k] -= d * grad_c[a, k]


@numba.njit(cache=True, parallel=True)
def tracer_velocity_pass(position, velocity, mass, density, kind, nbr, count, periodic,
                         length, kernel_id, h, transport):
    """The velocity of each passive tracer: the Shepard-normalised SPH interpolation

    ``u_t = sum_f (m_f / rho_f) v_f W_tf / sum_f (m_f / rho_f) W_tf``

    over the fluid neighbours ``f`` of tracer ``t`` (METHOD.md section 5). Normalising by
    the kernel sum keeps ``u_t`` exact for uniform flow even where the tracer's kernel is
    cut by a free surface or a wall. Written to ``transport`` (moved by :func:`advance`) and
    to ``velocity`` (recorded in the history). A tracer with no fluid neighbour stops:
    ``u_t = 0``. Tracers never enter any other particle's sums.
    """
    n, dim = position.shape
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    for a in numba.prange(n):
        if kind[a] != TRACER:
            continue
        xa0 = position[a, 0]
        xa1 = position[a, 1]
        xa2 = position[a, 2] if dim == 3 else 0.0
        wsum = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        for j in range(count[a]):
            b = nbr[a, j]  # fluid neighbours only (see build_neighbour_list)
            d0 = minimum_image(xa0 - position[b, 0], px, lx)
            d1 = minimum_image(xa1 - position[b, 1], py, ly)
            r2 = d0 * d0 + d1 * d1
            if dim == 3:
                d2 = minimum_image(xa2 - position[b, 2], pz, lz)
                r2 += d2 * d2
            if r2 >= support2:
                continue
            w = interpolation_weight(mass[b], density[b],
                                     kernel_shape(kernel_id, math.sqrt(r2) * inv_h))
            wsum += w
            u0 += w * velocity[b, 0]
            u1 += w * velocity[b, 1]
            if dim == 3:
                u2 += w * velocity[b, 2]
        scale = 1.0 / wsum if wsum > 0.0 else 0.0
        transport[a, 0] = u0 * scale
        transport[a, 1] = u1 * scale
        velocity[a, 0] = u0 * scale
        velocity[a, 1] = u1 * scale
        if dim == 3:
            transport[a, 2] = u2 * scale
            velocity[a, 2] = u2 * scale


@numba.njit(cache=True)
def add_gravity(acceleration, kind, gravity):
    """``dv/dt += g`` for fluid particles; only called when the scene declares gravity.

    This and the integration updates are serial: they stream through memory once, and
    a parallel launch costs more than the loop itself below ~10^5 particles.
    """
    n, dim = acceleration.shape
    for a in range(n):
        if kind[a] == FLUID:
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
        if ka == FLUID:
            for k in range(dim):
                v = v0[a, k] + dt * acceleration[a, k]
                v_out[a, k] = v
                x_out[a, k] = x0[a, k] + dt * (v + xsph[a, k])
        elif ka == TRACER:
            for k in range(dim):
                v_out[a, k] = xsph[a, k]
                x_out[a, k] = x0[a, k] + dt * xsph[a, k]
        elif ka == INLET:
            for k in range(dim):
                v_out[a, k] = v0[a, k]
                x_out[a, k] = x0[a, k] + dt * v0[a, k]
        else:
            for k in range(dim):
                x_out[a, k] = x0[a, k]
                v_out[a, k] = v0[a, k]


@numba.njit(cache=True)
def extrapolate(x0, v0, x_half, v_half, kind, x_out, v_out):
    """The corrector's last stage: ``x = 2 x_half - x0`` for every moving particle and
    ``v = 2 v_half - v0`` for fluid (tracers and inlet particles keep ``v_half``, their
    velocity is not integrated); boundary particles keep ``x0, v0``. Every row of the
    outputs is written, so the caller needs no copy of the state first."""
    n, dim = x0.shape
    for a in range(n):
        ka = kind[a]
        if ka == BOUNDARY:
            for k in range(dim):
                x_out[a, k] = x0[a, k]
                v_out[a, k] = v0[a, k]
            continue
        for k in range(dim):
            x_out[a, k] = 2.0 * x_half[a, k] - x0[a, k]
            if ka == FLUID:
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
        if kind[a] != FLUID:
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
        if kind[a] == BOUNDARY:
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
        if kind[a] == BOUNDARY:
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
