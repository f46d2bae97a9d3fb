"""flowstruct.io.readers._npz.load_member: ``.npz`` members read without unpickling arbitrary
objects. Files are made here with ``np.savez`` as PySPH's ``dump`` makes them (0-d object
arrays holding dicts of arrays beside a plain ``version``)."""

import numpy as np
import pytest

from flowstruct.io.readers._npz import PickleRefused, load_member

ARRAYS = {"x": np.linspace(0.0, 1.0, 5), "tag": np.arange(5, dtype=np.int32)}


class _Payload:
    """Pickles as a call of exec that writes a marker file: what a hostile file can do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def _pysph_like(path, extra=None):
    particles = {"fluid": {"arrays": dict(ARRAYS), "name": "fluid"}}
    solver_data = {"t": 0.25, "dt": 1e-4, "count": 187, **(extra or {})}
    np.savez(path, version=np.array(2), particles=np.array(particles, dtype=object),
             solver_data=np.array(solver_data, dtype=object))
    return path


def test_plain_and_object_members_are_read_as_written(tmp_path):
    path = _pysph_like(tmp_path / "run_00187.npz")
    assert load_member(path, "version") == 2
    particles = load_member(path, "particles").item()
    assert particles["fluid"]["name"] == "fluid"
    for name, values in ARRAYS.items():
        got = particles["fluid"]["arrays"][name]
        assert got.dtype == values.dtype
        np.testing.assert_array_equal(got, values)
    assert load_member(path, "solver_data").item() == {"t": 0.25, "dt": 1e-4, "count": 187}


def test_a_pickle_that_calls_something_is_refused_before_the_call(tmp_path):
    marker = tmp_path / "code_ran"
    path = _pysph_like(tmp_path / "hostile.npz", {"payload": _Payload(marker)})
    with pytest.raises(PickleRefused, match=r"it pickles builtins\.exec"):
        load_member(path, "solver_data")
    assert not marker.exists()
    assert load_member(path, "version") == 2  # the plain members are still read
    # Trusted files only: numpy's own unpickling runs the file's code.
    assert load_member(path, "solver_data", allow_pickle=True).item()["t"] == 0.25
    assert marker.exists()


def test_a_missing_member_is_a_key_error(tmp_path):
    path = _pysph_like(tmp_path / "run.npz")
    with pytest.raises(KeyError, match="particle_arrays"):
        load_member(path, "particle_arrays")


def test_a_file_that_is_no_npz_is_an_error_of_the_documented_kinds(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_bytes(b"not a zip archive")
    with pytest.raises((OSError, ValueError)):
        load_member(path, "particles")
