"""Sweeps fused from pair terms (solver.core.pair_terms, solver.backends.sweeps).

- The CPU's parity mode (solver.backends.cpu_gather, and the corrected scheme's gather)
  gives the CUDA simulator's bits, for the paper, delta and corrected schemes: forces,
  XSPH, density rates and the summation density, on tiny disordered states with walls,
  gravity and a periodic box, every pair term switched on.
- A term added to a scheme (Antuono's full delta-SPH diffusion, ``DELTA_ANTUONO``) runs in
  both forms and on both targets from its one function: the CPU's scatter equals its
  gather to round-off (1e-13 of the largest rate: the same terms in another order), the
  simulator gives the CPU gather's bits, and the term vanishes on a linear density field
  on a disordered arrangement (1e-10 of Molteni's diffusion there, which does not).
- The generator refuses what it cannot fuse (a gather-only term in the scatter form).

The CUDA side runs in a subprocess (``NUMBA_ENABLE_CUDASIM`` must be set before numba is
imported): this file run as a script, on the states the test saved.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]

#: Tiny scenes: walls and gravity (2D, 3D), and a periodic box.
CASES = {
    "dam_break_2d": ("dam_break_2d", {"spacing": 0.2, "wall.0.upper": [2.0, 2.4],
                                      "wall.0.layers": 1, "domain.lower": [-0.7, -0.7],
                                      "domain.upper": [2.7, 3.2]}),
    "taylor_green_2d": ("taylor_green_2d", {"spacing": 0.125, "neighbours": 16}),
    "still_water_3d": ("still_water_3d", {"spacing": 0.125, "neighbours": 55,
                                          "wall.0.layers": 1,
                                          "wall.0.upper": [0.5, 0.5, 0.375],
                                          "domain.lower": [-0.2, -0.2, -0.2],
                                          "domain.upper": [0.7, 0.7, 0.6]}),
}

#: Every optional term on: Monaghan's alpha and beta, Morris's nu, XSPH.
ALPHA, BETA, NU, XSPH_EPS = 0.1, 0.2, 1e-3, 0.3


class DensityGradient(NamedTuple):
    """The ``fields`` record Antuono's diffusion reads."""

    grad_rho: object


def developed_state(case, seed=0):
    """A disordered state of ``case``: the scene's particles, the fluid jittered by 0.1
    of the spacing, random velocities and densities (1% about rho0) with their Tait
    pressure, and the full neighbour list; as a dict of arrays and scalars."""
    import solver
    from solver.core.kernels import KernelConstants
    from solver.core.neighbours import make_grid, neighbour_list
    from solver.core.physics import sound_speed, tait_pressure
    from solver.core.schema import KIND_FLUID
    from solver.geometry import build_particles

    scene_name, overrides = CASES[case]
    scene = solver.load_scene(scene_name, overrides)
    ps = build_particles(scene)
    rng = np.random.default_rng(seed)
    x, kind = np.array(ps.position, dtype=float), np.asarray(ps.kind, dtype=np.int8)
    fluid_rows = kind == KIND_FLUID
    dim, dx, fl = scene.dimension, scene.spacing, scene.fluid
    x[fluid_rows] += 0.1 * dx * rng.uniform(-1, 1, (fluid_rows.sum(), dim))
    n = x.shape[0]
    v = 0.05 * fl.c_s * rng.uniform(-1, 1, (n, dim)) * fluid_rows[:, None]
    rho = fl.rho0 * (1.0 + 0.01 * rng.uniform(-1, 1, n))
    tait_b = fl.c_s**2 * fl.rho0 / fl.gamma
    p = np.array([tait_pressure(r, fl.rho0, tait_b, fl.gamma, 0.0) for r in rho])
    k = KernelConstants(scene.kernel, scene.smoothing_length, dim)
    grid = make_grid(scene.domain.lower, scene.domain.upper, scene.domain.periodic,
                     k.support)
    *_, nbr, count, _ = neighbour_list(x, kind, grid, k.support, 64)
    gravity = np.zeros(3)
    gravity[:dim] = scene.gravity if scene.gravity is not None else 0.0
    grad_rho = rng.uniform(-1, 1, (n, 3))
    grad_rho[:, dim:] = 0.0
    return dict(position=x, velocity=v, mass=rho * dx**dim, density=rho, pressure=p,
                sound=np.array([sound_speed(r, fl.rho0, fl.c_s, fl.gamma) for r in rho]),
                kind=kind, pressure_term=p / rho**2, nbr=nbr, count=count,
                periodic=np.asarray(grid.periodic), length=np.asarray(grid.length),
                kernel=np.array([k.kernel_id, k.h, k.w_factor, k.dw_factor]),
                fluid=np.array([fl.rho0, tait_b, fl.gamma, 0.0, 1.0, fl.c_s, dx**dim]),
                gravity=gravity, grad_rho=grad_rho,
                matrix=np.eye(3) + 0.05 * rng.uniform(-1, 1, (n, 3, 3)),
                complete=(rng.uniform(0, 1, n) > 0.3).astype(float))


def records(s, transposed=False):
    """The pass records of state ``s`` (``transposed``: the device's ``nbr[j, a]``)."""
    from solver.backends.passes import (
        Correction,
        CorrectedTerms,
        FluidTerms,
        KernelTerms,
        NeighbourList,
        PairTerms,
        Particles,
    )

    kid, h, w_factor, dw_factor = s["kernel"]
    rho0, tait_b, gamma, background, clamp, c_s, volume = s["fluid"]
    particles = Particles(*(s[name].copy() for name in Particles._fields))
    nbr = np.ascontiguousarray(s["nbr"].T) if transposed else s["nbr"]
    diffusion = 0.1 * h * c_s
    return dict(
        particles=particles, kernel=KernelTerms(int(kid), h, w_factor, dw_factor),
        fluid=FluidTerms(rho0, tait_b, gamma, background, bool(clamp), c_s, volume,
                         s["gravity"]),
        terms=PairTerms(ALPHA, BETA, NU, XSPH_EPS), diffusion=diffusion,
        corrected=CorrectedTerms(ALPHA, BETA, NU, 1e-4 * h * h, diffusion, XSPH_EPS),
        neighbours=NeighbourList(nbr, s["count"], s["periodic"], s["length"]),
        correction=Correction(s["matrix"].copy(), s["complete"].copy()))


def antuono_coefficients(r):
    from solver.core.pair_terms import Coefficients

    h = r["kernel"].h
    return Coefficients(h, ALPHA, BETA, NU, 0.01 * h * h, XSPH_EPS, r["diffusion"],
                        (0.0, 0.0, 0.0), True)


def outputs(n, dim):
    return np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n)


def cpu_results(s):
    """Every pass's output on the CPU: the parity-mode gathers."""
    from solver.backends import cpu, cpu_gather
    from solver.backends.passes import Rates

    r = records(s)
    n, dim = s["position"].shape
    rows = np.arange(n)
    out = {}
    acc, xsph, drho = outputs(n, dim)
    cpu_gather.force_pass(r["particles"], r["kernel"], r["terms"], r["neighbours"], acc,
                          xsph, rows)
    cpu_gather.continuity_pass(r["particles"], r["fluid"], r["kernel"], r["diffusion"],
                               r["neighbours"], drho, rows)
    out.update(paper_acceleration=acc, paper_xsph=xsph, delta_drho=drho)
    acc, xsph, drho = outputs(n, dim)
    cpu.corrected_force_pass(r["particles"], r["fluid"], r["kernel"], r["corrected"],
                             r["neighbours"], r["correction"], Rates(acc, drho, xsph))
    out.update(corrected_acceleration=acc, corrected_xsph=xsph, corrected_drho=drho)
    cpu_gather.density_pass(r["particles"], r["fluid"], r["kernel"], r["neighbours"], rows)
    for name in ("density", "pressure", "sound", "pressure_term"):
        out[f"summation_{name}"] = getattr(r["particles"], name)
    out["antuono"] = antuono_cpu(s, "gather")
    return out


def simulate(state_path, out_path):
    """The CUDA side (run under the simulator, in a subprocess): the same passes as
    :func:`cpu_results`, through the CUDA backend's kernels."""
    from numba import cuda as numba_cuda

    from solver.backends import cuda_kernels as k
    from solver.core.jit import cuda_device_functions

    s = dict(np.load(state_path))
    r = records(s, transposed=True)
    n, dim = s["position"].shape
    out = {}
    acc, xsph, drho = outputs(n, dim)
    k.launch(k.force_pass, n, r["particles"], r["kernel"], r["terms"], r["neighbours"],
             acc, xsph)
    k.launch(k.continuity_pass, n, r["particles"], r["fluid"], r["kernel"], r["diffusion"],
             r["neighbours"], drho)
    out.update(paper_acceleration=acc, paper_xsph=xsph, delta_drho=drho)
    acc, xsph, drho = outputs(n, dim)
    k.launch(k.corrected_force_pass, n, r["particles"], r["fluid"], r["kernel"],
             r["corrected"], r["neighbours"], r["correction"], (acc, drho, xsph))
    out.update(corrected_acceleration=acc, corrected_xsph=xsph, corrected_drho=drho)
    k.launch(k.density_pass, n, r["particles"], r["fluid"], r["kernel"], r["neighbours"])
    for name in ("density", "pressure", "sound", "pressure_term"):
        out[f"summation_{name}"] = getattr(r["particles"], name)
    antuono_sweeps()
    global cuda, ANTUONO  # the simulator swaps a kernel's global ``cuda`` while it runs
    cuda, ANTUONO = numba_cuda, cuda_device_functions()["antuono_gather"]
    r = records(s, transposed=True)  # the state before the summation density
    acc, xsph, drho = outputs(n, dim)
    k.launch(numba_cuda.jit(antuono_thread), n, r["particles"], r["kernel"],
             antuono_coefficients(r), DensityGradient(s["grad_rho"]), r["neighbours"],
             (acc, xsph, drho))
    out["antuono"] = drho
    np.savez(out_path, **out)


def antuono_thread(particles, kernel, c, fields, neighbours, rates):
    """The CUDA kernel of the Antuono scheme's gather (:func:`simulate` compiles it)."""
    a = cuda.grid(1)  # noqa: F821  (set by simulate)
    if a < particles.kind.shape[0]:
        ANTUONO(a, particles, kernel, c, fields, neighbours, rates)  # noqa: F821


def antuono_sweeps():
    """The gather and scatter sweeps of the scheme with Antuono's diffusion."""
    from solver.backends.sweeps import sweep
    from solver.core.pair_terms import DELTA_ANTUONO

    return (sweep("antuono_gather", DELTA_ANTUONO),
            sweep("antuono_scatter", DELTA_ANTUONO, "scatter"))


def antuono_cpu(s, form, grad_rho=None):
    """``drho/dt`` of the Antuono scheme on the CPU, gathered or scattered (one block of
    rows, serially)."""
    from solver.backends.cpu import pair_blocks
    from solver.core.schema import KIND_FLUID

    r = records(s)
    n, dim = s["position"].shape
    fields = DensityGradient(s["grad_rho"] if grad_rho is None else grad_rho)
    c = antuono_coefficients(r)
    gather, scatter = antuono_sweeps()
    if form == "gather":
        rates = outputs(n, dim)
        _run_gather(gather, r["particles"], r["kernel"], c, fields, r["neighbours"], rates)
        return rates[2]
    rows = np.flatnonzero(s["kind"] == KIND_FLUID)
    blocks = pair_blocks(rows, n, dim, np.float64, layers=1, continuity=True)
    _run_scatter(scatter, r["particles"], r["kernel"], c, fields, r["neighbours"], blocks,
                 rows)
    drho = np.zeros(n)
    drho[rows] = blocks.drho[0]
    return drho


@numba.njit
def _run_gather(body, particles, kernel, c, fields, neighbours, rates):
    for a in range(particles.kind.shape[0]):
        body(a, particles, kernel, c, fields, neighbours, rates)


@numba.njit
def _run_scatter(body, particles, kernel, c, fields, neighbours, blocks, rows):
    for i in range(rows.shape[0]):
        body(rows[i], particles, kernel, c, fields, neighbours, blocks, 0)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``{case: (cpu, gpu)}``: every case's passes on both, the CUDA side in one
    subprocess under the simulator."""
    tmp = tmp_path_factory.mktemp("pair_terms")
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    results = {}
    for case in CASES:
        state = developed_state(case)
        np.savez(tmp / f"{case}.npz", **state)
        proc = subprocess.run([sys.executable, __file__, str(tmp / f"{case}.npz"),
                               str(tmp / f"{case}_gpu.npz")], env=env, cwd=REPO,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"simulated passes failed:\n{proc.stderr[-4000:]}"
        results[case] = (cpu_results(state), dict(np.load(tmp / f"{case}_gpu.npz")))
    return results




#: How far one pass's CPU gather may be from the simulator's, in float64 epsilons of the
#: array's largest entry: nothing, whatever numba's cache holds (see below).
PASS_TOLERANCE_EPS = 0.0


@pytest.mark.parametrize("case", sorted(CASES))
def test_cpu_gather_agrees_with_the_simulator_pass_by_pass(simulated, case):
    cpu, gpu = simulated[case]
    assert set(cpu) == set(gpu)
    for name in sorted(cpu):
        assert np.abs(cpu[name]).max() > 0.0, name  # every pass wrote something
        # Bitwise, whatever numba's cache holds: no pass is compiled with fastmath (a
        # contracting force pass once gave the gathers' shared callees fused multiply-adds,
        # 1e-15 off, when it was compiled first; tests/test_architecture.py).
        np.testing.assert_array_equal(gpu[name], cpu[name], err_msg=f"{case}: {name}")


@pytest.mark.parametrize("case", sorted(CASES))
def test_new_term_scatter_equals_gather(case):
    s = developed_state(case)
    gathered, scattered = antuono_cpu(s, "gather"), antuono_cpu(s, "scatter")
    scale = np.abs(gathered).max()
    assert scale > 0.0
    np.testing.assert_allclose(scattered, gathered, rtol=0.0, atol=1e-13 * scale)


def test_antuono_diffusion_vanishes_on_a_linear_density():
    """``psi_ab . grad W`` is zero pair by pair when ``rho`` is linear and the gradients
    are its slope; Molteni's diffusion (no hydrostatic part: no gravity here) is not."""
    from solver.backends import cpu_gather

    s = developed_state("dam_break_2d", seed=3)
    slope = np.array([3.0, -7.0, 0.0])
    s["density"] = s["fluid"][0] + s["position"] @ slope[:2]
    s["velocity"][:] = 0.0  # no continuity term: the rate is the diffusion alone
    s["gravity"][:] = 0.0
    antuono = antuono_cpu(s, "gather", grad_rho=np.tile(slope, (s["kind"].size, 1)))
    r = records(s)
    molteni = np.zeros_like(antuono)
    cpu_gather.continuity_pass(r["particles"], r["fluid"], r["kernel"], r["diffusion"],
                               r["neighbours"], molteni, np.arange(molteni.size))
    assert np.abs(molteni).max() > 1e-3
    assert np.abs(antuono).max() <= 1e-10 * np.abs(molteni).max()


def test_scatter_of_a_gather_only_term_is_refused():
    from solver.backends.sweeps import render
    from solver.core.pair_terms import CORRECTED

    with pytest.raises(ValueError, match="scatter"):
        render("corrected_scatter", CORRECTED, "scatter")


def test_each_scheme_term_is_declared_once():
    """Every term of a scheme names a known channel and symmetry, and each scheme lists a
    term once."""
    from solver.core import pair_terms as pt

    for scheme in (pt.PAPER, pt.DELTA, pt.CORRECTED, pt.DELTA_ANTUONO):
        assert len({t.name for t in scheme}) == len(scheme)
        for term in scheme:
            assert term.channel in pt.CHANNELS
            assert term.symmetry in (pt.ANTISYMMETRIC, pt.SYMMETRIC, pt.GATHER_ONLY)
    assert pt.PAPER == (pt.pressure, pt.monaghan_av, pt.morris_viscosity, pt.xsph)


if __name__ == "__main__":
    simulate(sys.argv[1], sys.argv[2])
