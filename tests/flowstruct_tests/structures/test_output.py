"""flowstruct.write_structures (flowstruct.structures.output) from a history file, and
`export-vtk --fields structure,track`, the ParaView door onto label_structures /
track_structures (the `flowstruct structures` command's tests are in
tests/flowstruct_tests/cli/test_cli_structures.py)."""

import meshio
import numpy as np
import pytest
import xarray as xr
from _structure_flows import abc_history

import flowstruct


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """A periodic 3D ABC flow whose phase moves over three frames: rotation-dominated tubes."""
    return abc_history(tmp_path_factory.mktemp("abc") / "abc.nc")


def test_write_structures_from_a_history_file(history, tmp_path):
    """From a history on disk (opened lazily, frame by frame), 3D: the file has the labels,
    the 3D properties and the tracks, CF attributes on every variable."""
    paths = flowstruct.write_structures(history, tmp_path / "s.nc", figure=False)
    out = xr.open_dataset(paths["structures"])
    assert {"structure_label", "mean_vorticity", "vorticity_axis", "mean_R", "track",
            "event_kind"} <= set(out.variables)
    assert int(out.structure_label.max()) >= 0
    for name, var in out.data_vars.items():
        assert "long_name" in var.attrs, name


def test_export_vtk_structure_and_track_fields(history, tmp_path):
    ds = flowstruct.open_history(history, chunks={"time": 1})
    flowstruct.export_vtk(ds, tmp_path, fields="structure,track", stem="abc", progress=False)
    labels = flowstruct.label_structures(ds, "rotation").compute()
    tracks = flowstruct.track_structures(ds, labels)
    for k in range(ds.sizes["time"]):
        data = meshio.read(tmp_path / f"abc_{k:04d}.vtu").point_data
        structure, track = np.squeeze(data["structure"]), np.squeeze(data["track"])
        np.testing.assert_array_equal(structure, labels.isel(time=k).values)
        # Every particle of a structure carries that structure's track, the rest -1.
        expected = np.where(structure >= 0, tracks.track.values[k][structure], -1)
        np.testing.assert_array_equal(track, expected)
        assert (structure >= 0).any()
