"""The generic VTK XML reader (flowstruct.io.readers.vtk_xml): every encoding VTK writes, the
field-name map, series without a .pvd, particles aligned by id, and its refusals.

meshio (an independent writer) makes the ascii and inline base64 (raw, zlib, lzma)
files; the appended encodings (raw + zlib blocks, base64) are written here by hand
from VTK's "XML File Formats" (a header of UInt32 / UInt64 counts, then the data).
"""

import base64
import zlib

import meshio
import numpy as np
import pytest

from flowstruct import HistoryFormatError, open_history
from flowstruct.io.readers.vtk_xml import open_vtk_xml
from flowstruct.io.readers.vtk_xml_file import read_vtk_xml

RNG = np.random.default_rng(7)
N = 12
POINTS = RNG.random((N, 3))
VEL = RNG.random((N, 3))
RHO = 1000.0 + RNG.random(N)


@pytest.mark.parametrize(("binary", "compression"),
                         [(False, None), (True, None), (True, "zlib"), (True, "lzma")])
def test_meshio_encodings(tmp_path, binary, compression):
    path = tmp_path / "f.vtu"
    mesh = meshio.Mesh(POINTS, [("vertex", np.arange(N)[:, None])],
                       point_data={"Velocity": VEL, "Density": RHO})
    meshio.write(path, mesh, binary=binary, compression=compression)
    points, data, _ = read_vtk_xml(path)
    # Binary float64 is exact; meshio writes ascii as {:.11e}: 12 significant digits.
    check = np.testing.assert_array_equal if binary else (
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-11, atol=0))
    check(points, POINTS)
    check(data["Velocity"], VEL)
    check(data["Density"], RHO)


def _appended_vtp(path, arrays, encoding, header="UInt64", compress=False):
    """A PolyData file with every array appended (raw or base64), zlib blocks or not."""
    dtype = np.dtype("<u8" if header == "UInt64" else "<u4")
    blocks, heads, offset = [], [], 0
    for name, values in arrays.items():
        raw = np.ascontiguousarray(values, dtype="<f8").tobytes()
        if compress:  # one block: [nblocks, blocksize, lastblocksize, csize] then data
            packed = zlib.compress(raw)
            head = np.array([1, len(raw), len(raw), len(packed)], dtype=dtype).tobytes()
            parts = [head, packed]
        else:
            parts = [np.array([len(raw)], dtype=dtype).tobytes(), raw]
        block = b"".join(base64.b64encode(p) for p in parts) if encoding == "base64" \
            else b"".join(parts)
        comps = 1 if np.ndim(values) == 1 else np.shape(values)[1]
        heads.append((name, comps, offset))
        blocks.append(block)
        offset += len(block)
    xml = ['<?xml version="1.0"?>',
           f'<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" '
           f'header_type="{header}"'
           + (' compressor="vtkZLibDataCompressor"' if compress else "") + '>',
           f'<PolyData><Piece NumberOfPoints="{N}"><PointData>']
    for name, comps, off in heads[1:]:
        xml.append(f'<DataArray type="Float64" Name="{name}" NumberOfComponents="{comps}" '
                   f'format="appended" offset="{off}"/>')
    xml.append('</PointData><Points><DataArray type="Float64" NumberOfComponents="3" '
               f'format="appended" offset="{heads[0][2]}"/></Points></Piece></PolyData>')
    xml.append(f'<AppendedData encoding="{encoding}">_')
    with open(path, "wb") as f:
        f.write("\n".join(xml).encode() + b"".join(blocks) + b"\n</AppendedData></VTKFile>\n")


@pytest.mark.parametrize(("encoding", "header", "compress"),
                         [("raw", "UInt64", False), ("raw", "UInt32", True),
                          ("base64", "UInt32", False), ("base64", "UInt64", True)])
def test_appended_encodings(tmp_path, encoding, header, compress):
    path = tmp_path / "f.vtp"
    _appended_vtp(path, {"points": POINTS, "vel": VEL, "rho": RHO}, encoding, header, compress)
    points, data, _ = read_vtk_xml(path)
    np.testing.assert_array_equal(points, POINTS)
    np.testing.assert_array_equal(data["vel"], VEL)
    np.testing.assert_array_equal(data["rho"], RHO)


def _frame(path, ids, shift, extra=None):
    """One SPH-like frame file: ids, positions moved by ``shift``, fields."""
    rows = np.searchsorted(np.arange(N), ids)
    data = {"Vel": VEL[rows], "Rhop": RHO[rows], "Idp": ids.astype(np.int32),
            "Mass": np.full(ids.size, 0.001)}
    data.update(extra or {})
    meshio.write(path, meshio.Mesh(POINTS[rows] + shift, [("vertex", np.arange(ids.size)[:, None])],
                                   point_data=data))
    # The time as VTK's writers give it (meshio writes no FieldData): a TimeValue field.
    text = path.read_bytes().replace(
        b"<UnstructuredGrid>", b'<UnstructuredGrid><FieldData><DataArray type="Float64" '
        b'Name="TimeValue" NumberOfTuples="1" format="ascii">' + repr(shift).encode()
        + b"</DataArray></FieldData>", 1)
    path.write_bytes(text)


def test_series_without_pvd_aligned_by_id_with_times_from_the_files(tmp_path):
    # Frame 1 holds the particles in reverse order and has lost particle 5: rows are
    # matched by id, the lost one is NaN; the times are the files' TimeValue.
    _frame(tmp_path / "body_0000.vtu", np.arange(N), 0.0)
    _frame(tmp_path / "body_0001.vtu", np.delete(np.arange(N), 5)[::-1], 0.25)
    ds = open_history(tmp_path, kernel="cubic_spline", smoothing_length=0.1)
    assert ds.attrs["input_format"] == "vtk_xml" and ds.attrs["dimension"] == 3
    np.testing.assert_array_equal(ds["time"].values, [0.0, 0.25])
    position = ds["position"].values
    np.testing.assert_array_equal(position[1, 6], POINTS[6] + 0.25)
    assert np.isnan(position[1, 5]).all()
    np.testing.assert_array_equal(ds["velocity"].values[0], VEL)
    np.testing.assert_array_equal(ds["mass"].values, 0.001)
    # spacing estimated as (m / rho)^(1/3), and said so
    assert ds.attrs["spacing"] == pytest.approx(np.median(0.001 / RHO) ** (1 / 3), rel=1e-12)


def test_field_map_and_what_the_files_lack(tmp_path):
    _frame(tmp_path / "b_0000.vtu", np.arange(N), 0.0, {"Speed": VEL})
    path = str(tmp_path / "b_0000.vtu")
    with pytest.raises(ValueError, match="kernel="):
        open_vtk_xml(path)
    with pytest.raises(ValueError, match="smoothing_length="):
        open_vtk_xml(path, kernel="wendland_c2")
    ds = open_vtk_xml(path, kernel="wendland_c2", smoothing_length=0.1,
                      fields={"velocity": "Speed"})
    np.testing.assert_array_equal(ds["velocity"].values[0], VEL)
    with pytest.raises(HistoryFormatError, match="'NoSuch' is not a point array"):
        open_vtk_xml(path, kernel="wendland_c2", smoothing_length=0.1,
                     fields={"velocity": "NoSuch"})
    meshio.write(tmp_path / "c_0000.vtu", meshio.Mesh(POINTS, [("vertex", np.arange(N)[:, None])],
                                                      point_data={"U": VEL}))
    with pytest.raises(HistoryFormatError, match=r"no velocity array .*fields"):
        open_vtk_xml(str(tmp_path / "c_0000.vtu"), kernel="wendland_c2", smoothing_length=0.1)
