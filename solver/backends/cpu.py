"""CPU backend: numba-parallel particle loops over the shared SPH primitives.

Each pair loop visits one particle ``a`` per iteration (``numba.prange``, so threads never
write to the same particle) and gathers from its neighbours ``b`` through the Verlet list
of :func:`solver.core.neighbours.build_neighbour_list`. The loop bodies are not written
here: they are the per-particle functions of :mod:`solver.backends.passes`, which the CUDA
backend compiles too, and numba inlines them into the shells below. The integration loops
(the predictor-corrector's updates, shifting, gravity, and the reductions the step checks)
are shells in the same way, around :mod:`solver.backends.integration_bodies`. Loops write
into preallocated arrays, so a step allocates nothing.

The symmetric force pass (the paper and delta schemes) is the exception to the gather:
there each fluid pair is evaluated once, from the row of its lower index, and added to
both particles (:func:`force_pass`), half the pair evaluations of the gather. The summation
density (:func:`density_pass`) visits the fluid pairs in the same way. In the delta
scheme the same sweep sums the continuity equation's density rate, whose pair terms are
symmetric too, so that scheme makes one pair sweep per evaluation where the gather makes
two. Two threads may then add into one row, so the fluid rows are cut into
:data:`PAIR_BLOCKS` blocks, each adding into its own layer of :class:`PairBlocks`, and a
second loop sums the layers of each row. The blocks are fixed, not one per thread, so the
results do not depend on the thread count; they equal the gather's to round-off.

Particle kinds are those of :mod:`solver.core.schema` (fluid, boundary, tracer, inlet). A
scene without tracers or an inlet has no rows of those kinds, and the loops skip their
branches at the cost of one integer test per particle.

The paper scheme's shells (density, walls, forces, gravity) and the integration shells
(advance, extrapolate, the checks and reductions) visit only the ``rows`` they are given,
index arrays the backend builds at each list build (:class:`solver.backends.cpu_ops.CpuOps`):
the fluid rows, the moving (non-boundary) rows, and the wall rows that list some fluid
(after one pass over every wall row per list build, which gives the walls without fluid
their background state; they keep it until the next build). In the 3D dam break three of
four rows are walls, and only one wall in six has fluid within reach: the other rows only
paid a kind test, or were merely copied (boundary rows of the integration; the stepper
keeps its scratch buffers' boundary rows equal to the state's instead), or, in the wall
pass, computed the same background state (two powers) at every evaluation. Each visited
row does the same operations as before, so the results are bitwise those of the loops over
every row; a prange loop over the fluid rows also splits the fluid evenly between the
threads, where one over every row splits the rows.

The same three pair shells are compiled with ``error_model="numpy"``: numba's default
(Python's) tests every floating-point divisor for zero, to raise ZeroDivisionError, in
the inner loop of every pair (several divisions per force pair), and a division by zero
gives IEEE infinity or NaN instead, which the step's finiteness check turns into a
:class:`solver.integrator.SimulationError`. Every non-zero division rounds as before, so
the results are bitwise the same (the 3D dam break's history, compared variable by
variable). The other passes keep the default.

No pass is compiled with ``fastmath`` (not even ``contract``, fused multiply-adds). numba
compiles a shared callee (a kernel, a pair formula) once per signature, with the flags of
the first caller that needed it (numba issue 7168), and caches that machine code: one
fastmath pass made every other pass's bits depend on which pass compiled first in the
process that filled the cache. The CPU's gather then disagreed with the CUDA simulator at
1e-15 after a run of the default backend, and agreed bitwise with a cold cache
(tests/test_architecture.py refuses ``fastmath`` in both packages).
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numba
import numpy as np
from numba.core.errors import NumbaPerformanceWarning

from .integration_bodies import (
    add_gravity_at,
    advance_at,
    advance_density_at,
    displacement2_at,
    extrapolate_at,
    shift_at,
    shift_corrected_at,
    speeds_at,
    wrap_at,
)
from .passes import (
    concentration_gradient_at,
    continuity_at,
    corrected_forces_at,
    correction_matrix_at,
    density_half_at,
    equation_of_state_at,
    forces_half_at,
    shifting_gradients_at,
    store_density_and_pressure,
    tracer_velocity_at,
    wall_state_at,
)

# The prange shells around the per-particle bodies of solver.backends.passes: a pass is
# its body applied to every particle (the body skips the kinds it does not update).


@numba.njit(cache=True, parallel=True, error_model="numpy")
def density_pass(particles, fluid, kernel, neighbours, blocks, rows):
    """Summation density (24) and Tait pressure (25) of the fluid ``rows``, each fluid
    pair visited once (:func:`passes.density_half_at`): block ``c`` of the rows sums into
    its own layer of ``blocks.density``, as in :func:`force_pass`, then each row's layers
    are summed and its state stored (:func:`passes.store_density_and_pressure`).

    The gather the CUDA backend runs, :func:`passes.density_at`, sums the same terms in
    another order: equal to round-off."""
    n, layers = rows.shape[0], blocks.density.shape[0]
    for c in numba.prange(layers):
        blocks[4][c] = 0.0
        for i in range(c * n // layers, (c + 1) * n // layers):
            density_half_at(rows[i], particles, kernel, neighbours, blocks, c)
    w_factor = kernel.w_factor
    for i in numba.prange(n):
        rho = 0.0
        for c in range(layers):
            rho += blocks[4][c, i]
        store_density_and_pressure(particles, rows[i], fluid, w_factor * rho)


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


@numba.njit(cache=True, parallel=True, error_model="numpy")
def wall_pass(particles, fluid, kernel, neighbours, rows):
    """Wall pressure from the fluid (Adami 2012) of the wall ``rows``:
    :func:`passes.wall_state_at`."""
    for i in numba.prange(rows.shape[0]):
        wall_state_at(rows[i], particles, fluid, kernel, neighbours)


#: Blocks of fluid rows in :func:`force_pass`, each with its own rate arrays. Fixed rather
#: than one per thread, so that the sums, and so the results, do not depend on the thread
#: count. Measured on the 3D dam break (2 threads): 2, 4 and 8 blocks within 3% of each
#: other; 8 leave room for more threads.
PAIR_BLOCKS = 8


class PairBlocks(NamedTuple):
    """The scratch of :func:`force_pass` and :func:`density_pass`: per block of fluid rows
    a layer of ``acceleration`` and ``xsph`` (layers, fluid, dim), of ``drho`` (layers,
    fluid; with no fluid column where the pass computes no density rate) and of the
    summed ``density`` (layers, fluid), with one row per fluid particle, and ``rank``
    (N,), the row of each fluid particle's storage row (its place in the passes' ``rows``;
    -1 for other kinds)."""

    acceleration: object
    xsph: object
    drho: object
    rank: object
    density: object


def pair_blocks(rows, n, dim, dtype, layers=None, reuse=None, continuity=False):
    """A :class:`PairBlocks` for the fluid ``rows`` of ``n`` storage rows, with
    :data:`PAIR_BLOCKS` layers unless ``layers`` is given, and a ``drho`` layer where the
    pass carries the ``continuity`` rate. The layers of ``reuse`` (the previous list
    build's) are kept when they fit: the passes set them before use."""
    layers = PAIR_BLOCKS if layers is None else layers
    shape = (layers, rows.size, dim)
    rate_shape = (layers, rows.size if continuity else 0)
    if reuse is not None and reuse.acceleration.shape == shape and reuse.rank.size == n \
            and reuse.acceleration.dtype == dtype and reuse.drho.shape == rate_shape:
        acceleration, xsph, drho, rank, density = reuse
        rank[:] = -1
    else:
        acceleration, xsph = np.zeros(shape, dtype=dtype), np.zeros(shape, dtype=dtype)
        drho = np.zeros(rate_shape, dtype=dtype)
        rank = np.full(n, -1, dtype=np.int64)
        density = np.zeros(shape[:2], dtype=dtype)
    rank[rows] = np.arange(rows.size)
    return PairBlocks(acceleration, xsph, drho, rank, density)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def force_pass(particles, kernel, terms, continuity, neighbours, blocks, rates, rows):
    """Momentum equation and XSPH (26) of the fluid ``rows``, each fluid pair visited once
    (:func:`passes.forces_half_at`), and with ``continuity.enabled`` the carried density's
    rate: block ``c`` of the rows accumulates into its own layer of ``blocks``, then each
    row's layers are summed into ``rates`` (``acceleration``, ``xsph``, ``drho``), with
    ``eps`` applied to the XSPH sum.

    Half the pair evaluations of the gathers the CUDA backend runs
    (:func:`passes.forces_at`, :func:`passes.continuity_at`), whose terms it adds in
    another order: the two agree to round-off (tests/solver_tests/test_cuda_backend.py)."""
    n, layers = rows.shape[0], blocks.acceleration.shape[0]
    for c in numba.prange(layers):
        blocks[0][c] = 0.0
        blocks[1][c] = 0.0
        blocks[2][c] = 0.0
        for i in range(c * n // layers, (c + 1) * n // layers):
            forces_half_at(rows[i], particles, kernel, terms, continuity, neighbours, blocks,
                           c)
    eps, with_rate = terms.xsph_eps, continuity.enabled
    for i in numba.prange(n):
        a = rows[i]
        for k in range(rates[0].shape[1]):
            acceleration_sum = 0.0
            xsph_sum = 0.0
            for c in range(layers):
                acceleration_sum += blocks[0][c, i, k]
                xsph_sum += blocks[1][c, i, k]
            rates[0][a, k] = acceleration_sum
            rates[1][a, k] = eps * xsph_sum
        if with_rate:
            rate_sum = 0.0
            for c in range(layers):
                rate_sum += blocks[2][c, i]
            rates[2][a] = rate_sum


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
def correction_pass(particles, kernel, neighbours, correction):
    """Kernel-gradient correction ("corrected" scheme): :func:`passes.correction_matrix_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        correction_matrix_at(a, particles, kernel, neighbours, correction)


@numba.njit(cache=True, parallel=True)
def corrected_force_pass(particles, fluid, kernel, terms, neighbours, correction, rates):
    """Momentum and continuity of the "corrected" scheme: :func:`passes.corrected_forces_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        corrected_forces_at(a, particles, fluid, kernel, terms, neighbours, correction, rates)


@numba.njit(cache=True, parallel=True)
def shifting_gradients_pass(particles, kernel, neighbours, correction, gradients):
    """What the corrected shift needs: :func:`passes.shifting_gradients_at`."""
    for a in numba.prange(particles.kind.shape[0]):
        shifting_gradients_at(a, particles, kernel, neighbours, correction, gradients)


# The shells around the per-particle bodies of solver.backends.integration_bodies. The
# updates are serial loops: they stream through memory once, and a parallel launch costs
# more than the loop itself below ~10^5 particles, and far more on a loaded machine (as
# prange loops the 3D dam break's integration took 12-22% of a step against 3-5%; shifting,
# once per step, runs in parallel). They are compiled with parallel=True nevertheless, for
# numba's parallel pipeline, which propagates the copies its inliner makes of a body's
# array arguments: the serial pipeline keeps them, and advance and extrapolate ran 5x,
# max_displacement 9x slower than the loops written out. With no prange in them numba
# would warn that nothing was parallelised; that warning is silenced for this file only.
warnings.filterwarnings(
    "ignore", message=r"(?s).*The keyword argument 'parallel=True' was specified.*"
    r"solver[/\\]backends[/\\]cpu\.py", category=NumbaPerformanceWarning)


@numba.njit(cache=True, parallel=True)
def apply_shifting(position, grad_c, kind, d):
    """Fickian particle shifting: ``x_a -= d grad C_a`` with ``d = A h |v|max dt``
    (:func:`integration_bodies.shift_at`).

    Skillen et al. (2013) scale the diffusion by each particle's own speed; the global
    maximum is used here instead (as Sun et al. 2017 do with the Mach number), because the
    lattice degrades first at stagnation points, where the local speed is zero. Moves
    particles, not fluid: velocities are left as they are, so momentum stays exactly
    conserved (a Taylor correction of the velocity, Xu et al. 2009, was tried and changed
    the Taylor-Green error by less than 1%).
    """
    for a in numba.prange(position.shape[0]):
        shift_at(a, position, grad_c, kind, d)


@numba.njit(cache=True, parallel=True)
def apply_corrected_shifting(state, gradients, kind, d, cap):
    """The "corrected" scheme's shift, ``x_a -= d grad C_a`` (at most ``cap``) with the
    velocity and density moved along (:func:`integration_bodies.shift_corrected_at`)."""
    for a in numba.prange(kind.shape[0]):
        shift_corrected_at(a, state, gradients, kind, d, cap)


@numba.njit(cache=True, parallel=True)
def add_gravity(acceleration, kind, gravity, rows):
    """``dv/dt += g`` for the fluid ``rows`` (:func:`integration_bodies.add_gravity_at`);
    only called when the scene declares gravity."""
    for i in range(rows.shape[0]):
        add_gravity_at(rows[i], acceleration, kind, gravity)


@numba.njit(cache=True, parallel=True)
def advance(x0, v0, acceleration, xsph, kind, dt, out, rows):
    """One explicit update of length ``dt`` from ``(x0, v0)`` into ``out = (x_out,
    v_out)``, by kind (:func:`integration_bodies.advance_at`): the predictor's, and the
    corrector's first stage. Only the moving ``rows`` are updated (module docstring)."""
    for i in range(rows.shape[0]):
        advance_at(rows[i], x0, v0, acceleration, xsph, kind, dt, out)


@numba.njit(cache=True, parallel=True)
def advance_density(rho0, drho, kind, dt, rho_out):
    """``rho = rho0 + dt drho/dt`` for fluid, ``rho0`` for the others: the "delta"
    scheme's density update (:func:`integration_bodies.advance_density_at`)."""
    for a in range(rho0.shape[0]):
        advance_density_at(a, rho0, drho, kind, dt, rho_out)


@numba.njit(cache=True, parallel=True)
def extrapolate(x0, v0, x_half, v_half, kind, x_out, v_out, rows):
    """The corrector's last stage, ``x = 2 x_half - x0`` and (fluid) ``v = 2 v_half - v0``
    (:func:`integration_bodies.extrapolate_at`), of the moving ``rows``."""
    for i in range(rows.shape[0]):
        a = rows[i]
        extrapolate_at(a, x0, v0, x_half, v_half, kind, x_out, v_out)


@numba.njit(cache=True, parallel=True)
def step_limits(velocity, acceleration, kind, rows):
    """``(max |v|, max |a|, all finite)`` over the fluid ``rows``, in one pass
    (:func:`integration_bodies.speeds_at`)."""
    vmax2 = 0.0
    amax2 = 0.0
    finite = True
    for i in range(rows.shape[0]):
        v2, a2, ok = speeds_at(rows[i], velocity, acceleration, kind)
        if not ok:
            finite = False
        vmax2 = max(vmax2, v2)
        amax2 = max(amax2, a2)
    return math.sqrt(vmax2), math.sqrt(amax2), finite


@numba.njit(cache=True, parallel=True)
def wrap_and_check(position, kind, lower, upper, periodic, rows):
    """Wrap the moving ``rows`` (ascending) on periodic axes; return the first escaped
    particle or -1 (:func:`integration_bodies.wrap_at`): the caller stops the run with a
    clear message."""
    for i in range(rows.shape[0]):
        a = rows[i]
        if wrap_at(a, position, kind, lower, upper, periodic):
            return a
    return -1


@numba.njit(cache=True, parallel=True)
def max_displacement(x0, x1, kind, periodic, length, rows):
    """Largest distance a particle of the moving ``rows`` moved between two states
    (periodic-aware; :func:`integration_bodies.displacement2_at`)."""
    worst = 0.0
    for i in range(rows.shape[0]):
        worst = max(worst, displacement2_at(rows[i], x0, x1, kind, periodic, length))
    return math.sqrt(worst)


def permute(order: np.ndarray, *arrays: np.ndarray) -> list[np.ndarray]:
    """The arrays re-ordered by ``order`` (new storage order = cell order)."""
    return [np.ascontiguousarray(arr[order]) for arr in arrays]
