"""`flowstruct structures` and `export-vtk --fields structure,track`: the command line and
ParaView doors onto flowstruct.write_structures / label_structures / track_structures."""

import meshio
import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.cli import main
from solver.core.history import HistoryWriter


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """A periodic 3D ABC flow whose phase moves over three frames: rotation-dominated tubes."""
    m, dx = 12, 1.0 / 12
    g = (np.arange(m) + 0.5) * dx
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n, k = len(x), 2 * np.pi
    attrs = {"scene": "synthetic", "kernel": "wendland_c2", "dimension": 3, "spacing": dx,
             "smoothing_length": 1.3 * dx, "neighbours": 70.0, "rho0": 1000.0, "c_s": 20.0,
             "gamma": 7.0, "alpha": 0.1, "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0,
             "background_pressure": 0.0, "clamp_negative_pressure": False,
             "periodic": (True, True, True), "domain_lower": (0.0, 0.0, 0.0),
             "domain_upper": (1.0, 1.0, 1.0), "precision": "float64",
             "code_version": "test", "scene_toml": ""}
    path = tmp_path_factory.mktemp("abc") / "abc.nc"
    with HistoryWriter(path, particle_id=np.arange(n), mass=np.full(n, 1000 * dx ** 3),
                       kind=np.zeros(n, np.int8), dimension=3, attrs=attrs) as writer:
        for f in range(3):
            v = np.stack([np.sin(k * x[:, 2] + 0.1 * f) + np.cos(k * x[:, 1]),
                          np.sin(k * x[:, 0]) + np.cos(k * x[:, 2] + 0.1 * f),
                          np.sin(k * x[:, 1]) + np.cos(k * x[:, 0])], -1)
            writer.write_frame(0.1 * f, x, v, np.full(n, 1000.0), np.zeros(n))
    return path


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
