"""open_history (flowstruct.io.history): the one door to every format, and its refusals
before any reader runs."""

import numpy as np
import pytest

import flowstruct
from flowstruct import HistoryFormatError, open_history
from flowstruct.io import errors


def test_a_missing_file_is_named():
    with pytest.raises(FileNotFoundError, match="no_such.nc: no such particle-output file"):
        open_history("no_such.nc")


def test_a_file_of_no_known_format_is_a_history_format_error(tmp_path):
    path = tmp_path / "notes.nc"
    path.write_text("not a history")
    with pytest.raises(HistoryFormatError):
        open_history(path)
    # The error is a ValueError (bad input: the commands' exit status 2), defined once.
    assert issubclass(HistoryFormatError, ValueError)
    assert flowstruct.HistoryFormatError is errors.HistoryFormatError


def test_a_written_history_reads_back_eagerly_and_lazily(tmp_path):
    x = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0)), -1).reshape(-1, 2)
    ds = flowstruct.from_arrays(np.stack([x, x + 0.1]), np.zeros((2, 16, 2)), 1.0,
                                np.full((2, 16), 1000.0), 1.3, time=[0.0, 0.5])
    path = tmp_path / "h.nc"
    flowstruct.write_history(ds, path)
    eager = open_history(path)
    lazy = open_history(path, chunks={"time": 1})
    try:
        assert eager.attrs["input_format"] == lazy.attrs["input_format"]
        np.testing.assert_array_equal(eager.time, [0.0, 0.5])
        np.testing.assert_array_equal(eager.position, ds.position)
        assert lazy.position.chunks is not None
        np.testing.assert_array_equal(lazy.position.values, eager.position.values)
    finally:
        lazy.close()
