"""solver.run_energy: the fluid's energy budget of a frame, against hand-computed values
(tests/solver_tests/test_energy_budget.py checks it over whole runs)."""

from types import SimpleNamespace

import numpy as np
import pytest

from solver.core.schema import ENERGY_VARIABLES
from solver.run_energy import EnergyBudget

B = 1000.0 * 20.0**2 / 7.0  # Tait B = rho0 c_s^2 / gamma


def _budget(**changes):
    values = dict(rho0=1000.0, tait_b=B, gamma=7.0, background=0.0, clamp=False,
                  gravity=(0.0, -9.81, 0.0), dimension=2)
    values.update(changes)
    return EnergyBudget(**values)


def test_kinetic_and_potential_energy_of_two_particles():
    mass = np.array([2.0, 2.0])
    position = np.array([[0.0, 1.0], [5.0, 1.0]])
    velocity = np.array([[3.0, 4.0], [0.0, 0.0]])
    kinetic, potential, compressional = _budget().parts(
        mass, position, velocity, np.full(2, 1000.0))
    assert kinetic == pytest.approx(0.5 * 2.0 * 25.0, rel=1e-15)
    assert potential == pytest.approx(2 * 2.0 * 9.81 * 1.0, rel=1e-15)
    assert compressional == 0.0  # at rho0, e(rho0) = 0


def test_the_first_frame_is_the_reference_of_the_dissipated_energy():
    budget, mass, x = _budget(gravity=None), np.array([1.0]), np.zeros((1, 2))
    first = budget.frame(mass, x, np.array([[2.0, 0.0]]), np.array([1000.0]))
    later = budget.frame(mass, x, np.array([[1.0, 0.0]]), np.array([1000.0]))
    assert list(first) == list(ENERGY_VARIABLES)
    assert first["dissipated_energy"] == 0.0
    assert later["dissipated_energy"] == pytest.approx(2.0 - 0.5, rel=1e-15)


def test_compression_stores_energy_to_second_order_and_the_clamp_floors_expansion():
    budget = _budget()
    delta = 1e-4
    # e = B/rho0 (gamma/2 - ... ) delta^2 to leading order: c_s^2 delta^2 / 2 per kg
    e = budget.specific_internal_energy(np.array([1000.0 * (1.0 + delta)]))[0]
    assert e == pytest.approx(0.5 * 20.0**2 * delta**2, rel=1e-3)
    clamped = _budget(clamp=True)
    assert clamped.rho_floor == 1000.0  # p = 0 at rho0 without background pressure
    assert clamped.specific_internal_energy(np.array([500.0]))[0] == 0.0


def test_of_reads_the_scene_and_the_stepper():
    scene = SimpleNamespace(dimension=2, fluid=SimpleNamespace(
        rho0=1000.0, gamma=7.0, background_pressure=50.0, clamp_negative_pressure=False))
    stepper = SimpleNamespace(tait_b=B, full_gravity=np.array([0.0, -9.81, 0.0]))
    budget = EnergyBudget.of(scene, stepper)
    assert (budget.b, budget.background) == (B, 50.0)
    assert budget.gravity.tolist() == [0.0, -9.81]
