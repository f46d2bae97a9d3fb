"""The CPU's parity mode: the very gathers the CUDA backend runs, as prange loops.

The CPU's default symmetric passes visit each fluid pair once (the scatter form of
:mod:`solver.backends.sweeps`), which sums the same terms as the device's gather in
another order: the two agree to round-off. These shells run the gathers themselves
(:func:`solver.backends.passes.forces_at`, :func:`~solver.backends.passes.continuity_at`,
:func:`~solver.backends.passes.density_at`) on the CPU, with no fused multiply-add (the
simulator has none), so that they give the CUDA simulator's bits for every scheme
(tests/solver_tests/test_pair_terms.py): a full neighbour list, twice the pair
evaluations of the default, for checking a GPU result or a new term against the CPU.
The corrected scheme's passes are gathers on both backends already
(:func:`solver.backends.cpu.corrected_force_pass`).
"""

from __future__ import annotations

import numba

from .passes import continuity_at, density_at, forces_at


@numba.njit(cache=True, parallel=True, error_model="numpy")
def force_pass(particles, kernel, terms, neighbours, acceleration, xsph, rows):
    """Momentum equation and XSPH (26) of the ``rows``, gathered
    (:func:`solver.backends.passes.forces_at`)."""
    for i in numba.prange(rows.shape[0]):
        forces_at(rows[i], particles, kernel, terms, neighbours, acceleration, xsph)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def continuity_pass(particles, fluid, kernel, diffusion, neighbours, drho, rows):
    """The delta scheme's density rate of the ``rows``, gathered
    (:func:`solver.backends.passes.continuity_at`)."""
    for i in numba.prange(rows.shape[0]):
        continuity_at(rows[i], particles, fluid, kernel, diffusion, neighbours, drho)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def density_pass(particles, fluid, kernel, neighbours, rows):
    """Summation density (24) and Tait pressure (25) of the ``rows``, gathered
    (:func:`solver.backends.passes.density_at`)."""
    for i in numba.prange(rows.shape[0]):
        density_at(rows[i], particles, fluid, kernel, neighbours)
