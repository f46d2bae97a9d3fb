"""solver.core.layout: one frame of a history in either on-disk layout, read from hand-made
netCDF files (compact: time(obs), walls in frame 0 only; legacy: time(obs, trajectory))."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest

from solver.core import layout, schema

NAN = np.nan
KIND = np.array([0, 0, 1], dtype=np.int8)  # two fluid particles, one wall
X = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.3], [0.7, 0.8, 0.3]])  # frame by particle
DENSITY = np.array([[1000.0, 1001.0, 1002.0], [1003.0, NAN, 1004.0], [1005.0, NAN, 1006.0]])


def _variables(nc, time_dims):
    nc.createDimension("obs", None)
    nc.createDimension("trajectory", 3)
    nc.createVariable("kind", "i1", ("trajectory",))[:] = KIND
    nc.createVariable("time", "f8", time_dims)  # no _FillValue, as the writer's
    for name in ("x", "y", "vx", "vy", "density", "pressure"):
        nc.createVariable(name, "f8", ("obs", "trajectory"), fill_value=NAN)


def _compact(path, frames=3, timed=2, energy=False):
    """Frames of which the first ``timed`` have their time (the last one: fields only)."""
    with netCDF4.Dataset(path, "w") as nc:
        _variables(nc, ("obs",))
        nc.setncattr("static_kinds", np.array(schema.STATIC_KINDS, dtype=np.int32))
        if energy:
            for name in schema.ENERGY_VARIABLES:
                nc.createVariable(name, "f8", ("obs",), fill_value=NAN)
        for k in range(frames):
            x = X[k].copy()
            if k:
                x[2] = NAN  # the wall: frame 0 only
            nc["x"][k, :] = x
            nc["y"][k, :] = x + 1.0
            nc["vx"][k, :] = np.where(np.isnan(x), NAN, k)
            nc["vy"][k, :] = np.where(np.isnan(x), NAN, -k)
            nc["density"][k, :] = DENSITY[k]
            nc["pressure"][k, :] = DENSITY[k] - 1000.0
            if energy and k < 2:
                nc["kinetic_energy"][k] = 0.5 * k
            if k < timed:
                nc["time"][k] = 0.1 * k


def test_a_compact_history_reads_with_its_walls_filled_in(tmp_path):
    path = tmp_path / "compact.nc"
    _compact(path)
    with netCDF4.Dataset(path) as nc:
        assert not layout.is_legacy(nc)
        assert layout.static_kinds(nc) == (schema.KIND_BOUNDARY,)
        np.testing.assert_array_equal(layout.static_mask(nc), [False, False, True])
        assert nc.dimensions["obs"].size == 3
        times = layout.frame_times(nc)
        assert times.dtype == np.float64
        np.testing.assert_array_equal(times[:2], [0.0, 0.1])
        assert times[2] == layout.UNWRITTEN  # never written: the netCDF default fill
        assert layout.complete_frames(nc) == 2
        frame = layout.read_frame(nc, 1, 2)
        assert frame.time == 0.1
        np.testing.assert_array_equal(frame.exists, [True, False, True])
        # The wall's position and velocity come from frame 0; the others from frame 1.
        np.testing.assert_array_equal(frame.position, [[0.4, 1.4], [0.5, 1.5], [0.3, 1.3]])
        np.testing.assert_array_equal(frame.velocity, [[1, -1], [1, -1], [0, 0]])
        np.testing.assert_array_equal(frame.density, DENSITY[1])
        np.testing.assert_array_equal(frame.pressure, DENSITY[1] - 1000.0)
        assert frame.energy is None and not layout.has_energy(nc)
        first = layout.read_frame(nc, 0, 2)
        np.testing.assert_array_equal(first.position[:, 0], X[0])


def test_the_energy_budget_is_read_with_nan_where_not_recorded(tmp_path):
    path = tmp_path / "energy.nc"
    _compact(path, energy=True)
    with netCDF4.Dataset(path) as nc:
        assert layout.has_energy(nc)
        budget = layout.read_energy(nc, 1)
        assert list(budget) == list(schema.ENERGY_VARIABLES)
        assert budget["kinetic_energy"] == 0.5
        assert np.isnan(budget["potential_energy"])
        energy = layout.read_frame(nc, 1, 2).energy
        assert list(energy) == list(budget) and energy["kinetic_energy"] == 0.5
        assert np.isnan(energy["dissipated_energy"])


def test_every_frame_complete_and_none(tmp_path):
    _compact(tmp_path / "all.nc", timed=3)
    _compact(tmp_path / "none.nc", timed=0)
    with netCDF4.Dataset(tmp_path / "all.nc") as nc:
        assert layout.complete_frames(nc) == 3
    with netCDF4.Dataset(tmp_path / "none.nc") as nc:
        assert layout.complete_frames(nc) == 0


def _legacy(path):
    """time(obs, trajectory): NaN where a particle does not exist; every value in every frame;
    frame 2 never reached (its time row NaN)."""
    time = np.array([[0.0, 0.0, 0.0], [NAN, 0.1, 0.1], [NAN, NAN, NAN]])
    with netCDF4.Dataset(path, "w") as nc:
        _variables(nc, ("obs", "trajectory"))
        nc["time"][:, :] = time
        for k in range(3):
            alive = np.isfinite(time[k])
            for name, value in (("x", X[k]), ("y", X[k] + 1.0), ("vx", k), ("vy", -k),
                                ("density", 1000.0 + k), ("pressure", float(k))):
                nc[name][k, :] = np.where(alive, value, NAN)


def test_a_legacy_history_reads_as_the_same_arrays(tmp_path):
    path = tmp_path / "legacy.nc"
    _legacy(path)
    with netCDF4.Dataset(path) as nc:
        assert layout.is_legacy(nc) and layout.static_kinds(nc) == ()
        assert not layout.static_mask(nc).any()
        times = layout.frame_times(nc)
        # Frame 1's first particle does not exist: its time comes from the others.
        np.testing.assert_array_equal(times[:2], [0.0, 0.1])
        assert np.isnan(times[2])
        assert layout.complete_frames(nc) == 2
        frame = layout.read_frame(nc, 1, 2)
        assert frame.time == 0.1
        np.testing.assert_array_equal(frame.exists, [False, True, True])
        np.testing.assert_array_equal(frame.position[1:], [[0.5, 1.5], [0.3, 1.3]])
        assert np.isnan(frame.position[0]).all() and np.isnan(frame.density[0])
        np.testing.assert_array_equal(frame.density[1:], [1001.0, 1001.0])


@pytest.mark.parametrize("dimension", [2, 3])
def test_read_frame_takes_the_components_of_the_dimension(tmp_path, dimension):
    path = tmp_path / "d.nc"
    _compact(path, timed=3)
    with netCDF4.Dataset(path, "a") as nc:
        for name in ("z", "vz"):
            nc.createVariable(name, "f8", ("obs", "trajectory"), fill_value=NAN)
            nc[name][:, :] = 7.0
    with netCDF4.Dataset(path) as nc:
        frame = layout.read_frame(nc, 0, dimension)
    assert frame.position.shape == (3, dimension) and frame.velocity.shape == (3, dimension)
    if dimension == 3:
        np.testing.assert_array_equal(frame.position[:, 2], 7.0)
