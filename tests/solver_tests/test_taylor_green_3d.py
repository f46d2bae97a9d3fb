"""The 3D Taylor-Green scene (``taylor_green_3d``, Re = 1600): the built particles carry the
Brachet et al. (1983) field, divergence-free, with E = U^2/8 and the pressure that solves the
Poisson equation of the field, and a few steps run on the CPU.

The lattice of a block that fills the periodic box is a regular n^3 grid (x slowest), so the
field's derivatives are taken spectrally on it, independently of the formula in
solver/geometry.py; the reference E(t) is tests/data/reference/tgv3d_re1600_spectral512_hiocfd.csv.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import solver
from flowstruct import open_history
from solver.core.kernels import lattice_volume
from solver.core.schema import KIND_FLUID
from solver.geometry import build_particles, density_from_pressure

N = 8  # particles per side of the small scene: the fewest the periodic cell list allows


def small_scene(n=N, **overrides):
    return solver.load_scene("taylor_green_3d", spacing=2 * math.pi / n, **overrides)


def on_grid(values, n):
    """Per-particle values as an (n, n, n, ...) array indexed by x, y, z."""
    return values.reshape((n, n, n) + values.shape[1:])


def spectral_derivative(f, axis):
    """d f / d x_axis of a field periodic on [0, 2 pi) sampled at n points per side."""
    n = f.shape[axis]
    k = np.fft.fftfreq(n, d=1.0 / n)
    shape = [1, 1, 1]
    shape[axis] = n
    return np.real(np.fft.ifftn(1j * k.reshape(shape) * np.fft.fftn(f)))


def test_the_scene_is_the_workshop_case():
    scene = solver.load_scene("taylor_green_3d")
    assert scene.dimension == 3 and all(scene.domain.periodic)
    np.testing.assert_allclose(scene.domain.upper, 2 * math.pi)
    assert round(2 * math.pi / scene.spacing) == 32
    assert scene.gravity is None and not scene.walls
    assert scene.numerics.scheme == "corrected" and scene.numerics.shifting > 0
    assert scene.end_time == 20.0
    u = scene.blocks[0].amplitude
    L = (scene.domain.upper[0] - scene.domain.lower[0]) / (2 * math.pi)
    assert u * L / scene.fluid.viscosity == pytest.approx(1600.0)
    assert scene.fluid.c_s == pytest.approx(10 * u)  # Mach 0.1


def test_the_initial_field():
    n = 12
    scene = small_scene(n)
    parts = build_particles(scene)
    assert np.all(parts.kind == KIND_FLUID) and len(parts) == n**3
    x = parts.position
    u = parts.velocity
    s, c = np.sin(x), np.cos(x)
    expected = np.stack([s[:, 0] * c[:, 1] * c[:, 2], -c[:, 0] * s[:, 1] * c[:, 2],
                         np.zeros(len(x))], axis=1)
    np.testing.assert_allclose(u, expected, atol=1e-14)
    grid = on_grid(u, n)
    grad = np.stack([[spectral_derivative(grid[..., i], j) for j in range(3)]
                     for i in range(3)])
    divergence = grad[0, 0] + grad[1, 1] + grad[2, 2]
    assert np.max(np.abs(divergence)) < 1e-12
    # E = box mean of |u|^2/2 = U^2/8 (the DNS file's 0.125 at t = 0).
    assert np.mean(0.5 * np.sum(u**2, axis=1)) == pytest.approx(0.125, rel=1e-12)
    # The pressure solves lap p = -rho0 (du_i/dx_j)(du_j/dx_i), and has zero mean.
    rho0, fl = scene.fluid.rho0, scene.fluid
    rho = parts.mass / lattice_volume(scene.kernel, scene.smoothing_length, scene.spacing, 3)
    p = on_grid(fl.c_s**2 * rho0 / fl.gamma * ((rho / rho0) ** fl.gamma - 1.0), n)
    lap = sum(spectral_derivative(spectral_derivative(p, d), d) for d in range(3))
    source = -rho0 * np.einsum("ij...,ji...->...", grad, grad)
    np.testing.assert_allclose(lap, source, atol=1e-10)
    assert abs(np.mean(p)) < 1e-12
    formula = rho0 / 16 * (np.cos(2 * x[:, 0]) + np.cos(2 * x[:, 1])) * (np.cos(2 * x[:, 2]) + 2)
    np.testing.assert_allclose(rho, density_from_pressure(formula, rho0, fl.c_s, fl.gamma),
                               rtol=1e-14)


def test_a_few_steps_at_8_cubed(tmp_path):
    scene = small_scene(end_time=0.2, output_interval=0.1)
    out = tmp_path / "tgv3d.nc"
    summary = solver.run(scene, out, progress=False, threads=1)
    assert summary.steps >= 4  # at least 4 CFL steps (0.2 / (cfl h / (c_s + U)))
    ds = open_history(out)
    assert ds.time.size == 3
    # Per unit mass: the mass-weighted mean of |v|^2/2, U^2/8 up to the correlation of the
    # density variation (Mach 0.1: below 1%) with |v|^2.
    kinetic = ds.kinetic_energy.values / float(ds.mass.where(ds.kind == KIND_FLUID).sum())
    assert kinetic[0] == pytest.approx(0.125, rel=1e-2)
    # At 8^3 the vortex is resolved by 8 particles a wavelength: the energy decays, by
    # less than 2% in t = 0.2 (the DNS: 0.08%), and stays finite.
    assert np.all(np.isfinite(kinetic)) and np.all(np.diff(kinetic) < 0)
    assert kinetic[-1] > 0.98 * kinetic[0]
