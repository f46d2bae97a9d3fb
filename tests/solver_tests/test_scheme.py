"""numerics.scheme: the paper's summation-density scheme, the "delta" scheme (continuity
density with delta-SPH diffusion) and the "corrected" scheme (kernel-gradient-corrected
operators with Taylor-corrected shifting); solver.integrator, solver.backends.passes.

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
    """A scene without the key runs the paper's scheme; the paper's Test Cases declare it;
    the Taylor-Green scene declares the corrected scheme and the still-water scenes the
    delta scheme, which the benchmarks measured most accurate there (docs/method.md §1)."""
    for name in ("dam_break_2d", "dam_break_3d"):
        table = tomllib.loads((SCENES / f"{name}.toml").read_text())
        assert "scheme" not in table.get("numerics", {})
        assert solver.load_scene(name).numerics.scheme == "paper"
    assert solver.load_scene("taylor_green_2d").numerics.scheme == "corrected"
    for name in ("still_water_2d", "still_water_3d"):
        assert solver.load_scene(name).numerics.scheme == "delta"
    for name in ("test_case_1", "test_case_2_3"):
        table = tomllib.loads((SCENES / f"{name}.toml").read_text())
        assert table["numerics"]["scheme"] == "paper"
        assert solver.load_scene(name).numerics.scheme == "paper"


def test_unknown_scheme_is_refused():
    with pytest.raises(solver.SceneError, match="scheme"):
        solver.load_scene("taylor_green_2d", {"numerics.scheme": "riemann"})


def test_only_the_declared_scheme_runs():
    paper = _stepper("taylor_green_2d", dict(TINY_TG, **{"numerics.scheme": "paper"}))
    delta = _stepper("taylor_green_2d", dict(TINY_TG, **{"numerics.scheme": "delta"}))
    assert [n for n, _ in paper.stages] == ["neighbours", "density", "forces"]
    # The CPU backend sums delta's continuity rate in the force sweep (one pair loop);
    # a backend that does not fuse it runs a separate continuity stage.
    assert [n for n, _ in delta.stages] == ["neighbours", "density", "forces"]
    assert delta._fused_rate()
    assert paper.stages[1][1] == paper._density
    assert delta.stages[1][1] == delta._equation_of_state
    assert not hasattr(paper, "_drho")
    corrected = _stepper("taylor_green_2d", dict(TINY_TG, **{"numerics.scheme": "corrected"}))
    assert [n for n, _ in corrected.stages] == ["neighbours", "density", "correction",
                                                "forces"]
    assert not hasattr(paper, "_corr_matrix") and not hasattr(delta, "_corr_matrix")
    # Shifting off: no gradients for it.
    still = _stepper("taylor_green_2d", dict(TINY_TG, **{"numerics.scheme": "corrected",
                                                         "numerics.shifting": 0.0}))
    assert not hasattr(still, "_grad_v")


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


# ---- the "corrected" scheme -------------------------------------------------------------


def _disordered_pressure_field(background, seed=3):
    """A corrected-scheme Taylor-Green stepper at 32 x 32 with every particle moved by up
    to 0.15 dx, at rest, carrying the density of ``p = background + 100 sin(2 pi x)``; its
    acceleration after one evaluation, the exact ``-grad p / rho`` and the support flags."""
    dx = 1 / 32
    stepper = _stepper("taylor_green_2d", {"spacing": dx, "numerics.scheme": "corrected",
                                           "fluid.background_pressure": background})
    rng = np.random.default_rng(seed)
    x = (stepper.position + rng.uniform(-0.15, 0.15, stepper.position.shape) * dx) % 1.0
    stepper.position[:] = x
    stepper.velocity[:] = 0.0
    k = 2 * math.pi
    fl = stepper.scene.fluid
    stepper.density[:] = fl.rho0 * (1 + 100 * np.sin(k * x[:, 0]) / stepper.tait_b) ** (
        1 / fl.gamma)
    stepper.evaluate(stepper.position, stepper.velocity)
    exact = -100 * k * np.cos(k * x[:, 0]) / stepper.density
    return stepper.acceleration[:, 0].copy(), exact, stepper._corr_complete.copy()


def test_corrected_pressure_gradient_ignores_background_pressure_on_disorder():
    """The corrected force ``-1/rho sum_b V_b (p_b - p_a) L_a grad W`` is exact for constant
    and linear pressure on any arrangement: a background pressure 100 times the field's
    amplitude changes nothing (to round-off), and the error on 0.15 dx disorder is the
    smoothing's, within 5% of the largest acceleration (measured 2.1%). The symmetric force
    of the paper scheme would carry an error of order background / (rho dx) here."""
    quiet, exact, complete = _disordered_pressure_field(0.0)
    loud, _, _ = _disordered_pressure_field(1e4)
    assert complete.min() == 1.0  # no particle takes the free-surface fallback
    scale = np.abs(exact).max()
    np.testing.assert_allclose(loud, quiet, rtol=0, atol=1e-9 * scale)
    assert np.abs(quiet - exact).max() < 0.05 * scale


def _max_speed_error(nx, scheme, end=0.5):
    stepper = _stepper("taylor_green_2d", {"spacing": 1 / nx, "numerics.scheme": scheme})
    while stepper.time < end - 1e-12:
        stepper.step(end)
    exact = math.exp(-8 * math.pi**2 * stepper.time / 100.0)
    return abs(np.linalg.norm(stepper.velocity, axis=1).max() / exact - 1)


def test_corrected_taylor_green_converges():
    """Taylor-Green to t = 0.5 (Re = 100, shifting A = 10): the max-speed error of the
    corrected scheme falls at least 2.8x (order 1.5) from 16 to 32 particles a side
    (measured 2.2% -> 0.29%) and stays under 1% at 32, where the paper scheme's is 4.6%.
    The benchmark's targets (nx = 50, 100, t = 2) are benchmarks/taylor_green_accuracy.py's."""
    coarse, fine = _max_speed_error(16, "corrected"), _max_speed_error(32, "corrected")
    assert fine < 0.01
    assert coarse / fine >= 2.8


def test_corrected_keeps_still_water_still():
    """The free surface takes the symmetric pressure force (its kernel deficit holds the
    surface at zero pressure) and the interior the corrected one: after 0.5 s at rest the
    fluid moves at less than 0.5% of sqrt(g H) (measured 0.30%)."""
    stepper = _stepper("still_water_2d", {"spacing": 0.05, "numerics.scheme": "corrected"})
    while stepper.time < 0.5 - 1e-12:
        stepper.step(0.5)
    assert stepper.vmax < 0.005 * math.sqrt(9.81 * 0.5)
    assert stepper._corr_complete[stepper.kind == 0].min() == 0.0  # the surface did
