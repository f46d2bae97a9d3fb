"""`flowstruct structures` and `export-vtk --fields structure,track`: the command line and
ParaView doors onto flowstruct.write_structures / label_structures / track_structures."""

import meshio
import numpy as np
import pytest
import xarray as xr
from _structure_flows import abc_history

import flowstruct
from flowstruct.cli import main


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """A periodic 3D ABC flow whose phase moves over three frames: rotation-dominated tubes."""
    return abc_history(tmp_path_factory.mktemp("abc") / "abc.nc")


def test_structures_command_writes_what_write_structures_writes(history, tmp_path, capsys):
    out = tmp_path / "s.nc"
    assert main(["structures", str(history), "--kind", "rotation", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and (tmp_path / "s.png").exists()
    expected = flowstruct.write_structures(history, tmp_path / "direct.nc", figure=False)
    with xr.open_dataset(out) as got, xr.open_dataset(expected["structures"]) as want:
        np.testing.assert_array_equal(got.structure_label.values, want.structure_label.values)
        np.testing.assert_array_equal(got.track.values, want.track.values)
        assert int(got.structure_label.max()) >= 0


@pytest.mark.parametrize("args,message", [
    (["--threshold", "0"], "--threshold must be in (0, 1]"),
    (["--min-particles", "0"], "--min-particles must be at least 1"),
    (["--eps-A", "-1"], "eps_A must be finite and >= 0"),
])
def test_structures_command_refuses_bad_options(history, tmp_path, capsys, args, message):
    out = tmp_path / "s.nc"
    assert main(["structures", str(history), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_structures_command_never_writes_over_its_input(history, capsys):
    before = history.read_bytes()
    assert main(["structures", str(history), "--out", str(history)]) == 2
    assert "refusing to write over an input" in capsys.readouterr().err
    assert history.read_bytes() == before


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
