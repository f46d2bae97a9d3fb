"""flowstruct.export.vtu: the VTU (vertex cells, appended binary, zlib blocks) and PVD writers,
read back with the project's own reader (flowstruct.io.readers.vtk_xml_file), meshio and
the XML itself; the block layout checked against VTK's "XML File Formats"."""

import xml.etree.ElementTree as ET
import zlib

import meshio
import numpy as np
import pytest

from flowstruct.export import vtu
from flowstruct.export.vtu import encode_block, vector3, write_pvd, write_vtu
from flowstruct.io.readers.vtk_xml_file import read_pvd, read_vtk_xml
from solver.core.output_guard import OutputExistsError

N = 5
POINTS_2D = (np.arange(2 * N, dtype=np.float32).reshape(N, 2) + 0.25)
DATA = {"density": np.linspace(990.0, 1010.0, N), "kind": np.array([0, 0, 1, 1, 2], np.int8),
        "valid": np.array([True, False, True, True, False]),
        "velocity": np.arange(2 * N, dtype=np.float64).reshape(N, 2) - 3.5,
        "particle": np.arange(N, dtype=np.int64) + 100}


def _header(path):
    """The file's XML up to its raw appended bytes (which are not XML)."""
    data = path.read_bytes()
    head = data[:data.index(b"<AppendedData")]
    return ET.fromstring(head + b"</VTKFile>")


@pytest.mark.parametrize("compress", [True, False])
def test_points_and_arrays_read_back_in_their_types(tmp_path, compress):
    path = tmp_path / "f.vtu"
    write_vtu(path, POINTS_2D, DATA, compress=compress)
    points, data, _ = read_vtk_xml(path)
    # 2D: z = 0 (ParaView's vectors have three components).
    np.testing.assert_array_equal(points, np.column_stack([POINTS_2D, np.zeros(N)]))
    np.testing.assert_array_equal(data["density"], DATA["density"])
    np.testing.assert_array_equal(data["velocity"][:, :2], DATA["velocity"])
    np.testing.assert_array_equal(data["velocity"][:, 2], 0.0)
    np.testing.assert_array_equal(data["kind"], DATA["kind"])
    np.testing.assert_array_equal(data["valid"], [1, 0, 1, 1, 0])  # bool as UInt8
    np.testing.assert_array_equal(data["particle"], DATA["particle"])
    root = _header(path)
    assert root.get("header_type") == "UInt64" and root.get("byte_order") == "LittleEndian"
    assert (root.get("compressor") == "vtkZLibDataCompressor") == compress
    types = {e.get("Name"): e.get("type") for e in root.iter("DataArray")}
    assert types == {"density": "Float64", "kind": "Int8", "valid": "UInt8",
                     "velocity": "Float64", "particle": "Int64", "Points": "Float32",
                     "connectivity": "Int32", "offsets": "Int32", "types": "UInt8"}
    # An independent reader sees N vertex cells.
    mesh = meshio.read(path)
    assert mesh.points.dtype == np.float32
    assert [(block.type, len(block.data)) for block in mesh.cells] == [("vertex", N)]
    np.testing.assert_array_equal(mesh.cells[0].data.ravel(), np.arange(N))


@pytest.mark.parametrize("compress", [True, False])
def test_a_frame_of_no_particles_reads_back_as_empty_arrays(tmp_path, compress):
    # E.g. a frame after every particle left the domain: zero rows of each array's
    # width and dtype, as a frame of N particles would have.
    path = tmp_path / "empty.vtu"
    empty = {name: values[:0] for name, values in DATA.items()}
    write_vtu(path, POINTS_2D[:0], empty, compress=compress)
    points, data, _ = read_vtk_xml(path)
    assert points.shape == (0, 3) and points.dtype == np.float64
    assert sorted(data) == sorted(DATA)
    shapes = {name: (values.shape, values.dtype) for name, values in data.items()}
    assert shapes == {"density": ((0,), np.float64), "kind": ((0,), np.int8),
                      "valid": ((0,), np.uint8), "velocity": ((0, 3), np.float64),
                      "particle": ((0,), np.int64)}
    piece = _header(path).find("UnstructuredGrid/Piece")
    assert (piece.get("NumberOfPoints"), piece.get("NumberOfCells")) == ("0", "0")
    # meshio (5.3) reads no file of zero cells, its own included, so no second reader here.


def test_blocks_follow_vtks_compressed_header(monkeypatch):
    monkeypatch.setattr(vtu, "BLOCK_SIZE", 16)
    raw = np.arange(5, dtype="<f8").tobytes()  # 40 bytes: blocks of 16, 16, 8
    block = encode_block(raw, compress=True)
    header = np.frombuffer(block[:6 * 8], "<u8")
    assert header[:3].tolist() == [3, 16, 8]
    pieces, at = [], 6 * 8
    for size in header[3:]:
        pieces.append(zlib.decompress(block[at:at + int(size)]))
        at += int(size)
    assert b"".join(pieces) == raw and at == len(block)
    assert encode_block(raw, compress=False) == np.uint64(40).tobytes() + raw
    assert np.frombuffer(encode_block(b"", compress=True), "<u8").tolist() == [0, 16, 0]


def test_several_blocks_read_back(tmp_path, monkeypatch):
    monkeypatch.setattr(vtu, "BLOCK_SIZE", 24)
    values = np.linspace(-1.0, 1.0, 40)
    write_vtu(tmp_path / "b.vtu", np.zeros((40, 3)), {"p": values})
    _, data, _ = read_vtk_xml(tmp_path / "b.vtu")
    np.testing.assert_array_equal(data["p"], values)


def test_names_are_escaped_and_rows_checked(tmp_path):
    write_vtu(tmp_path / "e.vtu", np.zeros((2, 3)), {'a "b" & <c>': np.ones(2)})
    _, data, _ = read_vtk_xml(tmp_path / "e.vtu")
    np.testing.assert_array_equal(data['a "b" & <c>'], [1.0, 1.0])
    with pytest.raises(ValueError, match="point data 'p' has 3 rows, points 2"):
        write_vtu(tmp_path / "r.vtu", np.zeros((2, 3)), {"p": np.ones(3)})
    assert not (tmp_path / "r.vtu").exists()


def test_an_existing_file_is_replaced_only_when_asked(tmp_path):
    path = tmp_path / "f.vtu"
    path.write_text("keep")
    with pytest.raises(OutputExistsError):
        write_vtu(path, np.zeros((1, 3)), {}, overwrite=False)
    assert path.read_text() == "keep"
    write_vtu(path, np.ones((1, 3)), {})
    np.testing.assert_array_equal(read_vtk_xml(path)[0], [[1.0, 1.0, 1.0]])


def test_a_collection_lists_each_time_and_part(tmp_path):
    pvd = tmp_path / "run.pvd"
    write_pvd(pvd, [(0.0, "f_0.vtu"), (0.5, "f_1.vtu", 0, "particles"),
                    (0.5, "walls & co.vtu", 1, "walls")])
    assert read_pvd(pvd) == [(0.0, "0", str(tmp_path / "f_0.vtu")),
                             (0.5, "0", str(tmp_path / "f_1.vtu")),
                             (0.5, "1", str(tmp_path / "walls & co.vtu"))]
    names = [e.get("name") for e in ET.parse(pvd).getroot().iter("DataSet")]
    assert names == [None, "particles", "walls"]
    with pytest.raises(OutputExistsError):
        write_pvd(pvd, [], overwrite=False)


def test_vector3_pads_only_what_has_fewer_than_three_components():
    np.testing.assert_array_equal(vector3([[1, 2]]), [[1, 2, 0]])
    assert vector3(np.zeros((2, 3), np.float32)).dtype == np.float32
    np.testing.assert_array_equal(vector3([1.0, 2.0]), [1.0, 2.0])  # scalars unchanged
