"""The generic VTK XML reader (flowstruct.io.readers.vtk_xml): the field-name map, series
without a .pvd, particles aligned by id, and its refusals. The parser of one file and its
encodings (flowstruct.io.readers.vtk_xml_file) is tested in test_vtk_xml_file.py.
"""

import meshio
import numpy as np
import pytest

from flowstruct import HistoryFormatError, open_history
from flowstruct.io.readers.vtk_xml import open_vtk_xml

RNG = np.random.default_rng(7)
N = 12
POINTS = RNG.random((N, 3))
VEL = RNG.random((N, 3))
RHO = 1000.0 + RNG.random(N)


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
