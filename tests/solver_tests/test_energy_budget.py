"""The fluid's energy budget in the history (data_schema.md, *Energy budget*).

Measured on main (float64, 2 cores), the numbers behind each tolerance:

- Taylor-Green (nx = 16, t = 0.3): the kinetic energy over its first frame's is
  0.85333 / 0.72645 / 0.61762 at t = 0.1 / 0.2 / 0.3 against exp(-16 pi^2 nu t) =
  0.85393 / 0.72919 / 0.62274: 0.07%, 0.38%, 0.82% low. Tolerance 2%.
- Still water (spacing 0.05, t = 0.3): |dissipated| at most 0.82 J/m, 6.7e-4 of the potential
  energy (1219.6 J/m, from the tank floor); the potential energy moves by at most 1.13 J/m
  (9.2e-4); the kinetic energy stays below 0.0132 J/m (1.1e-5). Tolerances 2e-3, 2e-3, 1e-4.
- Dam break (spacing 0.1, t = 0.3): the potential energy falls 19513 -> 14555 J/m, the
  kinetic rises 0 -> 4404 J/m, the dissipated energy grows at every frame (0.83 J/m the
  smallest step, 571 J/m at t = 0.3). Tolerance: no frame gains more than 1e-3 of the
  initial potential energy.
"""

import math

import netCDF4
import numpy as np
import pytest

import solver
from flowstruct import open_history
from solver import run_energy
from solver.core import schema

NU = 0.01  # taylor_green_2d's viscosity [m2 s-1]


def run(tmp_path, name, **overrides):
    scene = solver.load_scene(name, **overrides)
    out = tmp_path / f"{name}.nc"
    solver.run(scene, out, progress=False)
    return open_history(out)


def total(ds):
    return ds.kinetic_energy + ds.potential_energy + ds.compressional_energy


def test_taylor_green_decay(tmp_path):
    ds = run(tmp_path, "taylor_green_2d", spacing=1 / 16, end_time=0.3, output_interval=0.1)
    t = ds.time.values
    kinetic = ds.kinetic_energy.values
    assert t.size == 4
    assert ds.kinetic_energy.attrs["units"] == "J m-1"  # 2D: per metre of depth
    assert "per metre of depth" in ds.kinetic_energy.attrs["long_name"]
    np.testing.assert_allclose(kinetic / kinetic[0], np.exp(-16 * math.pi**2 * NU * t),
                               rtol=0.02)
    # 1/2 rho U^2 / 2 over the unit box, up to the lattice's sum
    assert kinetic[0] == pytest.approx(250.0, rel=0.02)
    np.testing.assert_array_equal(ds.potential_energy, 0.0)
    dissipated = ds.dissipated_energy.values
    assert dissipated[0] == 0.0
    assert np.all(np.diff(dissipated) > 0)
    np.testing.assert_allclose(dissipated, total(ds)[0] - total(ds), rtol=1e-12, atol=1e-9)


def test_still_water_conserves(tmp_path):
    ds = run(tmp_path, "still_water_2d", spacing=0.05, end_time=0.3)
    potential = ds.potential_energy.values
    scale = potential[0]
    assert scale > 0  # the origin is the tank floor (gravity along -y)
    assert np.max(np.abs(potential - scale)) < 2e-3 * scale
    assert np.max(np.abs(ds.dissipated_energy.values)) < 2e-3 * scale
    assert np.max(ds.kinetic_energy.values) < 1e-4 * scale
    assert np.all(ds.compressional_energy.values >= 0)


def test_dam_break_converts_and_dissipates(tmp_path):
    ds = run(tmp_path, "dam_break_2d", spacing=0.1, end_time=0.3)
    potential, kinetic = ds.potential_energy.values, ds.kinetic_energy.values
    assert potential[-1] < 0.8 * potential[0]
    assert kinetic[0] == 0.0 and kinetic[-1] > 0.15 * potential[0]
    assert np.all(np.diff(potential) < 0)
    dissipated = ds.dissipated_energy.values
    assert np.all(np.diff(dissipated) > -1e-3 * potential[0])  # E(t) non-increasing
    assert dissipated[-1] > 0


def test_resume_continues_the_budget(tmp_path, monkeypatch):
    """A resumed run's dissipated energy counts from the file's first frame, as the run
    in one go; a history written without the budget gets it for its earlier frames."""
    full = run(tmp_path, "dam_break_2d", spacing=0.1, end_time=0.3)
    out = tmp_path / "resumed.nc"
    solver.run(solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.06), out,
               progress=False)
    solver.run(solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.3), out,
               progress=False, resume=True)
    resumed = open_history(out)
    scale = 1e-6 * full.potential_energy.values[0]
    for name in schema.ENERGY_VARIABLES:
        np.testing.assert_allclose(resumed[name], full[name], atol=scale, err_msg=name)

    old = tmp_path / "old.nc"
    with monkeypatch.context() as patch:  # as a solver without the budget wrote it
        patch.setattr(run_energy.EnergyBudget, "of", classmethod(lambda cls, scene, stepper: None))
        solver.run(solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.06), old,
                   progress=False)
    with netCDF4.Dataset(old) as nc:
        assert "kinetic_energy" not in nc.variables
    solver.run(solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.3), old,
               progress=False, resume=True)
    backfilled = open_history(old)
    for name in schema.ENERGY_VARIABLES:
        np.testing.assert_allclose(backfilled[name], full[name], atol=scale, err_msg=name)


def test_legacy_history_still_opens():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "data" / "legacy_dam_break_2d.nc"
    ds = open_history(path)
    assert ds.sizes["time"] > 0
    assert not set(schema.ENERGY_VARIABLES) & set(ds.variables)


def test_specific_internal_energy():
    """e(rho) of the Tait fluid: de/drho = p / rho^2, e(rho0) = 0, clamped below p = 0."""
    budget = run_energy.EnergyBudget(1000.0, 1000.0 * 20.0**2 / 7.0, 7.0, 50.0, False, None, 2)
    rho = np.linspace(900.0, 1100.0, 2001)
    e = budget.specific_internal_energy(rho)
    p = budget.b * ((rho / 1000.0) ** 7 - 1.0) + 50.0
    assert budget.specific_internal_energy(1000.0) == 0.0
    slope = np.gradient(e, rho)[1:-1]  # central differences: second order inside
    np.testing.assert_allclose(slope, (p / rho**2)[1:-1], rtol=1e-5, atol=1e-8)
    clamped = run_energy.EnergyBudget(1000.0, budget.b, 7.0, 0.0, True, None, 2)
    np.testing.assert_array_equal(clamped.specific_internal_energy(rho[rho <= 1000.0]), 0.0)
    one = run_energy.EnergyBudget(1000.0, 1e5, 1.0, 0.0, False, None, 2)  # gamma = 1: log
    assert one.specific_internal_energy(1100.0) == pytest.approx(
        1e5 / 1000.0 * (math.log(1.1) + 1000.0 / 1100.0 - 1.0))
