"""flowstruct.io.history_layout.normalise: a compact history (``time(obs)``, static walls in
frame 0 only) presented as the frames layout, lazily; the frames layout passed through; a
damaged frame 0 named.

The histories are the solver's own (solver.core.history.HistoryWriter): 4 moving fluid
particles and 3 static walls in 2D, 3 frames, uncompressed so that a stored value can be
found in the file's bytes.
"""

import numpy as np
import pytest
import xarray as xr

from flowstruct import HistoryFormatError, open_history
from flowstruct.io.history_layout import normalise
from solver.core import schema
from solver.core.history import HistoryWriter

KIND = np.array([0, 0, 0, 0, 1, 1, 1], dtype=np.int8)
N, TIMES = KIND.size, (0.0, 0.1, 0.2)
#: frame 0's x of the first wall: a value to find in the file's bytes.
MARKER = 0.123456789012345


def _frame(k):
    x = np.stack([np.linspace(0.2, 0.8, N), np.full(N, 0.5)], -1)
    x[4:, 0] = (MARKER, 0.45, 0.55)
    x[4:, 1] = 0.05
    x[:4] += 0.01 * k  # the fluid moves, the walls stay
    v = np.zeros((N, 2))
    v[:4, 0] = 0.1
    return x, v, np.full(N, 1000.0 + k), np.arange(N) + 10.0 * k


def write(path, layout):
    attrs = {
        "scene": "layout", "kernel": "wendland_c2", "dimension": 2, "spacing": 0.1,
        "smoothing_length": 0.13, "neighbours": 20.0, "rho0": 1000.0, "c_s": 10.0,
        "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.0, "viscosity": 0.0,
        "background_pressure": 0.0, "clamp_negative_pressure": False,
        "periodic": (False, False), "domain_lower": (0.0, 0.0), "domain_upper": (1.0, 1.0),
        "precision": "float64", "code_version": "test", "scene_toml": "",
    }
    with HistoryWriter(path, particle_id=np.arange(N), mass=np.ones(N), kind=KIND,
                       dimension=2, attrs=attrs, layout=layout,
                       static_kinds=schema.STATIC_KINDS, compression=None) as writer:
        for k, t in enumerate(TIMES):
            writer.write_frame(t, *_frame(k))
    return path


def _raw(path):
    return xr.open_dataset(path, engine="netcdf4", decode_times=False,
                           decode_timedelta=False, decode_coords=False)


def test_the_frames_layout_is_returned_as_it_is(tmp_path):
    raw = _raw(write(tmp_path / "frames.nc", schema.LAYOUT_FRAMES))
    with raw:
        assert raw.variables["time"].dims == ("obs", "trajectory")
        assert normalise(raw, "frames.nc") is raw
        assert normalise(raw.drop_vars("time")).equals(raw.drop_vars("time"))


def test_a_compact_history_reads_as_the_frames_layout(tmp_path):
    path = write(tmp_path / "compact.nc", schema.LAYOUT_COMPACT)
    raw = _raw(path)
    assert raw.variables["time"].dims == ("obs",)
    stored_x = raw["x"].values  # the walls' x is stored in frame 0 only
    assert np.isnan(stored_x[1:, 4:]).all() and np.isfinite(stored_x[:, :4]).all()
    out = normalise(raw, str(path))
    try:
        assert out["time"].dims == ("obs", "trajectory")
        np.testing.assert_array_equal(out["time"].values,
                                      np.repeat(np.array(TIMES)[:, None], N, axis=1))
        for k in range(len(TIMES)):
            x, v, rho, p = _frame(k)
            np.testing.assert_array_equal(out["x"].values[k], x[:, 0])
            np.testing.assert_array_equal(out["y"].values[k], x[:, 1])
            np.testing.assert_array_equal(out["vx"].values[k], v[:, 0])
            np.testing.assert_array_equal(out["pressure"].values[k], p)  # stored every frame
        # Lazy: one dask chunk per frame, and a single element reads as frame 0's wall.
        assert out["x"].chunks == ((1, 1, 1), (N,))
        assert float(out["x"][2, 4]) == MARKER
        np.testing.assert_array_equal(out["x"][1:, 4:6].values, [[MARKER, 0.45]] * 2)
        # raw itself is not changed
        assert raw.variables["time"].dims == ("obs",)
        assert np.isnan(raw["x"].values[2, 4])
    finally:
        out.close()


def test_open_history_presents_both_layouts_alike(tmp_path):
    frames = open_history(write(tmp_path / "f.nc", schema.LAYOUT_FRAMES))
    compact = open_history(write(tmp_path / "c.nc", schema.LAYOUT_COMPACT), chunks={"time": 1})
    with compact:
        for name in ("time", "position", "velocity", "density", "pressure", "kind"):
            np.testing.assert_array_equal(compact[name].values, frames[name].values)


def test_a_damaged_frame_0_is_a_history_format_error_naming_the_file(tmp_path):
    path = write(tmp_path / "damaged.nc", schema.LAYOUT_COMPACT)
    data = bytearray(path.read_bytes())
    at = data.find(np.float64(MARKER).tobytes())
    assert at > 0
    data[at + 2] ^= 0x5A  # the fletcher32 checksum of x's chunk no longer matches
    path.write_bytes(bytes(data))
    raw = _raw(path)
    with raw, pytest.raises(HistoryFormatError, match=r"damaged\.nc: frame 0 cannot be read"):
        normalise(raw, str(path))
