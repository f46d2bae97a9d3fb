"""flowstruct export-vtk: VTU frames and a .pvd time series, read back with meshio.

The writer (flowstruct.export.vtk.write_vtu) is numpy + the standard library; meshio's VTU reader
is an independent implementation of the format, so a file it reads back correctly is a
file ParaView (VTK's own reader, which meshio follows) can open.
"""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest

import flowstruct
from flowstruct.export import vtk
from flowstruct.io.readers import open_dualsphysics, open_pysph
from solver.core.history import HistoryWriter

DATA = Path(__file__).resolve().parents[2] / "data"
FLOWSTRUCT = Path(sys.executable).with_name("flowstruct")


def reference_fields(ds, k, eps_A=0.5):
    """P, Q, R, Delta, class and vorticity of frame k computed directly (the chain of
    flowstruct analyse)."""
    A = flowstruct.velocity_gradient(ds, method="corrected")
    inv = flowstruct.invariants(flowstruct.normalise_vgt(flowstruct.smooth_vgt(A, ds, eps_A)))
    out = {name: inv[name].isel(time=k).values for name in inv.data_vars}
    out["class"] = flowstruct.classify_flow(inv).isel(time=k).values
    out["vorticity"] = flowstruct.vorticity(A).isel(time=k).values
    return out


def test_export_reads_back_with_meshio(tmp_path):
    ds = open_pysph(str(DATA / "pysph_dam_break_3d" / "*.hdf5"))
    pvd = vtk.export_vtk(ds, tmp_path, stem="db3", progress=False)
    # The collection: one DataSet per frame, with the frame times.
    entries = ET.parse(pvd).getroot().findall("./Collection/DataSet")
    assert [e.get("file") for e in entries] == [f"db3_{k:04d}.vtu" for k in range(3)]
    np.testing.assert_allclose([float(e.get("timestep")) for e in entries], ds.time.values,
                               rtol=0, atol=0)
    k = 2
    mesh = meshio.read(tmp_path / "db3_0002.vtu")
    expected = reference_fields(ds, k)
    # Positions exactly (float64 written as float64), all particles present.
    np.testing.assert_array_equal(mesh.points, ds.position.isel(time=k).values)
    assert mesh.cells[0].type == "vertex" and len(mesh.cells[0].data) == ds.sizes["particle"]
    data = {name: np.squeeze(values) for name, values in mesh.point_data.items()}
    assert set(vtk.DEFAULT_FIELDS) <= set(data)
    # A derived field, bit for bit what the chain gives (same computation, no rounding).
    np.testing.assert_array_equal(data["Q"], expected["Q"])
    np.testing.assert_array_equal(data["Delta"], expected["Delta"])
    np.testing.assert_array_equal(data["class"], expected["class"])
    np.testing.assert_array_equal(data["vorticity"], expected["vorticity"])
    np.testing.assert_array_equal(data["particle"], ds.particle.values)
    np.testing.assert_array_equal(data["kind"], ds.kind.values)
    assert data["class"].dtype == np.int8
    fluid = ds.kind.values == 0
    assert np.isfinite(data["Q"][fluid]).all() and np.isnan(data["Q"][~fluid]).all()


def test_export_2d_pads_to_three_components_and_selects_fields(tmp_path):
    ds = open_dualsphysics(str(DATA / "dualsphysics_2d" / "PartAll_*.csv"),
                           kernel="wendland_c2", spacing=0.05, smoothing_length=0.065,
                           time_out=0.1, rho0=1000.0)
    pvd = vtk.export_vtk(ds, tmp_path, fields="Q,class,velocity", progress=False)
    assert pvd.name == "frame.pvd"
    mesh = meshio.read(tmp_path / "frame_0001.vtu")
    assert set(mesh.point_data) == {"Q", "class", "velocity"}
    np.testing.assert_array_equal(mesh.points[:, :2], ds.position.isel(time=1).values)
    np.testing.assert_array_equal(mesh.points[:, 2], 0.0)
    velocity = mesh.point_data["velocity"]
    assert velocity.shape == (ds.sizes["particle"], 3)
    np.testing.assert_array_equal(velocity[:, :2], ds.velocity.isel(time=1).values)
    # The linear field's normalised VGT has one Q everywhere in the fluid (Q = -det/|A|^2
    # for a traceless 2D tensor); the file holds exactly what the chain gives.
    np.testing.assert_array_equal(np.squeeze(mesh.point_data["Q"]),
                                  reference_fields(ds, 1)["Q"])
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['Lambda'\]"):
        vtk.export_vtk(ds, tmp_path, fields="Q,Lambda")


def test_absent_particles_are_left_out(tmp_path):
    ds = open_pysph(str(DATA / "pysph_dam_break_2d" / "*.hdf5")).load()
    ds["position"][1, :10] = np.nan  # ten particles absent from frame 1
    vtk.export_vtk(ds, tmp_path, fields="particle,density", progress=False)
    mesh = meshio.read(tmp_path / "frame_0001.vtu")
    assert len(mesh.points) == ds.sizes["particle"] - 10
    np.testing.assert_array_equal(np.squeeze(mesh.point_data["particle"]),
                                  ds.particle.values[10:])


def write_history(path, ds):
    """A data_schema.md history of a reader's Dataset (reader -> history -> export)."""
    attrs = {
        "scene": "dualsphysics_3d fixture", "kernel": ds.attrs["kernel"], "dimension": 3,
        "spacing": ds.attrs["spacing"], "smoothing_length": ds.attrs["smoothing_length"],
        "neighbours": 55.0, "rho0": 1000.0, "c_s": 20.0, "gamma": 7.0, "alpha": 0.1,
        "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0, "background_pressure": 0.0,
        "clamp_negative_pressure": False, "periodic": (False, False, False),
        "domain_lower": (-0.5, -0.5, -0.5), "domain_upper": (1.5, 1.5, 1.5),
        "precision": "float64", "code_version": "test", "scene_toml": "",
    }
    ds = ds.load()
    with HistoryWriter(path, particle_id=ds.particle.values, mass=ds.mass.values,
                       kind=ds.kind.values, dimension=3, attrs=attrs) as writer:
        for k in range(ds.sizes["time"]):
            f = ds.isel(time=k)
            writer.write_frame(float(f.time), f.position.values, f.velocity.values,
                               f.density.values, f.pressure.values)
    return path


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    ds = open_dualsphysics([DATA / "dualsphysics_3d" / "PartFluid_*.vtk",
                            DATA / "dualsphysics_3d" / "PartBound_*.vtk"],
                           kernel="wendland_c2", spacing=0.1, coefh=0.7, time_out=0.05)
    return write_history(tmp_path_factory.mktemp("vtk") / "tg3d.nc", ds)


def test_cli_export_vtk(history, tmp_path):
    out = tmp_path / "vtk"
    result = subprocess.run(
        [str(FLOWSTRUCT), "export-vtk", str(history), "--out", str(out),
         "--fields", "Q,R,Delta,class", "--no-progress", "--xdmf"],
        check=False, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert (out / "tg3d.pvd").exists() and len(list(out.glob("tg3d_*.vtu"))) == 3
    ds = flowstruct.open_history(history)
    mesh = meshio.read(out / "tg3d_0001.vtu")
    np.testing.assert_array_equal(mesh.points, ds.position.isel(time=1).values)
    np.testing.assert_array_equal(np.squeeze(mesh.point_data["R"]),
                                  reference_fields(ds, 1)["R"])
    assert history.with_suffix(".xdmf").exists()
    bad = subprocess.run([str(FLOWSTRUCT), "export-vtk", str(history), "--out", str(out),
                          "--fields", "nope"], check=False, capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "unknown field(s) ['nope']" in bad.stderr


def test_xdmf_points_at_the_history_datasets(history, tmp_path):
    """The XDMF's hyperslabs name datasets of the netCDF file and select frame k's row."""
    xdmf = vtk.write_xdmf(history, tmp_path / "tg3d.xdmf")
    root = ET.parse(xdmf).getroot()
    grids = root.findall("./Domain/Grid/Grid")
    assert len(grids) == 3
    ds = flowstruct.open_history(history)
    np.testing.assert_allclose([float(g.find("Time").get("Value")) for g in grids],
                               ds.time.values)
    geometry = grids[2].find("Geometry")
    assert geometry.get("GeometryType") == "X_Y_Z"
    with h5py.File(history) as f:
        for axis, slab in zip("xyz", geometry.findall("DataItem")):
            start, _, _, _, count_rows, count_cols = map(int, slab[0].text.split())
            file_name, _, dataset = slab[1].text.partition(":")
            assert (tmp_path / file_name).resolve() == history.resolve()
            values = f[dataset][start, :]
            np.testing.assert_array_equal(values, ds.position.sel(space=axis).isel(time=2))
            assert (start, count_rows, count_cols) == (2, 1, ds.sizes["particle"])


def test_vtk_itself_reads_the_vtu_and_the_xdmf(history, tmp_path):
    """VTK's own readers (the ones ParaView uses), where the vtk package is installed
    (not a test dependency: checked by hand with vtk 9.7.2, where this passes)."""
    vtk_module = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    ds = flowstruct.open_history(history)
    vtk.export_vtk(ds, tmp_path, fields="Q", progress=False)
    reader = vtk_module.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / "frame_0001.vtu"))
    reader.Update()
    grid = reader.GetOutput()
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()),
                                  ds.position.isel(time=1).values)
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPointData().GetArray("Q")),
                                  reference_fields(ds, 1)["Q"])
    xdmf = vtk_module.vtkXdmfReader()
    xdmf.SetFileName(str(vtk.write_xdmf(history, tmp_path / "h.xdmf")))
    xdmf.UpdateInformation()
    times = xdmf.GetOutputInformation(0).Get(
        vtk_module.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    np.testing.assert_allclose(times, ds.time.values)
    xdmf.UpdateTimeStep(times[2])
    frame = xdmf.GetOutputDataObject(0)
    np.testing.assert_array_equal(vtk_to_numpy(frame.GetPoints().GetData()),
                                  ds.position.isel(time=2).values)
    np.testing.assert_array_equal(vtk_to_numpy(frame.GetPointData().GetArray("velocity")),
                                  ds.velocity.isel(time=2).values)


def test_an_interrupted_export_leaves_no_partial_file(history, tmp_path, monkeypatch):
    # Each .vtu, .pvd and .xdmf goes to a temporary name and is renamed when complete: a
    # failure (here a Ctrl-C in the second frame's write) leaves the earlier files whole,
    # no half-written file, and an existing file as it was.
    ds = flowstruct.open_history(history)
    out = tmp_path / "vtk"
    out.mkdir()
    (out / "tg3d_0001.vtu").write_bytes(b"an earlier export")
    calls = []

    def interrupted(blocks):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt

    real_open = open

    class Writer:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            self.f.__enter__()
            return self

        def __exit__(self, *exc):
            return self.f.__exit__(*exc)

        def write(self, data):
            return self.f.write(data)

        def writelines(self, blocks):
            interrupted(blocks)
            return self.f.writelines(blocks)

    monkeypatch.setattr("flowstruct.io.checks.open", lambda *a: Writer(real_open(*a)),
                        raising=False)
    with pytest.raises(KeyboardInterrupt):
        vtk.export_vtk(ds, out, stem="tg3d", fields=["density"], progress=False)
    monkeypatch.undo()
    assert sorted(p.name for p in out.iterdir()) == ["tg3d_0000.vtu", "tg3d_0001.vtu"]
    assert (out / "tg3d_0001.vtu").read_bytes() == b"an earlier export"
    meshio.read(out / "tg3d_0000.vtu")


def test_export_never_writes_over_the_history_it_reads(history, tmp_path):
    with pytest.raises(ValueError, match="refusing to write over an input"):
        vtk.write_xdmf(history, history)
    copy = tmp_path / "h.pvd"
    copy.write_bytes(history.read_bytes())
    ds = flowstruct.open_history(copy)
    with pytest.raises(ValueError, match="refusing to write over an input"):
        vtk.export_vtk(ds, tmp_path, stem="h", fields=["density"], progress=False)
    assert copy.read_bytes() == history.read_bytes()
