"""flowstruct.io.readers.legacy_vtk.read_legacy_vtk: legacy binary VTK point files as PartVTK
writes them (tests/data/make_dualsphysics_fixture.save_vtk, a port of
``JSpVtkData::SaveVtk``) and the other sections of the format, read back exactly; a damaged
file is refused naming the file and the section."""

import sys
from pathlib import Path

import numpy as np
import pytest

from flowstruct import HistoryFormatError
from flowstruct.io.readers.legacy_vtk import read_legacy_vtk

DATA = Path(__file__).resolve().parents[3] / "data"
sys.path.insert(0, str(DATA))
import make_dualsphysics_fixture as dsph_fixture  # noqa: E402

N = 4
POS = np.array([[0.0, 0.5, 1.0], [0.25, 0.5, 1.0], [0.5, 0.75, -1.0], [2.0, 0.125, 0.0]])
VEL = np.array([[1.0, -1.0, 0.5]] * N) * np.arange(1, N + 1)[:, None]
RHOP = np.array([1000.0, 1000.5, 999.25, 1001.0])


def _partvtk(path):
    dsph_fixture.save_vtk(path, [("Pos", POS, "float3"), ("Idp", np.arange(N) + 7, "uint"),
                                 ("Vel", VEL, "float3"), ("Rhop", RHOP, "float"),
                                 ("Type", [3, 3, 0, 0], "uchar")])
    return path


def test_a_partvtk_file_reads_back_exactly(tmp_path):
    points, data = read_legacy_vtk(_partvtk(tmp_path / "PartFluid_0000.vtk"))
    # Every value is exact in float32, the precision PartVTK writes.
    np.testing.assert_array_equal(points, POS)
    assert points.dtype == np.float64
    np.testing.assert_array_equal(data["Idp"], np.arange(N) + 7)
    assert data["Idp"].dtype == np.int64 and data["Idp"].shape == (N,)
    np.testing.assert_array_equal(data["Vel"], VEL)
    np.testing.assert_array_equal(data["Rhop"], RHOP)
    np.testing.assert_array_equal(data["Type"], [3, 3, 0, 0])
    assert sorted(data) == ["Idp", "Rhop", "Type", "Vel"]


def test_the_fixture_files_hold_their_lattice():
    points, data = read_legacy_vtk(DATA / "dualsphysics_3d" / "PartBound_0000.vtk")
    assert points.shape[1] == 3 and points.shape[0] == data["Idp"].size
    np.testing.assert_array_equal(data["Type"], 0)  # fixed boundary, at rest
    np.testing.assert_array_equal(data["Vel"], 0.0)
    assert np.unique(data["Idp"]).size == data["Idp"].size


def _hand_file(path, body):
    path.write_bytes(b"# vtk DataFile Version 3.0\ntitle\nBINARY\nDATASET POLYDATA\n" + body)
    return path


def _points(n=2, vtk_type=b"double", dtype=">f8"):
    xyz = np.arange(3 * n, dtype=np.float64).reshape(n, 3)
    return xyz, b"POINTS %d " % n + vtk_type + b"\n" + xyz.astype(dtype).tobytes() + b"\n"


def test_scalars_without_lookup_table_vectors_and_a_trailing_cell_section(tmp_path):
    xyz, points = _points()
    body = (points + b"POINT_DATA 2\nSCALARS p double\n" + np.array([1.5, -2.0], ">f8").tobytes()
            + b"\nVECTORS v float\n" + np.arange(6, dtype=">f4").tobytes()
            + b"\nSCALARS c int 2\nLOOKUP_TABLE default\n" + np.array([1, 2, 3, 4], ">i4").tobytes()
            + b"\nCELL_DATA 2\nanything after here is not read")
    got, data = read_legacy_vtk(_hand_file(tmp_path / "hand.vtk", body))
    np.testing.assert_array_equal(got, xyz)
    np.testing.assert_array_equal(data["p"], [1.5, -2.0])
    np.testing.assert_array_equal(data["v"], np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(data["c"], [[1, 2], [3, 4]])


@pytest.mark.parametrize(("body", "message"), [
    (_points()[1][:40], r"truncated: POINTS needs 48 bytes at byte \d+, the file ends at"),
    (_points()[1] + b"POINT_DATA 3\n", r"POINT_DATA 3 != POINTS 2"),
    (_points(vtk_type=b"quad")[1], r"unsupported VTK data type 'quad' in POINTS"),
    (_points()[1] + b"POINT_DATA 2\nFIELD FieldData 2\nrho 1 2 double\n"
     + np.zeros(2, ">f8").tobytes(), r"truncated in FIELD FieldData"),
    (_points()[1] + b"POINT_DATA 2\nSCALARS rho double\n" + b"\0" * 10,
     r"truncated: SCALARS rho needs 16 bytes"),
    (_points()[1] + b"STRANGE 2\n", r"unexpected VTK section 'STRANGE 2'"),
    (b"POINT_DATA 0\n", r"no POINTS section"),
])
def test_a_damaged_file_is_refused_naming_it_and_the_section(tmp_path, body, message):
    path = _hand_file(tmp_path / "PartFluid_0003.vtk", body)
    with pytest.raises(HistoryFormatError, match=r"PartFluid_0003\.vtk: " + message):
        read_legacy_vtk(path)


def test_what_is_not_binary_legacy_vtk_is_refused(tmp_path):
    ascii_vtk = tmp_path / "ascii.vtk"
    ascii_vtk.write_bytes(b"# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\n")
    with pytest.raises(HistoryFormatError, match=r"ascii\.vtk: ASCII encoding; only BINARY"):
        read_legacy_vtk(ascii_vtk)
    xml = tmp_path / "xml.vtk"
    xml.write_bytes(b'<?xml version="1.0"?>\n<VTKFile type="PolyData"/>\n')
    with pytest.raises(HistoryFormatError, match=r"xml\.vtk: not a legacy VTK file"):
        read_legacy_vtk(xml)
    no_dataset = tmp_path / "nodataset.vtk"
    no_dataset.write_bytes(b"# vtk DataFile Version 3.0\nt\nBINARY\nPOINTS 1 float\n")
    with pytest.raises(HistoryFormatError, match="expected a DATASET line, got 'POINTS 1"):
        read_legacy_vtk(no_dataset)


@pytest.mark.parametrize(("body", "message"), [
    (b"POINT_DATA 2\nSCALARS p double\n" + np.zeros(2, ">f8").tobytes() + b"\n",
     r"SCALARS p before POINTS; expected the POINTS section first \(it gives the number of "
     r"points\)"),
    (b"POINT_DATA 2\nVECTORS v double\n" + np.zeros(6, ">f8").tobytes() + b"\n",
     r"VECTORS v before POINTS; expected the POINTS section first"),
    (b"POINTS two float\n",
     r"'POINTS two float': expected a count \(a whole number >= 0\) as word 2, found 'two'"),
    (b"POINTS 2\n", r"'POINTS 2': expected a data type as word 3"),
    (_points()[1] + b"POINT_DATA 2\nSCALARS p double many\n",
     r"'SCALARS p double many': expected a count \(a whole number >= 0\) as word 4"),
    (_points()[1] + b"POINT_DATA 2\nFIELD FieldData 1\nrho 1 two double\n",
     r"'rho 1 two double': expected a count \(a whole number >= 0\) as word 3, found 'two'"),
    (_points()[1] + b"POINT_DATA 2\nFIELD FieldData 1\nrho 1 2\n",
     r"'rho 1 2': expected a data type as word 4"),
    (_points()[1] + b"VERTICES 2\n", r"'VERTICES 2': expected a count .* word 3, found nothing"),
    (_points()[1] + b"POINT_DATA 2\nSCALARS\n", r"'SCALARS': expected a name as word 2"),
], ids=["scalars-before-points", "vectors-before-points", "count-not-a-number",
        "no-data-type", "components-not-a-number", "field-count-not-a-number",
        "field-no-data-type", "cells-no-size", "scalars-no-name"])
def test_a_malformed_section_is_refused_naming_the_file(tmp_path, body, message):
    path = _hand_file(tmp_path / "PartFluid_0004.vtk", body)
    with pytest.raises(HistoryFormatError, match=r"PartFluid_0004\.vtk: " + message):
        read_legacy_vtk(path)
