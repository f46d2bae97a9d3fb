"""flowstruct.io.readers._common: what the PySPH and DualSPHysics readers share (file sets,
incompleteness reports, one delayed read per frame, kind codes, the dimension)."""

import os

import numpy as np
import pytest

from flowstruct import HistoryFormatError
from flowstruct.io.readers._common import (IncompleteOutputError, check_dimension, expand_paths,
                                           kind_codes, lazy_frames, report_incomplete)


def _files(folder, *names):
    for name in names:
        (folder / name).write_text("x")
    return [str(folder / name) for name in names]


def test_paths_from_globs_paths_and_lists_sorted_and_unique(tmp_path):
    a, b, c = _files(tmp_path, "run_2.vtk", "run_10.vtk", "other.csv")
    assert expand_paths(str(tmp_path / "run_*.vtk"), "VTK") == sorted([a, b])
    assert expand_paths(tmp_path / "other.csv", "CSV") == [c]
    # A file named twice (as a path and through a pattern) is read once.
    assert expand_paths([c, str(tmp_path / "*.csv"), os.path.relpath(c)], "CSV") == [c]


def test_what_cannot_be_a_file_set_is_refused_by_name(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\*\.vtk: no VTK files match"):
        expand_paths(str(tmp_path / "nope*.vtk"), "VTK")
    with pytest.raises(FileNotFoundError, match=r"gone\.vtk: no such VTK file"):
        expand_paths(tmp_path / "gone.vtk", "VTK")
    with pytest.raises(ValueError, match=r"is a directory; give a glob pattern of VTK files"):
        expand_paths(tmp_path, "VTK")
    with pytest.raises(FileNotFoundError, match="no VTK files given"):
        expand_paths([], "VTK")


def test_a_fifo_in_a_glob_is_refused_unopened(tmp_path):
    os.mkfifo(tmp_path / "run_1.vtk")  # opening it would block
    with pytest.raises(HistoryFormatError, match=r"run_1\.vtk"):
        expand_paths(str(tmp_path / "run_*.vtk"), "VTK")


def test_incomplete_sets_raise_or_warn_listing_every_problem():
    report_incomplete([], False, "run")  # nothing missing: nothing said
    with pytest.raises(IncompleteOutputError) as caught:
        report_incomplete(["part 3 missing", "part 5 truncated"], False, "the run")
    assert str(caught.value) == ("the run is incomplete:\n  - part 3 missing\n"
                                 "  - part 5 truncated\n(allow_partial=True reads the frames "
                                 "that are there)")
    assert isinstance(caught.value, HistoryFormatError)
    with pytest.warns(UserWarning, match=r"the run is incomplete:\n  - part 3 missing\n"
                                         r"\(reading the frames that are there\)"):
        report_incomplete(["part 3 missing"], True, "the run")


def test_lazy_frames_read_one_frame_per_task_when_computed():
    calls = []

    def read(paths):
        calls.append(paths)
        k = float(len(paths[0]))
        return (np.full((3, 2), k), np.full((3, 2), -k), np.full(3, 1000 + k), np.full(3, k))

    position, velocity, density, pressure = lazy_frames(
        read, [["a"], ["bb", "extra"]], n_particle=3, dimension=2, token="t")
    assert calls == []  # nothing read before compute
    assert position.shape == (2, 3, 2) and density.shape == (2, 3)
    assert position.dtype == np.float64 and position.chunks[0] == (1, 1)
    np.testing.assert_array_equal(position[1].compute(), np.full((3, 2), 2.0))
    assert calls == [("bb", "extra")]  # only the frame asked for, its paths as a tuple
    np.testing.assert_array_equal(density.compute(), [[1001.0] * 3, [1002.0] * 3])
    np.testing.assert_array_equal(velocity[0].compute(), -np.ones((3, 2)))


def test_kind_codes_and_the_dimension():
    assert kind_codes() == {"fluid": 0, "boundary": 1, "tracer": 2}
    assert check_dimension("3") == 3 and check_dimension(2.0) == 2
    with pytest.raises(ValueError, match="dimension must be 2 or 3, got 1"):
        check_dimension(1)
