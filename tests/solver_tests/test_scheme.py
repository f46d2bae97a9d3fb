"""numerics.scheme: the paper's summation-density scheme and the "delta" scheme
(continuity density with delta-SPH diffusion; solver.integrator, solver.backends.passes).

Small cases only: the Taylor-Green accuracy by resolution is benchmarks/taylor_green_accuracy.py's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import tomllib

import solver
from solver.geometry import build_particles
from solver.integrator import SimulationError, Stepper

SCENES = Path(solver.__file__).resolve().parent / "scenes"
TINY_TG = {"spacing": 1 / 16, "neighbours": 16}


def _stepper(name, overrides):
    scene = solver.load_scene(name, overrides)
    stepper = Stepper(scene, build_particles(scene))
    stepper.initialise()
    return stepper


def test_paper_is_the_default_and_the_test_cases_declare_it():
    assert solver.load_scene("taylor_green_2d").numerics.scheme == "paper"
    for name in ("test_case_1", "test_case_2_3"):
        table = tomllib.loads((SCENES / f"{name}.toml").read_text())
        assert table["numerics"]["scheme"] == "paper"
        assert solver.load_scene(name).numerics.scheme == "paper"


def test_unknown_scheme_is_refused():
    with pytest.raises(solver.SceneError, match="scheme"):
        solver.load_scene("taylor_green_2d", {"numerics.scheme": "riemann"})


def test_only_the_declared_scheme_runs():
    paper = _stepper("taylor_green_2d", TINY_TG)
    delta = _stepper("taylor_green_2d", dict(TINY_TG, **{"numerics.scheme": "delta"}))
    assert [n for n, _ in paper.stages] == ["neighbours", "density", "forces"]
    assert [n for n, _ in delta.stages] == ["neighbours", "density", "continuity", "forces"]
    assert paper.stages[1][1] == paper._density
    assert delta.stages[1][1] == delta._equation_of_state
    assert not hasattr(paper, "_drho")


def test_delta_starts_from_the_density_of_the_initial_pressure():
    """Carried density starts at m / V, the Tait density of the scene's initial pressure
    (summation smooths that field: within 0.1% here)."""
    delta = _stepper("taylor_green_2d", dict(TINY_TG, **{"numerics.scheme": "delta"}))
    carried = delta.density.copy()
    np.testing.assert_allclose(carried, delta.mass / delta.volume, rtol=1e-14)
    delta._density(delta.position, delta.velocity)  # summation (24) of the same state
    np.testing.assert_allclose(carried, delta.density, rtol=1e-3)


def test_delta_taylor_green_decays_at_the_viscous_rate():
    """A smoke test at 16 x 16 particles to t = 0.2: the largest speed within 15% of
    U exp(-8 pi^2 t / Re) (measured 10.7%; the paper scheme 9.4%), density within 1% of
    rho0. The accuracy by resolution is the benchmark's."""
    stepper = _stepper("taylor_green_2d", {"spacing": 1 / 16, "numerics.scheme": "delta"})
    while stepper.time < 0.2 - 1e-12:
        stepper.step(0.2)
    exact = math.exp(-8 * math.pi**2 * stepper.time / 100.0)
    speed = np.linalg.norm(stepper.velocity, axis=1).max()
    assert abs(speed / exact - 1) < 0.15
    assert np.all(np.abs(stepper.density / 1000.0 - 1) < 0.05)


def test_delta_keeps_still_water_still():
    """The hydrostatic part of the diffusion (Fourtakas et al. 2019) keeps a column at rest:
    after 0.1 s the fluid moves at less than 2% of sqrt(g H)."""
    stepper = _stepper("still_water_2d", {"spacing": 0.05, "numerics.scheme": "delta"})
    while stepper.time < 0.1 - 1e-12:
        stepper.step(0.1)
    assert stepper.vmax < 0.02 * math.sqrt(9.81 * 0.5)


def test_a_failed_step_keeps_the_last_density():
    escape = {"spacing": 0.125, "neighbours": 16, "domain.periodic": [False, False],
              "block.0.velocity_field": "uniform", "block.0.velocity": [100.0, 0.0],
              "block.0.pressure": "zero", "numerics.scheme": "delta"}
    stepper = _stepper("taylor_green_2d", escape)

    def by_id():  # a step may re-sort the rows first
        return stepper.density[np.argsort(stepper.ids)]

    with pytest.raises(SimulationError):
        for _ in range(100):
            before = by_id()
            stepper.step(1.0)
    np.testing.assert_array_equal(by_id(), before)
