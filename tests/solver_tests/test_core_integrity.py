"""solver.core.integrity: verify_history reads every chunk of every complete frame once, so
that a flipped byte fails its fletcher32 checksum there, named by variable and frame."""

from __future__ import annotations

import re

import netCDF4
import numpy as np
import pytest

from solver.core import schema
from solver.core.history import HistoryWriter
from solver.core.integrity import verify_history

h5py = pytest.importorskip("h5py")

N, N_FRAMES = 6, 8
#: A value of each attribute type (the writer checks types, not meanings).
_VALUE = {"str": "x", "int": 1, "float": 0.5, "int array": (0, 0), "float array": (0.0, 0.0)}


def _attrs():
    attrs = {name: _VALUE[schema.ATTRIBUTES_BY_NAME[name].type]
             for name in schema.REQUIRED_ATTRIBUTES}
    return {**attrs, "dimension": 2, "precision": "float64", "kernel": "wendland_c2"}


def _write(path, frames):
    kind = np.array([0, 0, 0, 0, 1, 1], dtype=np.int8)
    rng = np.random.default_rng(0)
    walls = rng.random((2, 2))
    with HistoryWriter(path, particle_id=np.arange(N), mass=np.linspace(1.0, 2.0, N),
                       kind=kind, dimension=2, attrs=_attrs(),
                       layout=schema.LAYOUT_COMPACT, static_kinds=schema.STATIC_KINDS) as w:
        for k in range(frames):
            x = rng.random((N, 2))
            x[4:] = walls  # the walls never move (stored in frame 0 only)
            v = np.where(kind[:, None] == 1, 0.0, x)
            w.write_frame(0.01 * k, x, v, 1000.0 + x[:, 0], x[:, 1])


def _flip(path, variable, chunk=0):
    """Flip one byte in the middle of one stored chunk of ``variable``."""
    with h5py.File(path, "r") as f:
        info = f[variable].id.get_chunk_info(chunk)
    data = bytearray(path.read_bytes())
    data[info.byte_offset + info.size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    path = tmp_path_factory.mktemp("integrity") / "whole.nc"
    _write(path, N_FRAMES)
    return path.read_bytes()


def _copy(example, tmp_path):
    path = tmp_path / "h.nc"
    path.write_bytes(example)
    return path


def test_a_whole_history_verifies_with_its_frame_count(example, tmp_path):
    assert verify_history(_copy(example, tmp_path)) == N_FRAMES


def test_a_flipped_byte_is_named_by_its_variable_and_frame(example, tmp_path):
    path = _copy(example, tmp_path)
    with h5py.File(path, "r") as f:  # one chunk per frame: chunk 5 is frame 5
        assert f["density"].chunks[0] == 1
    _flip(path, "density", chunk=5)
    with pytest.raises(ValueError) as err:
        verify_history(path, "--resume")
    message = str(err.value)
    assert message.startswith(f"--resume: {path} is damaged: variable 'density' of frame 5 "
                              "does not read back")
    assert "a failed checksum or a broken chunk" in message and "\n" not in message


def test_a_flipped_byte_in_a_per_particle_variable(example, tmp_path):
    path = _copy(example, tmp_path)
    _flip(path, "mass")
    with pytest.raises(ValueError, match=re.escape(f"{path} is damaged: variable 'mass' "
                                                   "(not per frame) does not read back")):
        verify_history(path)


def test_a_flipped_byte_in_the_time(example, tmp_path):
    path = _copy(example, tmp_path)
    _flip(path, "time")
    with pytest.raises(ValueError, match="variable 'time' does not read back"):
        verify_history(path)


def test_a_frame_without_its_time_is_not_read(tmp_path):
    """The slot of a frame a killed run left half written is written again, not read."""
    path = tmp_path / "half.nc"
    _write(path, 2)
    with netCDF4.Dataset(path, "a") as nc:
        nc["density"][2, :] = 5.0  # the fields of a third frame, not its time
    _flip(path, "density", chunk=2)
    assert verify_history(path) == 2
    _flip(path, "density", chunk=2)  # flipped back: the chunk is whole again
    _flip(path, "density", chunk=1)
    with pytest.raises(ValueError, match="'density' of frame 1"):
        verify_history(path)


def test_a_file_that_is_not_netcdf(tmp_path):
    path = tmp_path / "not.nc"
    path.write_bytes(b"\x89HDF but not really" * 10)
    with pytest.raises(ValueError, match=rf"^ctx: {re.escape(str(path))} cannot be opened as "
                                         "netCDF .*: the file is damaged or not a history$"):
        verify_history(path, "ctx")
