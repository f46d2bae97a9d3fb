"""The per-particle bodies of the integration loops, written once for both backends.

The predictor-corrector of :mod:`solver.integrator` (Monaghan 1989) moves each particle by
its own rows only: no pairs, one particle ``a`` per call. Each function here is that
particle's update, a plain Python function registered with
:func:`solver.core.jit.sph_function` exactly like the pair-loop bodies of
:mod:`solver.backends.passes`: numba inlines it into the CPU loops of
:mod:`solver.backends.cpu`, and :func:`solver.core.jit.cuda_device_functions` compiles the
same source as a CUDA device function, which :mod:`solver.backends.cuda_kernels` calls from
one thread per particle. The two targets therefore do the same operations in the same order
(bitwise equal under the CUDA simulator, tests/solver_tests/test_cuda_backend.py).

The reductions (|v|max and |a|max, the escaped particle, the largest displacement) are
split the same way: the body returns the particle's value, the CPU shell reduces over the
particles in a serial loop and the CUDA shell reduces within a block in shared memory and
across blocks with atomics.

Particle kinds are those of :mod:`solver.core.schema`. The bodies take plain arrays (no
records): each is called from a loop that does nothing else, and none has more than eight
arguments.
"""

from __future__ import annotations

import math

from ..core.jit import sph_function
from ..core.neighbours import minimum_image
from ..core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER


@sph_function(inline=True)
def advance_at(a, x0, v0, acceleration, xsph, kind, dt, out):
    """One explicit update of length ``dt`` of particle ``a`` from ``(x0, v0)`` into
    ``out = (x_out, v_out)``, by kind:

    - fluid: ``v = v0 + dt a``, ``x = x0 + dt (v + xsph)``;
    - tracer: ``x = x0 + dt u``, ``v = u``, with ``u`` the interpolated fluid velocity that
      the tracer pass left in ``xsph`` (a tracer has no momentum of its own);
    - inlet: ``x = x0 + dt v0`` (the nozzle's prescribed velocity);
    - boundary: fixed.

    The predictor and the corrector of :mod:`solver.integrator` are both this update with
    ``dt/2``; the corrector's velocity enters the position update, as in Monaghan (1989).
    """
    x_out, v_out = out
    dim = x0.shape[1]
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


@sph_function(inline=True)
def advance_density_at(a, rho0, drho, kind, dt, rho_out):
    """``rho = rho0 + dt drho/dt`` for a fluid particle ``a``; another keeps ``rho0``
    (walls' density is the wall pass's, the others carry none). The "delta" scheme's
    density update."""
    if kind[a] == KIND_FLUID:
        rho_out[a] = rho0[a] + dt * drho[a]
    else:
        rho_out[a] = rho0[a]


@sph_function(inline=True)
def extrapolate_at(a, x0, v0, x_half, v_half, kind, x_out, v_out):
    """The corrector's last stage for particle ``a``: ``x = 2 x_half - x0`` for a moving
    particle and ``v = 2 v_half - v0`` for fluid (tracers and inlet particles keep
    ``v_half``, their velocity is not integrated); a boundary particle keeps ``x0, v0``.
    Every row of the outputs is written, so the caller needs no copy of the state first."""
    dim = x0.shape[1]
    ka = kind[a]
    if ka == KIND_BOUNDARY:
        for k in range(dim):
            x_out[a, k] = x0[a, k]
            v_out[a, k] = v0[a, k]
        return
    for k in range(dim):
        x_out[a, k] = 2.0 * x_half[a, k] - x0[a, k]
        if ka == KIND_FLUID:
            v_out[a, k] = 2.0 * v_half[a, k] - v0[a, k]
        else:
            v_out[a, k] = v_half[a, k]


@sph_function(inline=True)
def add_gravity_at(a, acceleration, kind, gravity):
    """``dv/dt += g`` for a fluid particle ``a``."""
    if kind[a] == KIND_FLUID:
        for k in range(acceleration.shape[1]):
            acceleration[a, k] += gravity[k]


@sph_function(inline=True)
def shift_at(a, position, grad_c, kind, d):
    """Fickian particle shifting of a fluid particle ``a``: ``x_a -= d grad C_a``, with
    ``d = A h |v|max dt`` (see :func:`solver.backends.cpu.apply_shifting`)."""
    if kind[a] == KIND_FLUID:
        for k in range(position.shape[1]):
            position[a, k] -= d * grad_c[a, k]


@sph_function(inline=True)
def shift_corrected_at(a, state, gradients, kind, d, cap):
    """The "corrected" scheme's shift of fluid particle ``a`` (docs/method.md §1):
    ``dr = -d grad C_a``, at most ``cap`` long, and the fields moved with it to first order,
    ``v_a += grad v_a . dr``, ``rho_a += grad rho_a . dr`` (Xu et al. 2009; Negi &
    Ramachandran 2022), so the shift moves particles through the flow, not the flow with
    them. ``state = (position, velocity, density)`` is written through its index,
    ``gradients`` is a :class:`solver.backends.passes.ShiftingGradients`."""
    if kind[a] != KIND_FLUID:
        return
    dim = state[0].shape[1]
    grad_c, grad_v, grad_rho = gradients[0], gradients[1], gradients[2]
    s0 = -d * grad_c[a, 0]
    s1 = -d * grad_c[a, 1]
    s2 = -d * grad_c[a, 2] if dim == 3 else 0.0
    size = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if size > cap:
        s0 *= cap / size
        s1 *= cap / size
        s2 *= cap / size
    for i in range(dim):
        state[1][a, i] += grad_v[a, i, 0] * s0 + grad_v[a, i, 1] * s1 + grad_v[a, i, 2] * s2
    state[2][a] += grad_rho[a, 0] * s0 + grad_rho[a, 1] * s1 + grad_rho[a, 2] * s2
    state[0][a, 0] += s0
    state[0][a, 1] += s1
    if dim == 3:
        state[0][a, 2] += s2


@sph_function(inline=True)
def speeds_at(a, velocity, acceleration, kind):
    """``(|v_a|^2, |a_a|^2, both finite)`` of a fluid particle ``a``; ``(0, 0, True)`` for
    another kind (it takes no part in the time step)."""
    v2 = 0.0
    a2 = 0.0
    if kind[a] != KIND_FLUID:
        return v2, a2, True
    for k in range(velocity.shape[1]):
        v2 += velocity[a, k] * velocity[a, k]
        a2 += acceleration[a, k] * acceleration[a, k]
    return v2, a2, math.isfinite(v2) and math.isfinite(a2)


@sph_function(inline=True)
def wrap_at(a, position, kind, lower, upper, periodic):
    """Wrap a moving particle ``a`` on the periodic axes; whether it has escaped.

    A moving (fluid, tracer or inlet) particle outside the domain on a non-periodic axis,
    or with a non-finite coordinate, has escaped (the axes after the first bad one are
    left as they are).
    """
    if kind[a] == KIND_BOUNDARY:
        return False
    for k in range(position.shape[1]):
        x = position[a, k]
        if not math.isfinite(x):
            return True
        if periodic[k]:
            span = upper[k] - lower[k]
            if x < lower[k] or x >= upper[k]:
                x = lower[k] + (x - lower[k]) % span
                if x >= upper[k]:  # round-off of the modulo
                    x = lower[k]
                position[a, k] = x
        elif x < lower[k] or x > upper[k]:
            return True
    return False


@sph_function(inline=True)
def displacement2_at(a, x0, x1, kind, periodic, length):
    """Squared distance moving particle ``a`` moved from ``x0`` to ``x1`` (periodic-aware);
    0 for a boundary particle. A non-finite displacement counts as infinite, so that the
    list is rebuilt (and the step then fails) on either target."""
    d2 = 0.0
    if kind[a] == KIND_BOUNDARY:
        return d2
    for k in range(x0.shape[1]):
        d = minimum_image(x1[a, k] - x0[a, k], periodic[k], length[k])
        d2 += d * d
    if not math.isfinite(d2):
        d2 = math.inf
    return d2
