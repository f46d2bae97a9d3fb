"""flowstruct.export.vtkhdf.write_vtkhdf: a whole history as one temporal VTKHDF
UnstructuredGrid (VTK's VTKHDF 2.0 specification), read back with h5py: every frame's
points and point data where its Steps offsets say, absent particles left out, the
datasets compressed, the history's precision kept."""

import h5py
import numpy as np
import pytest

import flowstruct
from flowstruct.export.vtkhdf import write_vtkhdf
from solver.core.output_guard import OutputAliasError, OutputExistsError

T, N = 3, 6
FIELDS = "velocity,density,pressure,particle,kind"


def _history(dtype=np.float64):
    rng = np.random.default_rng(3)
    position = rng.random((T, N, 2)).astype(dtype)
    position[1, 4] = np.nan  # particle 4 does not exist in frame 1
    velocity = rng.random((T, N, 2)).astype(dtype)
    density = (1000.0 + rng.random((T, N))).astype(dtype)
    return flowstruct.from_arrays(position, velocity, 1.0, density, 0.13,
                                  pressure=np.arange(T * N, dtype=dtype).reshape(T, N),
                                  time=[0.0, 0.25, 0.5], particle=np.arange(N) + 10,
                                  kind=[0, 0, 0, 0, 0, 1])


def _frame(root, k, name=None):
    steps = root["Steps"]
    n = int(root["NumberOfPoints"][steps["PartOffsets"][k]])
    if name is None:
        start = int(steps["PointOffsets"][k])
        return root["Points"][start:start + n]
    start = int(steps["PointDataOffsets"][name][k])
    return root["PointData"][name][start:start + n]


def test_every_frame_reads_back_from_its_offsets(tmp_path):
    ds = _history()
    path = write_vtkhdf(ds, tmp_path / "h.vtkhdf", fields=FIELDS, progress=False)
    assert path == tmp_path / "h.vtkhdf"
    with h5py.File(path) as f:
        root = f["VTKHDF"]
        assert root.attrs["Type"] == b"UnstructuredGrid"
        assert root.attrs["Type"].dtype.kind == "S"  # fixed-length ASCII, as VTK expects
        assert tuple(root.attrs["Version"]) == (2, 0)
        steps = root["Steps"]
        assert steps.attrs["NSteps"] == T
        np.testing.assert_array_equal(steps["Values"][:], [0.0, 0.25, 0.5])
        np.testing.assert_array_equal(root["NumberOfPoints"][:], [N, N - 1, N])
        np.testing.assert_array_equal(root["NumberOfCells"][:], [N, N - 1, N])
        np.testing.assert_array_equal(steps["PointOffsets"][:], [0, N, 2 * N - 1])
        assert set(root["PointData"]) == {"velocity", "density", "pressure", "particle", "kind"}
        for k in range(T):
            keep = np.isfinite(ds.position.values[k, :, 0])
            expected = np.column_stack([ds.position.values[k][keep], np.zeros(keep.sum())])
            np.testing.assert_array_equal(_frame(root, k), expected)
            np.testing.assert_array_equal(_frame(root, k, "velocity")[:, :2],
                                          ds.velocity.values[k][keep])
            np.testing.assert_array_equal(_frame(root, k, "density"), ds.density.values[k][keep])
            np.testing.assert_array_equal(_frame(root, k, "pressure"),
                                          ds.pressure.values[k][keep])
            np.testing.assert_array_equal(_frame(root, k, "particle"), ds.particle.values[keep])
        np.testing.assert_array_equal(_frame(root, 1, "particle"), [10, 11, 12, 13, 15])
        # Vertex cells: each part's connectivity 0..n-1, its offsets 0..n.
        np.testing.assert_array_equal(root["Types"][:], 1)
        np.testing.assert_array_equal(root["Connectivity"][N:2 * N - 1], np.arange(N - 1))
        np.testing.assert_array_equal(root["Offsets"][N + 1:2 * N + 1], np.arange(N))


def test_the_datasets_are_compressed_and_keep_the_precision(tmp_path):
    path = write_vtkhdf(_history(np.float32), tmp_path / "h.vtkhdf", fields=FIELDS,
                        progress=False)
    with h5py.File(path) as f:
        root = f["VTKHDF"]
        for dataset in (root["Points"], root["PointData/density"], root["Connectivity"]):
            assert dataset.compression == "gzip" and dataset.shuffle
            assert dataset.maxshape[0] is None  # grows frame by frame
        assert root["Points"].dtype == np.float32
        assert root["PointData/velocity"].dtype == np.float32
        assert root["PointData/particle"].dtype == np.int64


def test_frames_chosen_and_files_refused(tmp_path):
    ds = _history()
    path = write_vtkhdf(ds, tmp_path / "last.vtkhdf", fields="density", frames=[-1],
                        progress=False)
    with h5py.File(path) as f:
        root = f["VTKHDF"]
        np.testing.assert_array_equal(root["Steps/Values"][:], [0.5])
        np.testing.assert_array_equal(_frame(root, 0, "density"), ds.density.values[2])
    with pytest.raises(OutputExistsError):
        write_vtkhdf(ds, path, fields="density", progress=False, overwrite=False)
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['speed'\]"):
        write_vtkhdf(ds, tmp_path / "x.vtkhdf", fields="speed", progress=False)
    assert not (tmp_path / "x.vtkhdf").exists()
    # Never over the history it reads (its source), whatever ``overwrite`` says.
    source = tmp_path / "h.nc"
    source.write_bytes(b"history")
    ds.encoding["source"] = str(source)
    with pytest.raises(OutputAliasError):
        write_vtkhdf(ds, source, fields="density", progress=False)
    assert source.read_bytes() == b"history"
