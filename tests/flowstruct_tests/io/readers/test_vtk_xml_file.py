"""flowstruct.io.readers.vtk_xml_file: one VTK XML point file (.vtu, .vtp) or collection
(.pvd) parsed with numpy, every encoding VTK writes read back exactly, and the refusals
naming the file and the array.

meshio (an independent writer) makes the ascii and inline base64 (raw, zlib, lzma)
files; the appended encodings (raw + zlib blocks, base64) are written here by hand
from VTK's "XML File Formats" (a header of UInt32 / UInt64 counts, then the data).
Moved here from test_vtk_xml.py (issue 28: one test file per module), with the pieces,
field data, collections and refusals added.
"""

import base64
import zlib

import meshio
import numpy as np
import pytest

from flowstruct import HistoryFormatError
from flowstruct.io.readers.vtk_xml_file import read_pvd, read_vtk_xml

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


def _ascii_file(path, body, kind="PolyData"):
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="%s" version="1.0">\n<%s>%s</%s>'
                    "</VTKFile>\n" % (kind, kind, body, kind))
    return path


def _piece(n, points, data=""):
    return (f'<Piece NumberOfPoints="{n}"><PointData>{data}</PointData><Points>'
            f'<DataArray type="Float32" NumberOfComponents="2" format="ascii">{points}'
            "</DataArray></Points></Piece>")


def test_pieces_are_joined_2d_points_padded_and_field_data_read(tmp_path):
    rho = '<DataArray type="Float64" Name="rho" format="ascii">%s</DataArray>'
    body = ('<FieldData><DataArray type="Float64" Name="TimeValue" NumberOfTuples="1" '
            'format="ascii">0.75</DataArray><DataArray type="String" Name="Label" '
            'format="ascii">65 0</DataArray></FieldData>'
            + _piece(2, "0 1 2 3", rho % "1000 1001"
                     + '<DataArray type="Int32" Name="only_here" format="ascii">1 2</DataArray>')
            + _piece(1, "4 5", rho % "1002"))
    points, data, field = read_vtk_xml(_ascii_file(tmp_path / "p.vtp", body))
    np.testing.assert_array_equal(points, [[0, 1, 0], [2, 3, 0], [4, 5, 0]])
    assert points.dtype == np.float64
    # The arrays every piece has, joined; an array of one piece only is left out.
    assert sorted(data) == ["rho"]
    np.testing.assert_array_equal(data["rho"], [1000.0, 1001.0, 1002.0])
    np.testing.assert_array_equal(field["TimeValue"], [0.75])
    assert "Label" not in field  # numeric field arrays only


def test_a_big_endian_uint32_file_reads_as_written(tmp_path):
    values = np.array([1.5, -2.25, 3.0])
    raw = np.array([values.nbytes], ">u4").tobytes() + values.astype(">f8").tobytes()
    xyz = np.arange(9.0).reshape(3, 3)
    points = np.array([xyz.nbytes], ">u4").tobytes() + xyz.astype(">f8").tobytes()
    path = tmp_path / "be.vtu"
    path.write_text(
        '<VTKFile type="UnstructuredGrid" byte_order="BigEndian" header_type="UInt32">'
        '<UnstructuredGrid><Piece NumberOfPoints="3"><PointData>'
        f'<DataArray type="Float64" Name="p" format="binary">{base64.b64encode(raw).decode()}'
        '</DataArray></PointData><Points><DataArray type="Float64" NumberOfComponents="3" '
        f'format="binary">{base64.b64encode(points).decode()}</DataArray></Points></Piece>'
        "</UnstructuredGrid></VTKFile>")
    got, data, _ = read_vtk_xml(path)
    np.testing.assert_array_equal(got, xyz)
    np.testing.assert_array_equal(data["p"], values)


@pytest.mark.parametrize(("text", "message"), [
    ("<VTKFile", r"not a readable VTK XML file"),
    ("<Other/>", r"the root element is <Other>, not <VTKFile>"),
    ('<VTKFile type="ImageData"><ImageData/></VTKFile>',
     r"a VTK XML 'ImageData' file; particles are read from UnstructuredGrid or PolyData"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="2"/></PolyData></VTKFile>',
     r"a Piece with 2 points has no <Points>"),
    ('<VTKFile type="PolyData"><PolyData></PolyData></VTKFile>', r"no Piece with points"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><Points><DataArray '
     'type="Float128" Name="pts" format="ascii">0 0 0</DataArray></Points></Piece>'
     "</PolyData></VTKFile>", r"DataArray 'pts' has type 'Float128'; expected one of"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><Points><DataArray '
     'type="Float64" Name="pts" format="hex">0</DataArray></Points></Piece></PolyData>'
     "</VTKFile>", r"DataArray 'pts' has format 'hex'"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><PointData><DataArray '
     'type="Float64" Name="vel" NumberOfComponents="3" format="ascii">1 2</DataArray>'
     '</PointData><Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">'
     "0 0 0</DataArray></Points></Piece></PolyData></VTKFile>",
     r"DataArray 'vel': 2 values are not a whole number of 3-vectors"),
    ('<VTKFile type="PolyData"><PolyData/><AppendedData encoding="raw">no marker',
     r"AppendedData has no '_' marker or no end \(a truncated file\?\)"),
])
def test_a_file_that_cannot_be_read_is_refused_naming_it(tmp_path, text, message):
    path = tmp_path / "frame_0007.vtp"
    path.write_text(text)
    with pytest.raises(HistoryFormatError, match=r"frame_0007\.vtp: " + message):
        read_vtk_xml(path)


def test_an_unsupported_compressor_is_named(tmp_path):
    path = tmp_path / "f.vtp"
    path.write_text('<VTKFile type="PolyData" compressor="vtkLZ4DataCompressor"><PolyData/>'
                    "</VTKFile>")
    with pytest.raises(ValueError, match="'vtkLZ4DataCompressor' is not supported"):
        read_vtk_xml(path)


def test_a_collection_lists_times_parts_and_files_relative_to_it(tmp_path):
    (tmp_path / "sub").mkdir()
    pvd = tmp_path / "sub" / "run.pvd"
    pvd.write_text('<VTKFile type="Collection"><Collection>'
                   '<DataSet timestep="0.5" part="1" file="walls.vtu"/>'
                   '<DataSet timestep="0" file="f_0.vtu"/></Collection></VTKFile>')
    folder = str(tmp_path / "sub")
    assert read_pvd(pvd) == [(0.5, "1", f"{folder}/walls.vtu"), (0.0, "0", f"{folder}/f_0.vtu")]


@pytest.mark.parametrize(("body", "message"), [
    ('<DataSet timestep="soon" file="a.vtu"/>', r"DataSet 'a.vtu' has timestep 'soon'"),
    ('<DataSet timestep="0"/>', r"a DataSet without a file attribute"),
    ("", r"the collection lists no DataSet"),
])
def test_a_collection_that_cannot_be_read_is_refused(tmp_path, body, message):
    pvd = tmp_path / "run.pvd"
    pvd.write_text(f'<VTKFile type="Collection"><Collection>{body}</Collection></VTKFile>')
    with pytest.raises(HistoryFormatError, match=r"run\.pvd: " + message):
        read_pvd(pvd)
    other = _ascii_file(tmp_path / "p.vtp", _piece(1, "0 0"))
    with pytest.raises(HistoryFormatError, match=r"a VTK XML 'PolyData' file, not a Collection"):
        read_pvd(other)


@pytest.mark.parametrize(("text", "message"), [
    ('<VTKFile type="PolyData"></VTKFile>',
     r"<VTKFile type='PolyData'> has no <PolyData> element; expected one holding the file's "
     r"Piece elements"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="2"><Points><DataArray '
     'type="Float64" NumberOfComponents="3" format="ascii">0 0 0</DataArray></Points></Piece>'
     "</PolyData></VTKFile>",
     r"a Piece with NumberOfPoints=2 has 3 values in <Points>; expected 2 points of 3 "
     r"components, or 2 \(x, y\): 6 or 4 values"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="2"><Points><DataArray '
     'type="Float64" format="ascii">0 0 0</DataArray></Points></Piece></PolyData></VTKFile>',
     r"a Piece with NumberOfPoints=2 has 3 values in <Points>; expected 2 points"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><Points><DataArray '
     'type="Float64" NumberOfComponents="3" format="ascii">0 a 0</DataArray></Points></Piece>'
     "</PolyData></VTKFile>",
     r"DataArray 'Points': value 1 is 'a'; expected a number of type Float64"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><PointData><DataArray '
     'type="Int32" Name="id" format="ascii">1.5</DataArray></PointData><Points><DataArray '
     'type="Float64" NumberOfComponents="3" format="ascii">0 0 0</DataArray></Points></Piece>'
     "</PolyData></VTKFile>",
     r"DataArray 'id': value 0 is '1.5'; expected a number of type Int32"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="many"/></PolyData></VTKFile>',
     r"<Piece> has NumberOfPoints='many'; expected a whole number >= 0"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><Points><DataArray '
     'type="Float64" Name="pts" NumberOfComponents="three" format="ascii">0 0 0</DataArray>'
     "</Points></Piece></PolyData></VTKFile>",
     r"<DataArray> 'pts' has NumberOfComponents='three'; expected a whole number >= 0"),
    ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><Points><DataArray '
     'type="Float64" Name="pts" NumberOfComponents="3" format="binary">AAAA!!</DataArray>'
     "</Points></Piece></PolyData></VTKFile>",
     r"DataArray 'pts' \(binary\) cannot be decoded \(.*\); a truncated or damaged file\?"),
], ids=["no-grid-element", "count-not-the-points", "flat-count-not-the-points",
        "not-a-number", "not-an-integer", "count-not-a-number", "components-not-a-number",
        "bad-base64"])
def test_a_malformed_file_is_refused_naming_it(tmp_path, text, message):
    path = tmp_path / "frame_0008.vtp"
    path.write_text(text)
    with pytest.raises(HistoryFormatError, match=r"frame_0008\.vtp: " + message):
        read_vtk_xml(path)
