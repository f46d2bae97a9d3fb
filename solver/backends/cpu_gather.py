"""The CPU's parity mode: the very gathers the CUDA backend runs, as prange loops, and
:class:`CpuGatherOps`, the CPU backend that runs them (``Stepper(scene, particles,
"cpu-gather")``).

The CPU's default symmetric passes visit each fluid pair once (the scatter form of
:mod:`solver.backends.sweeps`), which sums the same terms as the device's gather in
another order: the two agree to round-off. These shells run the gathers themselves
(:func:`solver.backends.passes.forces_at`, :func:`~solver.backends.passes.continuity_at`,
:func:`~solver.backends.passes.density_at`) on the CPU, with no fused multiply-add (the
simulator has none), so that they give the CUDA simulator's bits for every scheme
(tests/solver_tests/test_pair_terms.py), and a whole run the simulator's
(tests/solver_tests/test_cuda_backend.py): a full neighbour list, twice the pair
evaluations of the default, for checking a GPU result or a new term against the CPU.
The corrected scheme's passes are gathers on both backends already
(:func:`solver.backends.cpu.corrected_force_pass`).
"""

from __future__ import annotations

import numba

from .cpu_ops import CpuOps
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


class CpuGatherOps(CpuOps):
    """:class:`~solver.backends.cpu_ops.CpuOps` with the CUDA backend's gathers: a full
    neighbour list, the summation density, the forces and the delta scheme's density rate
    gathered per particle (the rate in its own pass, as on the device:
    ``fuses_continuity`` is false). The rest is the CPU backend's."""

    fuses_continuity = False
    device_name = "CPU (gather)"

    def __init__(self, setup, rows):
        super().__init__(setup, rows)
        self.half_list = False

    def summation_density(self, x, v, terms):
        density_pass(self.particles(x, v), terms.fluid, terms.kernel, self.neighbour_record(),
                     self.fluid_rows)

    def continuity(self, x, v, terms):
        continuity_pass(self.particles(x, v), terms.fluid, terms.kernel, terms.diffusion,
                        self.neighbour_record(), self.drho, self.fluid_rows)

    def forces(self, x, v, terms):
        force_pass(self.particles(x, v), terms.kernel, terms.pair, self.neighbour_record(),
                   self.acceleration, self.xsph, self.fluid_rows)
