"""``numerics.gravity_ramp_time``: gravity switched on smoothly from water at rest
(docs/method.md §1, "Starting still water")."""

import math

import numpy as np
import pytest

import solver
from flowstruct import open_history
from solver.geometry import build_particles
from solver.integrator import Stepper
from solver.scene import SceneError

RAMPED = {"spacing": 0.05, "end_time": 0.3, "output_interval": 0.05,
          "numerics.gravity_ramp_time": 0.2, "block.0.pressure": "zero"}


def test_a_hydrostatic_block_under_a_ramp_is_refused():
    with pytest.raises(SceneError, match=r"block.0.pressure.*gravity_ramp_time = 0.2"):
        solver.load_scene("still_water_2d", {**RAMPED, "block.0.pressure": "hydrostatic"})


def test_a_ramp_without_gravity_is_refused():
    with pytest.raises(SceneError, match="numerics.gravity_ramp_time.*has none"):
        solver.load_scene("taylor_green_2d", {"numerics.gravity_ramp_time": 1.0})


def test_gravity_follows_the_ramp_then_stays_full():
    scene = solver.load_scene("still_water_2d", RAMPED)
    stepper = Stepper(scene, build_particles(scene))
    stepper.initialise()
    assert np.all(stepper.gravity == 0.0)  # t = 0: no weight yet
    g = np.array([0.0, -9.81, 0.0])
    for t in (0.05, 0.1, 0.15, 0.2, 0.25):
        stepper.time = t
        stepper._ramp_gravity()
        expected = 0.5 * (1.0 - math.cos(math.pi * t / 0.2)) if t < 0.2 else 1.0
        np.testing.assert_allclose(stepper.gravity, expected * g, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(stepper.full_gravity, g)  # never changed


def test_a_ramped_run_ends_hydrostatic(tmp_path):
    # Coarse 2D tank, gravity ramped over 0.2 s, then 0.1 s under full gravity: the bottom
    # row carries the water's weight, rho0 g (H - z), to within 5% of rho0 g H (measured
    # 1.5%, the coarse lattice's kernel truncation), and the history records the ramp.
    scene = solver.load_scene("still_water_2d", RAMPED)
    out = tmp_path / "ramped.nc"
    assert solver.run(scene, out, progress=False).status == "completed"
    with open_history(out) as ds:
        assert ds.attrs["gravity_ramp_time"] == 0.2
        fluid = ds.kind.values == 0
        y = ds.position.values[-1, fluid, 1]
        p = ds.pressure.values[-1, fluid]
    depth, rho0 = 0.5, scene.fluid.rho0
    bottom = y < y.min() + 0.5 * scene.spacing
    error = (p[bottom] - rho0 * 9.81 * (depth - y[bottom])) / (rho0 * 9.81 * depth)
    assert np.abs(error).max() < 0.05
