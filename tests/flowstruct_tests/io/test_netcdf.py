"""flowstruct.io.netcdf: the solver's netCDF history read into the presented Dataset, eagerly
and lazily, with its schema checks (every problem listed in one error naming the file), a
last frame its writer did not finish left out with a warning, and a damaged chunk named by
variable and frame.

The histories are written by the solver's own HistoryWriter (2D, 5 fluid particles and 2
walls, 3 frames), in the default compact layout, zlib-compressed unless said.
"""

import netCDF4
import numpy as np
import pytest

from flowstruct import HistoryFormatError
from flowstruct.io.netcdf import _disk_chunks, open_netcdf_history
from solver.core import schema
from solver.core.history import HistoryWriter

KIND = np.array([0, 0, 0, 0, 0, 1, 1], dtype=np.int8)
N, TIMES = KIND.size, (0.0, 0.25, 0.5)
MARKER = 0.314159265358979  # frame 1's x of particle 2: found in the file's bytes


def _frame(k):
    x = np.stack([np.linspace(0.2, 0.8, N), np.full(N, 0.6)], -1)
    x[5:, 1] = 0.05
    x[:5] += 0.02 * k
    if k == 1:
        x[2, 0] = MARKER
    v = np.zeros((N, 2))
    v[:5] = (0.1 * k, -0.2)
    return x, v, np.full(N, 1000.0) + np.arange(N), 5.0 * np.arange(N) + k


def write(path, frames=3, energy=False, **kw):
    attrs = {
        "scene": "tiny", "kernel": "wendland_c2", "dimension": 2, "spacing": 0.1,
        "smoothing_length": 0.13, "neighbours": 20.0, "rho0": 1000.0, "c_s": 10.0,
        "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.0, "viscosity": 0.0,
        "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False), "domain_lower": (0.0, 0.0), "domain_upper": (1.0, 1.0),
        "precision": "float64", "code_version": "test", "scene_toml": "",
    }
    with HistoryWriter(path, particle_id=np.arange(N) + 100, mass=np.full(N, 10.0), kind=KIND,
                       dimension=2, attrs=attrs, static_kinds=schema.STATIC_KINDS,
                       energy=energy, **kw) as writer:
        for k in range(frames):
            writer.write_frame(TIMES[k], *_frame(k),
                               energy={"kinetic_energy": 1.5 * k} if energy else None)
    return path


@pytest.mark.parametrize("chunks", [None, {"time": 1}])
def test_values_units_and_source_read_back(tmp_path, chunks):
    path = write(tmp_path / "h.nc")
    ds = open_netcdf_history(path, chunks)
    with ds:
        assert dict(ds.sizes) == {"time": 3, "particle": N, "space": 2}
        assert (ds["position"].chunks is None) == (chunks is None)
        if chunks:
            assert ds["position"].chunks[0] == (1, 1, 1)
        np.testing.assert_array_equal(ds["time"].values, TIMES)
        np.testing.assert_array_equal(ds["particle"].values, np.arange(N) + 100)
        np.testing.assert_array_equal(ds["kind"].values, KIND)
        np.testing.assert_array_equal(ds["mass"].values, 10.0)
        for k in range(3):
            x, v, rho, p = _frame(k)
            np.testing.assert_array_equal(ds["position"].values[k], x)
            np.testing.assert_array_equal(ds["velocity"].values[k], v)
            np.testing.assert_array_equal(ds["density"].values[k], rho)
            np.testing.assert_array_equal(ds["pressure"].values[k], p)
        assert ds["position"].attrs["units"] == "m" and ds["mass"].attrs["units"] == "kg m-1"
        assert ds.attrs["scene"] == "tiny" and ds.attrs["smoothing_length"] == 0.13
        assert ds.encoding["source"] == str(path.resolve())
        assert "kinetic_energy" not in ds


def test_the_energy_budget_is_read_when_the_file_has_it(tmp_path):
    ds = open_netcdf_history(write(tmp_path / "e.nc", energy=True), None)
    np.testing.assert_array_equal(ds["kinetic_energy"].values, [0.0, 1.5, 3.0])
    assert np.isnan(ds["potential_energy"].values).all()  # not given: NaN
    assert ds["kinetic_energy"].dims == ("time",)


def test_schema_problems_are_listed_in_one_error(tmp_path):
    path = write(tmp_path / "bad.nc", compression=None)
    with netCDF4.Dataset(path, "r+") as nc:
        nc.delncattr("featureType")
        nc.delncattr("rho0")
        nc["density"].units = "g cm-3"
        nc.renameVariable("pressure", "p")
    with pytest.raises(HistoryFormatError) as caught:
        open_netcdf_history(path, None)
    text = str(caught.value)
    assert text.startswith(f"{path}: not a particle history as described in data_schema.md")
    for problem in ("missing global attribute featureType", "missing global attribute(s): rho0",
                    "variable 'density' has units 'g cm-3', expected 'kg m-3'",
                    "missing variable 'pressure'"):
        assert problem in text


def test_a_last_frame_without_its_time_is_left_out_with_a_warning(tmp_path):
    path = write(tmp_path / "cut.nc", frames=2)
    with netCDF4.Dataset(path, "a") as nc:  # as a writer killed after the fields of frame 2
        for name in ("x", "y", "vx", "vy", "density", "pressure"):
            nc[name][2, :] = 1.0
    with pytest.warns(RuntimeWarning, match=r"cut\.nc: its last frame has no time .* 2 "
                                            r"complete frame\(s\) of 3"):
        ds = open_netcdf_history(path, None)
    np.testing.assert_array_equal(ds["time"].values, TIMES[:2])
    np.testing.assert_array_equal(ds["position"].values[1], _frame(1)[0])


def test_a_damaged_chunk_is_named_by_variable_and_frame(tmp_path):
    path = write(tmp_path / "dam.nc", compression=None, chunk_frames=1)
    data = bytearray(path.read_bytes())
    at = data.find(np.float64(MARKER).tobytes())
    assert at > 0
    data[at + 3] ^= 0x5A  # fletcher32 no longer matches frame 1's x
    path.write_bytes(bytes(data))
    with pytest.raises(HistoryFormatError, match=r"dam\.nc: variable 'x'.*cannot be read"):
        open_netcdf_history(path, None)
    # Lazily, frames 0 and 2 are read (and checked) at open; frame 1 when computed.
    ds = open_netcdf_history(path, {"time": 1})
    with ds:
        np.testing.assert_array_equal(ds["position"][2].values, _frame(2)[0])
        with pytest.raises(HistoryFormatError, match=r"variable 'x', frames 1 to 1: cannot"):
            ds["position"][1].values


def test_chunks_are_translated_to_the_files_dimensions():
    assert _disk_chunks(None) is None and _disk_chunks("auto") == "auto"
    assert _disk_chunks({}) == {}
    # A dimension not named is not split; space is not a dimension on disk.
    assert _disk_chunks({"time": 1, "space": 2}) == {"obs": 1, "trajectory": -1}
    assert _disk_chunks({"particle": 100}) == {"obs": -1, "trajectory": 100}
    with pytest.raises(ValueError, match="chunks: unknown dimension 'frame'"):
        _disk_chunks({"frame": 1})


def test_a_file_that_is_not_netcdf_is_named(tmp_path):
    path = tmp_path / "text.nc"
    path.write_text("time,x\n0,1\n")
    with pytest.raises(HistoryFormatError, match=r"text\.nc: cannot be read as a netCDF file"):
        open_netcdf_history(path, None)


def test_a_resumed_history_reads_with_the_frames_it_had(tmp_path):
    # A run resumed after a kill (solver.core.history.HistoryWriter.reopen): the interrupted
    # frame's slot is written again and every earlier frame reads back unchanged.
    path = write(tmp_path / "resumed.nc", frames=2)
    with netCDF4.Dataset(path, "a") as nc:
        nc["x"][2, :] = -9.0  # fields of frame 2, no time: killed while writing it
    with HistoryWriter.reopen(path) as writer:
        assert writer.frames_written == 2
        writer.write_frame(TIMES[2], *_frame(2))
    ds = open_netcdf_history(path, None)
    np.testing.assert_array_equal(ds["time"].values, TIMES)
    for k in range(3):
        np.testing.assert_array_equal(ds["position"].values[k], _frame(k)[0])
        np.testing.assert_array_equal(ds["pressure"].values[k], _frame(k)[3])
