"""Shared by the scene and geometry tests: a minimal scene file, an edit of it, and the
checks every set of initial particles must pass."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from solver.core.kernels import lattice_volume
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID

#: Scenes bundled when these tests were written (others may be added: each file in
#: solver/scenes/ is listed, tests/solver_tests/test_scene_toml_io.py).
BUNDLED = ["dam_break_2d", "dam_break_3d", "still_water_2d", "still_water_3d", "taylor_green_2d",
           "test_case_1", "test_case_2_3"]

# Coarse spacings keep the 3D scenes fast; every one of them must accept a spacing override.
COARSE = {
    "dam_break_2d": 0.05,
    "dam_break_3d": 0.1,
    "still_water_2d": 0.05,
    "still_water_3d": 0.05,
    "taylor_green_2d": 0.05,
    "taylor_green_3d": 0.7853981633974483,  # 2 pi / 8: must divide the periodic box
    "test_case_1": 0.1,
    "test_case_2_3": 0.1,
}

MINIMAL = """\
description = "a minimal test scene"
dimension = 2
spacing = 0.1
end_time = 1.0
output_interval = 0.1

[fluid]
c_s = 10.0

[gravity]
g = [0.0, -9.81]

[domain]
lower = [-1.0, -1.0]
upper = [2.0, 2.0]

[[block]]
lower = [0.0, 0.0]
upper = [1.0, 0.5]
pressure = "hydrostatic"

[[wall]]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
faces = ["-x", "+x", "-y"]
"""


def without(text: str, line: str) -> str:
    """``text`` without the line ``line`` (which must be there)."""
    assert line in text
    return text.replace(line + "\n", "")


def check_particles(scene, parts) -> None:
    """What every ParticleSet of a validated scene satisfies (solver.geometry)."""
    dim, dx = scene.dimension, scene.spacing
    n = len(parts)
    assert parts.position.shape == (n, dim) and parts.velocity.shape == (n, dim)
    assert parts.position.dtype == np.float64 and parts.mass.dtype == np.float64
    assert parts.kind.dtype == np.int8 and parts.id.dtype == np.int64
    np.testing.assert_array_equal(parts.id, np.arange(n))
    counts = parts.counts()
    n_fluid = counts["fluid"]
    assert counts["fluid"] + counts["boundary"] == n and counts["tracer"] == 0
    assert np.all(parts.kind[:n_fluid] == KIND_FLUID)
    assert np.all(parts.kind[n_fluid:] == KIND_BOUNDARY)
    assert np.all(parts.mass > 0)
    lower, upper = np.array(scene.domain.lower), np.array(scene.domain.upper)
    assert np.all(parts.position >= lower) and np.all(parts.position <= upper)
    # No two particles closer than a lattice spacing: no fluid inside a wall, no duplicates.
    dist, _ = cKDTree(parts.position).query(parts.position, k=2)
    assert dist[:, 1].min() >= dx * (1 - 1e-9)
    fluid, wall = parts.position[:n_fluid], parts.position[n_fluid:]
    if len(wall):
        dist, _ = cKDTree(wall).query(fluid)
        assert dist.min() >= dx * (1 - 1e-9)
        if not any(getattr(w, "moving", None) for w in scene.walls):  # fixed walls
            assert np.all(parts.velocity[n_fluid:] == 0)
        # Wall mass is rho0 V, V the lattice volume (dx^dim / the lattice kernel sum).
        volume = lattice_volume(scene.kernel, scene.smoothing_length, dx, dim)
        np.testing.assert_allclose(parts.mass[n_fluid:], scene.fluid.rho0 * volume)
        assert volume == pytest.approx(dx**dim, rel=0.03)
