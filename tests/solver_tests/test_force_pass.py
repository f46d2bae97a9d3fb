"""The CPU's symmetric force pass, which visits each fluid pair once
(solver.backends.cpu.force_pass), against the per-particle gathers the CUDA backend runs
(solver.backends.passes.forces_at, and continuity_at for the delta scheme's density rate,
which the CPU sums in the same sweep), on disordered states with every pair term switched
on; and the CPU's symmetric summation density (cpu.density_pass) against its gather
(passes.density_at), 1e-13 of the largest value likewise.

The two add the same terms in another order, so they agree to round-off: 1e-13 of the
largest acceleration, XSPH correction and density rate (measured: about 2e-15 in 2D and
3D). A transcription error in one term of one pair, or a pair counted twice or missed, is
of the order of the term, 1e-3 or more of the largest.

The stepper gives the symmetric passes a half list (each fluid pair once); the gathers get
the full list of the same state. The symmetric passes give the same bits with either list.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

import solver
from solver.backends import cpu
from solver.backends.passes import (
    DENSITY,
    PRESSURE,
    PRESSURE_TERM,
    SOUND,
    NeighbourList,
    density_at,
    forces_at,
)
from solver.core.neighbours import neighbour_list
from solver.geometry import build_particles
from solver.integrator import Stepper


@numba.njit(parallel=True, error_model="numpy")
def gather_force_pass(particles, kernel, terms, neighbours, acceleration, xsph, rows):
    for i in numba.prange(rows.shape[0]):
        forces_at(rows[i], particles, kernel, terms, neighbours, acceleration, xsph)


@numba.njit(parallel=True, error_model="numpy")
def gather_density_pass(particles, fluid, kernel, neighbours, rows):
    for i in numba.prange(rows.shape[0]):
        density_at(rows[i], particles, fluid, kernel, neighbours)


#: Walls, gravity, artificial viscosity with beta, laminar viscosity and XSPH, at sizes CI
#: affords, each stepped a little so that velocities, pressures and disorder are not zero.
CASES = {
    "dam_break_2d": ("dam_break_2d", {"spacing": 0.05, "numerics.beta": 0.2,
                                      "fluid.viscosity": 1e-3}, 30),
    "dam_break_3d": ("dam_break_3d", {"spacing": 0.1, "numerics.beta": 0.2,
                                      "fluid.viscosity": 1e-3}, 20),
    "taylor_green_2d": ("taylor_green_2d", {"spacing": 1 / 24, "numerics.scheme": "paper",
                                            "numerics.alpha": 0.1, "numerics.xsph_eps": 0.5},
                        20),
    # the delta scheme: continuity and density diffusion in the same sweep
    "dam_break_2d_delta": ("dam_break_2d", {"spacing": 0.05, "numerics.scheme": "delta",
                                            "fluid.viscosity": 1e-3}, 30),
    "dam_break_3d_delta": ("dam_break_3d", {"spacing": 0.1, "numerics.scheme": "delta"}, 20),
}


def _developed(case):
    name, overrides, steps = CASES[case]
    scene = solver.load_scene(name, overrides)
    stepper = Stepper(scene, build_particles(scene))
    stepper.initialise()
    for _ in range(steps):
        stepper.step(1.0)
    x, v = stepper.position, stepper.velocity
    stepper._neighbours(x, v)
    stepper._density_stage()(x, v)
    if stepper.has_walls:
        stepper._walls(x, v)
    return stepper, x, v


def _full_list(stepper, x):
    """The full neighbour list of state ``x`` (every fluid pair in both rows), which the
    gathers need; the stepper's own is a half list, unless shifting gathers over it."""
    if not stepper._half_list:
        assert stepper.shifting
        return stepper._neighbour_record()
    *_, nbr, count, _ = neighbour_list(x, stepper.kind, stepper.grid, stepper.list_radius,
                                       stepper._capacity)
    assert count[stepper._fluid_rows].sum() > 1.5 * stepper._count[stepper._fluid_rows].sum()
    return NeighbourList(nbr, count, stepper.grid.periodic, stepper.grid.length)


def _halved(stepper, x, v, neighbours):
    """The symmetric force pass's ``(acceleration, xsph, drho)`` with list ``neighbours``."""
    halved = (np.zeros_like(stepper.acceleration), np.zeros_like(stepper.xsph),
              np.zeros_like(stepper.density))
    cpu.force_pass(stepper._particles(x, v), stepper._kernel_record, stepper._pair_record,
                   stepper._continuity_record, neighbours, stepper._pair_blocks, halved,
                   stepper._fluid_rows)
    return halved


def _both(stepper, x, v):
    """``(rows, gathered, halved)``: the rates of both passes, ``(acceleration, xsph,
    drho)`` (``drho`` zero without the delta scheme)."""
    particles, neighbours = stepper._particles(x, v), _full_list(stepper, x)
    records = (particles, stepper._kernel_record, stepper._pair_record, neighbours)
    rows = stepper._fluid_rows
    gathered = (np.zeros_like(stepper.acceleration), np.zeros_like(stepper.xsph),
                np.zeros_like(stepper.density))
    gather_force_pass(*records, *gathered[:2], rows)
    continuity = stepper._continuity_record
    if continuity.enabled:
        cpu.continuity_pass(particles, stepper._fluid, stepper._kernel_record,
                            continuity.diffusion, neighbours, gathered[2])
    return rows, gathered, _halved(stepper, x, v, stepper._neighbour_record())


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_pair_once_equals_the_gather(case):
    stepper, x, v = _developed(case)
    terms = stepper._pair_record
    assert terms.alpha > 0 and terms.xsph_eps > 0
    rows, gathered, halved = _both(stepper, x, v)
    names = ("acceleration", "xsph", "drho")
    assert stepper._continuity_record.enabled == case.endswith("delta")
    if not case.endswith("delta"):
        names = names[:2]
        assert not np.any(halved[2])
    for name, g, h in zip(names, gathered, halved):
        scale = np.abs(g[rows]).max()
        assert scale > 0, name
        np.testing.assert_allclose(h[rows], g[rows], rtol=0, atol=1e-13 * scale, err_msg=name)


@pytest.mark.parametrize("case", ["dam_break_2d", "dam_break_3d", "taylor_green_2d"])
def test_summation_density_each_pair_once_equals_the_gather(case):
    stepper, x, v = _developed(case)  # walls' masses of this state: the density's input
    particles, neighbours = stepper._particles(x, v), stepper._neighbour_record()
    rows, fields = stepper._fluid_rows, (DENSITY, PRESSURE, SOUND, PRESSURE_TERM)
    cpu.density_pass(particles, stepper._fluid, stepper._kernel_record, neighbours,
                     stepper._pair_blocks, rows)
    halved = [particles[k][rows].copy() for k in fields]
    for k in fields:
        particles[k][rows] = np.nan  # the gather must write every fluid row again
    gather_density_pass(particles, stepper._fluid, stepper._kernel_record,
                        _full_list(stepper, x), rows)
    # Tait's pressure is B ((rho/rho0)^gamma - 1): a round-off d of the density moves it
    # by gamma B d/rho, so the pressure and p/rho^2 are held to 1e-13 of gamma B (/rho0^2).
    fluid = stepper._fluid
    tait_scale = {PRESSURE: fluid.gamma * fluid.tait_b,
                  PRESSURE_TERM: fluid.gamma * fluid.tait_b / fluid.rho0**2}
    for k, h in zip(fields, halved):
        g = particles[k][rows]
        scale = max(np.abs(g).max(), tait_scale.get(k, 0.0))
        assert scale > 0 and np.all(np.isfinite(h)), k
        np.testing.assert_allclose(h, g, rtol=0, atol=1e-13 * scale, err_msg=str(k))


@pytest.mark.parametrize("case", ["dam_break_3d", "dam_break_3d_delta"])
def test_half_list_gives_the_same_bits_as_the_full_list(case):
    """The half list holds each fluid pair once, in the row of its lower index: the
    symmetric passes skip the other entries of a full list, so both lists give them the
    same pairs in the same order (the density as well as the forces)."""
    stepper, x, v = _developed(case)
    half, full = stepper._neighbour_record(), _full_list(stepper, x)
    for a, b in zip(_halved(stepper, x, v, half), _halved(stepper, x, v, full)):
        np.testing.assert_array_equal(a, b)
    rows = stepper._fluid_rows
    densities = []
    for neighbours in (half, full):
        cpu.density_pass(stepper._particles(x, v), stepper._fluid, stepper._kernel_record,
                         neighbours, stepper._pair_blocks, rows)
        densities.append(stepper.density[rows].copy())
    np.testing.assert_array_equal(*densities)


def test_the_result_does_not_depend_on_the_thread_count():
    """The rows are cut into a fixed number of blocks (cpu.PAIR_BLOCKS), not one per
    thread: one thread and two give the same bits."""
    stepper, x, v = _developed("dam_break_2d_delta")
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        _, _, one = _both(stepper, x, v)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        _, _, two = _both(stepper, x, v)
    finally:
        numba.set_num_threads(threads)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a, b)


def test_scratch_follows_the_rows():
    """One scratch row per fluid particle, and each fluid storage row finds its own."""
    stepper, _, _ = _developed("dam_break_2d")
    blocks, rows = stepper._pair_blocks, stepper._fluid_rows
    assert blocks.acceleration.shape == (cpu.PAIR_BLOCKS, rows.size, 2)
    np.testing.assert_array_equal(blocks.rank[rows], np.arange(rows.size))
    assert np.all(np.delete(blocks.rank, rows) == -1)
