"""flowstruct.io.classes_file: the classes file of ``flowstruct analyse``, written frame by
frame, in the history's codec (data_schema.md, "Classes and PDF files"), read back with
netCDF4 and xarray."""

import netCDF4
import numpy as np
import pytest
import xarray as xr

from flowstruct.io.classes_file import PARTICLES_TEXT, ClassesFile, listed_particles
from solver.core.history import CHUNK_FRAMES, CHUNK_PARTICLES, COMPLEVEL

IDS = np.array([3, 5, 8])
#: as flowstruct.eulerian.classify gives them: flag_values of the variable's own type.
FLAGS = {"flag_values": np.arange(-1, 5, dtype=np.int8), "flag_meanings": "a b c d e f"}


def _write(path, frames=2):
    with ClassesFile(path, IDS, ("P", "Q", "Delta"), np.float32, {"source": "test"}) as out:
        out.create("P", {"long_name": "first invariant"})
        out.create("Q", {"long_name": "second invariant"})
        out.create("Delta", {"long_name": "discriminant", "valid_range": (-1.0, 1.0)})
        out.create("flow_class", FLAGS, dtype=np.int8)
        for k in range(frames):
            out.append(0.5 * k, {"P": np.zeros(3), "Q": np.array([0.1, -0.2, np.nan]) + k,
                                 "Delta": np.full(3, 1e-3), "flow_class": [k, -1, 4]})
        assert out.frames == frames
    return path


def test_only_the_fluid_is_listed():
    np.testing.assert_array_equal(listed_particles([0, 1, 0, 2, 0]), [0, 2, 4])
    assert listed_particles([1, 2]).size == 0


def test_frames_read_back_with_their_times_ids_and_types(tmp_path):
    with xr.open_dataset(_write(tmp_path / "c.nc"), decode_times=False) as ds:
        assert dict(ds.sizes) == {"time": 2, "particle": 3}
        np.testing.assert_array_equal(ds["particle"].values, IDS)
        np.testing.assert_array_equal(ds["time"].values, [0.0, 0.5])
        assert ds["time"].attrs["units"] == "s"
        assert ds["particle"].attrs["cf_role"] == "trajectory_id"
        assert ds.attrs["particles"] == PARTICLES_TEXT and ds.attrs["source"] == "test"
        assert ds["Q"].dtype == np.float32 and ds["flow_class"].dtype == np.int8
        np.testing.assert_allclose(ds["Q"].values[1], [1.1, 0.8, np.nan], rtol=1e-7)
        np.testing.assert_array_equal(ds["flow_class"].values, [[0, -1, 4], [1, -1, 4]])
        assert ds["Q"].attrs["long_name"] == "second invariant"


def test_every_variable_is_compressed_chunked_and_checksummed(tmp_path):
    with netCDF4.Dataset(_write(tmp_path / "c.nc")) as nc:
        assert nc.dimensions["time"].isunlimited()
        for name in ("P", "Q", "Delta", "flow_class"):
            var = nc[name]
            filters = var.filters()
            assert filters["zlib"] and filters["complevel"] == COMPLEVEL
            assert filters["shuffle"] and filters["fletcher32"]
            assert var.chunking() == [CHUNK_FRAMES, min(CHUNK_PARTICLES, IDS.size)]
        # NaN is the invariants' fill; the flags keep the variable's own type.
        assert np.isnan(nc["Q"]._FillValue)
        assert nc["flow_class"].flag_values.dtype == np.int8
        np.testing.assert_array_equal(nc["flow_class"].flag_values, FLAGS["flag_values"])
        np.testing.assert_array_equal(nc["Delta"].valid_range, [-1.0, 1.0])  # a tuple: an array


def test_a_file_with_no_listed_particle_is_still_written(tmp_path):
    with ClassesFile(tmp_path / "e.nc", [], ("P",), np.float32, {}) as out:
        out.create("P", {})
        out.append(0.0, {"P": np.zeros(0)})
    with netCDF4.Dataset(tmp_path / "e.nc") as nc:
        assert nc["P"].shape == (1, 0) and nc["time"][:].tolist() == [0.0]


def test_close_is_idempotent_and_the_context_closes(tmp_path):
    out = ClassesFile(tmp_path / "c.nc", IDS, ("P",), np.float64, {})
    out.close()
    out.close()
    with pytest.raises(RuntimeError):
        out.append(0.0, {})
