"""export-vtk's lean outputs (issue 26): zlib VTU in the history's precision, the walls
once, --fields / --only-fields, the XDMF's walls in every frame, the VTKHDF file.

The history is a compact float32 one with static walls (the DualSPHysics 3D fixture, its
boundary stored once), so every case of the issue appears at a tiny size: 3 frames.
Files are read back with meshio (an independent VTU reader), flowstruct.open_vtk_xml and
h5py; VTK itself where installed (it is not a test dependency).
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
from flowstruct.io.readers import open_dualsphysics
from solver.core import schema
from solver.core.history import HistoryWriter

DATA = Path(__file__).resolve().parents[2] / "data"
FLOWSTRUCT = Path(sys.executable).with_name("flowstruct")


@pytest.fixture(scope="module")
def compact(tmp_path_factory):
    """A compact float32 history whose boundary (kind 1) is static: stored in frame 0."""
    ds = open_dualsphysics([DATA / "dualsphysics_3d" / "PartFluid_*.vtk",
                            DATA / "dualsphysics_3d" / "PartBound_*.vtk"],
                           kernel="wendland_c2", spacing=0.1, coefh=0.7, time_out=0.05).load()
    attrs = {
        "scene": "dualsphysics_3d fixture", "kernel": ds.attrs["kernel"], "dimension": 3,
        "spacing": ds.attrs["spacing"], "smoothing_length": ds.attrs["smoothing_length"],
        "neighbours": 55.0, "rho0": 1000.0, "c_s": 20.0, "gamma": 7.0, "alpha": 0.1,
        "beta": 0.0, "xsph_eps": 0.5, "viscosity": 0.0, "background_pressure": 0.0,
        "clamp_negative_pressure": False, "periodic": (False, False, False),
        "domain_lower": (-0.5, -0.5, -0.5), "domain_upper": (1.5, 1.5, 1.5),
        "code_version": "test", "scene_toml": "",
    }
    path = tmp_path_factory.mktemp("lean") / "c32.nc"
    with HistoryWriter(path, particle_id=ds.particle.values, mass=ds.mass.values,
                       kind=ds.kind.values, dimension=3, attrs=attrs, dtype="float32",
                       layout=schema.LAYOUT_COMPACT,
                       static_kinds=schema.STATIC_KINDS) as writer:
        for k in range(ds.sizes["time"]):
            f = ds.isel(time=k)
            writer.write_frame(float(f.time), f.position.values, f.velocity.values,
                               f.density.values, f.pressure.values)
    return path


def _xml_header(path):
    """The XML of a VTU file up to its raw appended bytes (which are not XML)."""
    data = path.read_bytes()
    head = data[:data.index(b"<AppendedData")]
    tag = data[len(head):data.index(b">", len(head)) + 1]
    return ET.fromstring(head + tag + b"</AppendedData></VTKFile>")


def test_vtu_is_zlib_float32_and_the_walls_are_written_once(compact, tmp_path):
    ds = flowstruct.open_history(compact)
    walls = ds.kind.values == 1
    assert walls.any() and (~walls).any() and ds.position.dtype == np.float32
    pvd = vtk.export_vtk(ds, tmp_path, stem="c", progress=False)
    root = _xml_header(tmp_path / "c_0002.vtu")
    assert root.get("compressor") == "vtkZLibDataCompressor"
    assert root.get("header_type") == "UInt64"
    assert root.find("AppendedData").get("encoding") == "raw"
    assert root.find(".//Points/DataArray").get("type") == "Float32"
    # The collection: part 0 each frame's file, part 1 the one walls file at every time.
    entries = ET.parse(pvd).getroot().findall("./Collection/DataSet")
    assert [(e.get("file"), e.get("part")) for e in entries] == [
        (name, part) for k in range(3)
        for name, part in ((f"c_{k:04d}.vtu", "0"), ("c_walls.vtu", "1"))]
    frame = meshio.read(tmp_path / "c_0002.vtu")
    assert frame.points.dtype == np.float32
    np.testing.assert_array_equal(frame.points, ds.position.isel(time=2).values[~walls])
    np.testing.assert_array_equal(np.squeeze(frame.point_data["particle"]),
                                  ds.particle.values[~walls])
    assert frame.point_data["Q"].dtype == np.float32  # derived fields in the precision too
    wall_file = meshio.read(tmp_path / "c_walls.vtu")
    np.testing.assert_array_equal(wall_file.points, ds.position.isel(time=0).values[walls])
    assert "Q" not in wall_file.point_data  # undefined outside the fluid
    # Read back as a series, every particle is in every frame, walls included.
    back = flowstruct.open_vtk_xml(pvd, kernel="wendland_c2", smoothing_length=0.07,
                                  rho0=1000.0, spacing=0.1)
    back = back.sortby("particle")
    np.testing.assert_array_equal(back.position.values, ds.position.values)
    np.testing.assert_array_equal(back.time.values, ds.time.values)


def test_walls_in_frames_keeps_their_per_frame_pressure(compact, tmp_path):
    ds = flowstruct.open_history(compact)
    vtk.export_vtk(ds, tmp_path, fields="pressure,kind", progress=False, walls="frames")
    assert not (tmp_path / "frame_walls.vtu").exists()
    mesh = meshio.read(tmp_path / "frame_0001.vtu")
    assert len(mesh.points) == ds.sizes["particle"]
    np.testing.assert_array_equal(np.squeeze(mesh.point_data["pressure"]),
                                  ds.pressure.isel(time=1).values)


def test_compressed_and_raw_files_hold_the_same_arrays(compact, tmp_path):
    ds = flowstruct.open_history(compact)
    vtk.export_vtk(ds, tmp_path / "z", progress=False)
    vtk.export_vtk(ds, tmp_path / "r", progress=False, compress=False)
    z, r = meshio.read(tmp_path / "z" / "frame_0001.vtu"), meshio.read(
        tmp_path / "r" / "frame_0001.vtu")
    np.testing.assert_array_equal(z.points, r.points)
    for name in r.point_data:
        np.testing.assert_array_equal(z.point_data[name], r.point_data[name])
    zsize = sum(p.stat().st_size for p in (tmp_path / "z").iterdir())
    rsize = sum(p.stat().st_size for p in (tmp_path / "r").iterdir())
    assert zsize < rsize  # zlib's connectivity, ids and lattice walls shrink


def test_cli_fields_add_only_fields_replace_and_progress_lines(compact, tmp_path):
    def run(*options):
        return subprocess.run([str(FLOWSTRUCT), "export-vtk", str(compact), *options],
                              check=False, capture_output=True, text=True, timeout=120)

    result = run("--out", str(tmp_path / "a"), "--fields", "mass,vgt_valid", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert "export-vtk" not in result.stderr
    names = set(meshio.read(tmp_path / "a" / "c32_0000.vtu").point_data)
    assert names == set(vtk.DEFAULT_FIELDS) | {"mass", "vgt_valid"}
    result = run("--out", str(tmp_path / "b"), "--only-fields", "Q", "--vtkhdf")
    assert result.returncode == 0, result.stderr
    assert set(meshio.read(tmp_path / "b" / "c32_0000.vtu").point_data) == {"Q"}
    assert f"vtkhdf             {tmp_path / 'b' / 'c32.vtkhdf'}" in result.stdout
    with h5py.File(tmp_path / "b" / "c32.vtkhdf") as f:
        assert set(f["VTKHDF/PointData"]) == {"Q"}
    # stderr is a pipe, not a terminal: plain progress lines (solver.core.progress), no \r.
    assert "export-vtk: 100% (3/3 frame)" in result.stderr and "\r" not in result.stderr
    with pytest.raises(ValueError, match="not both"):
        vtk.cli_fields("Q", "Q")  # the command's check, before it opens anything
    with pytest.raises(ValueError, match="names no field"):
        vtk.cli_fields(None, " , ")


def _resolve(item, folder):
    """The values an XDMF DataItem names: a HyperSlab of an HDF5 dataset, or JOIN."""
    if item.get("ItemType") == "HyperSlab":
        r0, c0, _, _, nr, nc = map(int, item[0].text.split())
        name, _, dataset = item[1].text.partition(":")
        with h5py.File(folder / name) as f:
            return f[dataset][r0:r0 + nr, c0:c0 + nc].ravel()
    assert item.get("ItemType") == "Function" and item.get("Function").startswith("JOIN(")
    return np.stack([_resolve(child, folder) for child in item], axis=1)


def test_xdmf_shows_the_walls_in_every_frame(compact, tmp_path):
    """A compact history's walls are NaN in its frames after 0: the XDMF points their
    coordinates and velocity at frame 0's row, their pressure at frame k's."""
    ds = flowstruct.open_history(compact)
    xdmf = flowstruct.write_xdmf(compact, tmp_path / "c.xdmf")
    frames = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
    assert len(frames) == 3
    k = 2
    assert frames[k].get("CollectionType") == "Spatial"
    points, pressure, velocity = [], [], []
    for grid in frames[k].findall("Grid"):
        points.append(np.stack([_resolve(i, tmp_path)
                                for i in grid.find("Geometry").findall("DataItem")], axis=1))
        attrs = {a.get("Name"): a.find("DataItem") for a in grid.findall("Attribute")}
        pressure.append(_resolve(attrs["pressure"], tmp_path))
        velocity.append(_resolve(attrs["velocity"], tmp_path))
        assert int(grid.find("Topology").get("NumberOfElements")) == len(points[-1])
    np.testing.assert_array_equal(np.concatenate(points), ds.position.isel(time=k).values)
    np.testing.assert_array_equal(np.concatenate(velocity), ds.velocity.isel(time=k).values)
    np.testing.assert_array_equal(np.concatenate(pressure), ds.pressure.isel(time=k).values)
    assert np.isfinite(np.concatenate(points)).all()


def test_vtkhdf_steps_hold_what_the_vtu_files_hold(compact, tmp_path):
    ds = flowstruct.open_history(compact)
    from flowstruct.export.vtkhdf import write_vtkhdf

    path = write_vtkhdf(ds, tmp_path / "c.vtkhdf", progress=False)
    vtk.export_vtk(ds, tmp_path, progress=False, walls="frames")
    with h5py.File(path) as f:
        root = f["VTKHDF"]
        assert root.attrs["Type"] == b"UnstructuredGrid"
        assert tuple(root.attrs["Version"]) == (2, 0)
        steps = root["Steps"]
        assert steps.attrs["NSteps"] == 3
        np.testing.assert_array_equal(steps["Values"][:], ds.time.values)
        k = 2
        n = int(root["NumberOfPoints"][steps["PartOffsets"][k]])
        start = int(steps["PointOffsets"][k])
        mesh = meshio.read(tmp_path / "frame_0002.vtu")
        np.testing.assert_array_equal(root["Points"][start:start + n], mesh.points)
        for name in ("Q", "velocity", "particle"):
            first = int(steps["PointDataOffsets"][name][k])
            np.testing.assert_array_equal(
                root["PointData"][name][first:first + n].reshape(n, -1),
                mesh.point_data[name].reshape(n, -1))
        cells = int(steps["CellOffsets"][k, 0]) + k  # each part's Offsets has n + 1 values
        np.testing.assert_array_equal(root["Offsets"][cells:cells + n + 1], np.arange(n + 1))


def test_vtk_itself_reads_the_walls_the_xdmf_and_the_vtkhdf(compact, tmp_path):
    """VTK's own readers (ParaView's), where the vtk package is installed (not a test
    dependency: checked by hand with vtk 9.7.2 from PyPI, where this passes; that wheel
    has no PVD reader, which is ParaView's)."""
    vtk_module = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    ds = flowstruct.open_history(compact)
    walls, k = ds.kind.values == 1, 2
    vtk.export_vtk(ds, tmp_path, progress=False)
    reader = vtk_module.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(tmp_path / "frame_walls.vtu"))
    reader.Update()
    np.testing.assert_array_equal(vtk_to_numpy(reader.GetOutput().GetPoints().GetData()),
                                  ds.position.isel(time=0).values[walls])
    xdmf = vtk_module.vtkXdmfReader()
    xdmf.SetFileName(str(flowstruct.write_xdmf(compact, tmp_path / "c.xdmf")))
    xdmf.UpdateInformation()
    xdmf.UpdateTimeStep(float(ds.time.values[k]))
    blocks = xdmf.GetOutputDataObject(0)
    points = [vtk_to_numpy(blocks.GetBlock(b).GetPoints().GetData())
              for b in range(blocks.GetNumberOfBlocks())]
    np.testing.assert_array_equal(np.concatenate(points), ds.position.isel(time=k).values)
    from flowstruct.export.vtkhdf import write_vtkhdf

    hdf = vtk_module.vtkHDFReader()
    hdf.SetFileName(str(write_vtkhdf(ds, tmp_path / "c.vtkhdf", progress=False)))
    hdf.UpdateInformation()
    hdf.UpdateTimeStep(float(ds.time.values[k]))
    grid = hdf.GetOutputDataObject(0)
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()),
                                  ds.position.isel(time=k).values)
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPointData().GetArray("pressure")),
                                  ds.pressure.isel(time=k).values)
    assert grid.GetNumberOfCells() == ds.sizes["particle"]


def test_float32_fields_with_float64_positions(compact, tmp_path):
    """``output.precision = "float32"`` stores the fields float32 and the positions
    float64: each keeps its own precision in the VTU (no rounding of either)."""
    ds = flowstruct.open_history(compact).load()
    ds["position"] = ds.position.astype(np.float64)
    vtk.export_vtk(ds, tmp_path, fields="velocity,density,Q", progress=False)
    mesh = meshio.read(tmp_path / "frame_0001.vtu")
    walls = ds.kind.values == 1
    assert mesh.points.dtype == np.float64
    assert {n: a.dtype for n, a in mesh.point_data.items()} == {
        "velocity": np.float32, "density": np.float32, "Q": np.float32}
    np.testing.assert_array_equal(np.squeeze(mesh.point_data["density"]),
                                  ds.density.isel(time=1).values[~walls])


def test_xdmf_with_scattered_walls_falls_back_to_one_grid(compact, tmp_path, monkeypatch):
    monkeypatch.setattr("flowstruct.export.xdmf.MAX_RUNS", 1)
    with pytest.warns(UserWarning, match="frame 0 only"):
        xdmf = flowstruct.write_xdmf(compact, tmp_path / "c.xdmf")
    frames = ET.parse(xdmf).getroot().findall("./Domain/Grid/Grid")
    assert all(f.get("GridType") == "Uniform" for f in frames)
