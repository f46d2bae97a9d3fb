"""solver.geometry: the initial particles of a scene (fluid lattices for the blocks, layered
box walls), their counts, spacing, velocities and masses against hand counts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _scene_texts import MINIMAL, check_particles
from solver.core.kernels import lattice_volume
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID
from solver.geometry import build_particles, density_from_pressure
from solver.scene import load_scene, scene_from_toml


def test_dam_break_2d_counts_and_layout():
    scene = load_scene("dam_break_2d", spacing=0.05)
    parts = build_particles(scene)
    dx = 0.05
    # 20 x 40 fluid; walls: the extended lattice (3+100+3) x (3+60) minus the inner 100 x 60.
    assert parts.counts() == {"fluid": 800, "boundary": 106 * 63 - 100 * 60, "tracer": 0}
    fluid = parts.position[parts.kind == KIND_FLUID]
    wall = parts.position[parts.kind == KIND_BOUNDARY]
    np.testing.assert_allclose(fluid.min(axis=0), [dx / 2, dx / 2])
    np.testing.assert_allclose(fluid.max(axis=0), [1 - dx / 2, 2 - dx / 2])
    # First wall layer dx/2 outside the face, three layers, corners included.
    left = np.unique(np.round(wall[wall[:, 0] < 0, 0], 9))
    np.testing.assert_allclose(left, [-2.5 * dx, -1.5 * dx, -0.5 * dx])
    np.testing.assert_allclose(wall.min(axis=0), [-2.5 * dx, -2.5 * dx])
    # Open top: the side walls stop at the inner box's top (y = 3), no lid.
    np.testing.assert_allclose(wall[:, 1].max(), 3 - dx / 2)
    np.testing.assert_allclose(wall[:, 0].max(), 5 + 2.5 * dx)
    check_particles(scene, parts)


def test_the_fluid_lattice_has_the_spacing():
    scene = load_scene("dam_break_2d", spacing=0.05)
    parts = build_particles(scene)
    fluid = parts.position[parts.kind == KIND_FLUID]
    assert len(parts) == parts.counts()["fluid"] + parts.counts()["boundary"]
    assert parts.dimension == 2
    for d in range(2):
        steps = np.diff(np.unique(np.round(fluid[:, d], 12)))
        np.testing.assert_allclose(steps, 0.05, rtol=1e-9)
    # x varies slowest within a block (the lattice is C-ordered by axis).
    assert np.all(np.diff(fluid[:, 0]) >= 0)


def test_still_water_3d_counts():
    parts = build_particles(load_scene("still_water_3d"))
    # 0.5/0.025 = 20, 0.3/0.025 = 12; walls on five faces, 3 layers, tank 20 x 20 x 20.
    assert parts.counts()["fluid"] == 20 * 20 * 12
    assert parts.counts()["boundary"] == 26 * 26 * 23 - 20 * 20 * 20


def test_hydrostatic_masses():
    scene = load_scene("still_water_2d", spacing=0.05)
    parts = build_particles(scene)
    fluid = parts.kind == KIND_FLUID
    y, m = parts.position[fluid, 1], parts.mass[fluid]
    # Heavier at depth: mass falls monotonically with height.
    rows = np.unique(np.round(y, 9))
    row_mass = np.array([m[np.isclose(y, r)].mean() for r in rows])
    assert np.all(np.diff(row_mass) < 0)
    # Exactly the inverse Tait density of rho0 g (H - y).
    fl = scene.fluid
    rho = fl.rho0 * (1 + fl.gamma * fl.rho0 * 9.81 * (0.5 - y) / (fl.c_s**2 * fl.rho0)) ** (
        1 / fl.gamma
    )
    volume = lattice_volume(scene.kernel, scene.smoothing_length, 0.05, 2)
    np.testing.assert_allclose(m, rho * volume, rtol=1e-12)
    assert m.max() / m.min() - 1 < 0.01  # ~1% density variation for c_s = 10 sqrt(2 g H)


def test_density_from_pressure_inverts_tait():
    rho0, c_s, gamma = 1000.0, 20.0, 7.0
    p = np.array([-1e4, 0.0, 5e3, 1e5])
    rho = density_from_pressure(p, rho0, c_s, gamma)
    np.testing.assert_allclose(c_s**2 * rho0 / gamma * ((rho / rho0) ** gamma - 1), p)
    assert rho[1] == rho0
    with pytest.raises(ValueError, match="c_s"):
        density_from_pressure(-(c_s**2) * rho0 / gamma * 1.01, rho0, c_s, gamma)


def test_taylor_green_fields():
    scene = load_scene("taylor_green_2d", spacing=0.05)
    parts = build_particles(scene)
    assert parts.counts() == {"fluid": 400, "boundary": 0, "tracer": 0}
    x, y = parts.position.T
    k = 2 * math.pi
    np.testing.assert_allclose(parts.velocity[:, 0], -np.cos(k * x) * np.sin(k * y))
    np.testing.assert_allclose(parts.velocity[:, 1], np.sin(k * x) * np.cos(k * y))
    # The lattice closes across the periodic seams.
    np.testing.assert_allclose(parts.position.min(axis=0), [0.025, 0.025])
    np.testing.assert_allclose(parts.position.max(axis=0), [0.975, 0.975])
    fl = scene.fluid
    p = -0.25 * fl.rho0 * (np.cos(2 * k * x) + np.cos(2 * k * y))
    volume = lattice_volume(scene.kernel, scene.smoothing_length, 0.05, 2)
    np.testing.assert_allclose(
        parts.mass, density_from_pressure(p, fl.rho0, fl.c_s, fl.gamma) * volume
    )
    assert parts.mass.min() < fl.rho0 * volume < parts.mass.max()


def test_uniform_velocity_and_overlapping_walls_deduplicated():
    text = MINIMAL.replace('pressure = "hydrostatic"', "velocity = [1.0, -2.0]")
    one = build_particles(scene_from_toml(text))
    assert np.all(one.velocity[one.kind == KIND_FLUID] == [1.0, -2.0])
    # A second, identical wall and one sharing the -x face add no particle twice.
    extra = '\n[[wall]]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\nfaces = ["-x", "+x", "-y"]\n'
    extra += '\n[[wall]]\nlower = [0.0, 0.0]\nupper = [1.0, 1.0]\nfaces = ["-x"]\n'
    two = build_particles(scene_from_toml(text + extra))
    assert two.counts() == one.counts()
    check_particles(scene_from_toml(text + extra), two)


def test_closed_box_has_a_lid():
    scene = scene_from_toml(MINIMAL.replace('faces = ["-x", "+x", "-y"]\n', ""))
    assert scene.walls[0].faces == ("-x", "+x", "-y", "+y")
    parts = build_particles(scene)
    assert parts.counts()["boundary"] == 16 * 16 - 10 * 10
    check_particles(scene, parts)


def test_a_box_the_spacing_does_not_divide_has_its_far_walls_snapped_to_the_lattice():
    # Inner box 1.05 wide at dx = 0.1: 10 inner sites, the +x and +y layers continue the
    # lattice from x = 1.0 (not from 1.05), so the walls meet without a gap or a hole.
    text = MINIMAL.replace('upper = [1.0, 1.0]\nfaces = ["-x", "+x", "-y"]\n',
                           "upper = [1.05, 1.05]\n")
    scene = scene_from_toml(text)
    parts = build_particles(scene)
    wall = parts.position[parts.kind == KIND_BOUNDARY]
    assert len(wall) == 16 * 16 - 10 * 10
    np.testing.assert_allclose(np.unique(np.round(wall[wall[:, 0] > 1.0, 0], 9)),
                               [1.05, 1.15, 1.25])
    np.testing.assert_allclose(wall.max(axis=0), [1.25, 1.25])
    check_particles(scene, parts)


def test_a_3d_block_fills_its_lattice_with_every_kind_counted():
    text = """
dimension = 3
spacing = 0.1
end_time = 1.0
output_interval = 0.1
[fluid]
c_s = 10.0
[domain]
lower = [0.0, 0.0, 0.0]
upper = [1.0, 1.0, 1.0]
[[block]]
lower = [0.2, 0.3, 0.4]
upper = [0.5, 0.7, 0.6]
"""
    parts = build_particles(scene_from_toml(text))
    assert parts.counts() == {"fluid": 3 * 4 * 2, "boundary": 0, "tracer": 0}
    np.testing.assert_allclose(parts.position[0], [0.25, 0.35, 0.45])
    np.testing.assert_allclose(parts.position[-1], [0.45, 0.65, 0.55])
    assert np.all(parts.velocity == 0)
