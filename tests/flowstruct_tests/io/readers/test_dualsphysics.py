"""flowstruct.open_dualsphysics (flowstruct.io.readers.dualsphysics) on PartVTK's legacy VTK
and CSV output.

Fixtures: tests/data/dualsphysics_3d/ (PartVTK -savevtk, two sets), dualsphysics_2d/ (PartVTK
-savecsv, x-z plane): analytic fields written in DualSPHysics' documented layout by
tests/data/make_dualsphysics_fixture.py (which cites the DualSPHysics sources). Moved here
from test_readers.py (issue 28: one test file per module).
"""

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import flowstruct
from flowstruct import HistoryFormatError
from flowstruct.io import readers
from flowstruct.io.readers import IncompleteOutputError, open_dualsphysics

DATA = Path(__file__).resolve().parents[3] / "data"
sys.path.insert(0, str(DATA))
import make_dualsphysics_fixture as dsph_fixture  # noqa: E402

DSPH_3D = DATA / "dualsphysics_3d"
DSPH_2D = DATA / "dualsphysics_2d"


def open_dsph_3d(**kw):
    args = {"kernel": "Wendland", "spacing": 0.1, "coefh": 0.7, "time_out": 0.05}
    args.update(kw)
    return open_dualsphysics([DSPH_3D / "PartFluid_*.vtk", DSPH_3D / "PartBound_*.vtk"], **args)


def open_dsph_2d(**kw):
    args = {"kernel": "wendland_c2", "spacing": 0.05, "smoothing_length": 1.3 * 0.05,
                "time_out": 0.1, "rho0": 1000.0}
    args.update(kw)
    return open_dualsphysics(str(DSPH_2D / "PartAll_*.csv"), **args)


def copy_dir(src, tmp_path):
    dest = tmp_path / src.name
    shutil.copytree(src, dest)
    return dest


# -- DualSPHysics -------------------------------------------------------------------------------


def test_dualsphysics_vtk_matches_the_analytic_fixture():
    ds = open_dsph_3d().load()
    assert ds.sizes == {"time": 3, "particle": 1392, "space": 3}
    np.testing.assert_allclose(ds.time, [0.0, 0.05, 0.1], atol=1e-15)
    fluid = ds.where(ds.kind == 0, drop=True)
    assert fluid.sizes["particle"] == 1000 and int((ds.kind == 1).sum()) == 392
    # Part 0: the lattice, velocity the Taylor-Green field there; stored as float32 by
    # PartVTK's VTK writer, so compared to float32 resolution (1e-7 relative, and
    # 1e-7 m absolute for positions up to 1 m).
    axis = (np.arange(10) + 0.5) * 0.1
    lattice = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_allclose(fluid.position.isel(time=0), lattice, atol=1e-7)
    for k in range(3):
        x = fluid.position.isel(time=k).values
        np.testing.assert_allclose(fluid.velocity.isel(time=k),
                                   dsph_fixture.taylor_green_3d(x), atol=1e-6)
    np.testing.assert_allclose(ds.mass, 1000 * 0.1**3, rtol=1e-6)
    assert ds.attrs["smoothing_length"] == pytest.approx(0.7 * np.sqrt(3) * 0.1)
    assert ds.attrs["kernel"] == "wendland_c2"
    assert np.all(np.isfinite(ds.pressure))


def test_dualsphysics_csv_2d_maps_xz_and_gives_the_exact_gradient():
    ds = open_dsph_2d()
    assert ds.attrs["dimension"] == 2 and list(ds.space.values) == ["x", "y"]
    np.testing.assert_allclose(ds.mass, 1000 * 0.05**2)  # rho0 dp^2: no Mass column
    # The field is linear, u = a x + b z, w = c x - a z in DualSPHysics' (x, z) plane, and
    # every particle (the moving boundary too) carries it, so the corrected VGT is exact
    # up to the 8 significant digits of the CSV's velocities (tolerance 1e-5 s-1).
    a, b, c = (dsph_fixture.LINEAR_2D[k] for k in "abc")
    A = flowstruct.velocity_gradient(ds, method="corrected").compute()
    valid = A.where(A.vgt_valid)
    assert int(A.vgt_valid.sum()) == 2 * 256  # every fluid particle, both parts
    np.testing.assert_allclose(valid.max("particle"), valid.min("particle"), atol=1e-5)
    np.testing.assert_allclose(valid.isel(time=1).mean("particle"), [[a, b], [c, -a]],
                               atol=1e-5)


def test_dualsphysics_reads_nothing_but_the_first_part_until_computed(monkeypatch):
    calls = []
    original = readers.dualsphysics._read_dsph_frame_task

    def counting(args):
        calls.append(args[0])
        return original(args)

    monkeypatch.setattr(readers.dualsphysics, "_read_dsph_frame_task", counting)
    ds = open_dsph_3d()
    assert calls == []
    ds.density.isel(time=2).load()
    assert len(calls) == 1 and all("_0002.vtk" in p for p in calls[0])


def test_dualsphysics_missing_part_and_truncation_are_reported(tmp_path):
    d = copy_dir(DSPH_3D, tmp_path)
    (d / "PartBound_0001.vtk").unlink()
    with pytest.raises(IncompleteOutputError, match=r"PartBound_\*: part\(s\) \[1\] missing"):
        open_dualsphysics([d / "PartFluid_*.vtk", d / "PartBound_*.vtk"], kernel="wendland_c2",
                          spacing=0.1, coefh=0.7, time_out=0.05)
    with pytest.warns(UserWarning, match="PartBound"):
        ds = open_dualsphysics([d / "PartFluid_*.vtk", d / "PartBound_*.vtk"],
                               kernel="wendland_c2", spacing=0.1, coefh=0.7, time_out=0.05,
                               allow_partial=True)
    np.testing.assert_allclose(ds.time, [0.0, 0.1])
    # A truncated file: reported (with its name) when that frame is read.
    last = d / "PartFluid_0002.vtk"
    last.write_bytes(last.read_bytes()[:5000])
    ds = open_dualsphysics([d / "PartFluid_*.vtk"], kernel="wendland_c2", spacing=0.1,
                           coefh=0.7, time_out=0.05)
    with pytest.raises(HistoryFormatError, match=r"PartFluid_0002\.vtk: truncated"):
        ds.position.isel(time=2).load()
    # A truncated CSV line likewise.
    c = copy_dir(DSPH_2D, tmp_path)
    part = c / "PartAll_0001.csv"
    part.write_text(part.read_text()[:-60])
    ds = open_dualsphysics(str(c / "PartAll_*.csv"), kernel="wendland_c2", spacing=0.05,
                           smoothing_length=0.065, time_out=0.1, rho0=1000.0)
    with pytest.raises(HistoryFormatError, match=r"PartAll_0001\.csv: .*truncated or damaged"):
        ds.load()


def test_dualsphysics_needs_the_run_constants():
    with pytest.raises(ValueError, match="hold no time"):
        open_dsph_3d(time_out=None)
    with pytest.raises(ValueError, match="smoothing_length= .* or coefh="):
        open_dsph_3d(coefh=None)
    with pytest.raises(ValueError, match="no Mass"):
        open_dsph_2d(rho0=None)
    with pytest.raises(ValueError, match="kernel='Gaussian'"):
        open_dsph_3d(kernel="Gaussian")


def test_dualsphysics_refuses_other_files(tmp_path):
    bad = tmp_path / "PartFluid_0000.vtk"
    bad.write_text("# vtk DataFile Version 3.0\nvtk output\nASCII\nDATASET POLYDATA\n")
    with pytest.raises(HistoryFormatError, match=r"PartFluid_0000\.vtk: ASCII encoding"):
        open_dualsphysics(str(bad), kernel="wendland_c2", spacing=0.1, coefh=1, time_out=1)
    csv = tmp_path / "Other_0000.csv"
    csv.write_text("a;b;c\n1;2;3\n")
    with pytest.raises(HistoryFormatError, match=r"Other_0000\.csv: no header line"):
        open_dualsphysics(str(csv), kernel="wendland_c2", spacing=0.1, coefh=1, time_out=1)


# -- a tiny CSV written here in PartVTK's -savecsv layout (JOutputCsv::SaveCsv) -------------

CSV_HEADER = ("Pos.x [m];Pos.y [m];Pos.z [m];Idp;Vel.x [m/s];Vel.y [m/s];Vel.z [m/s];"
              "Rhop [kg/m^3];Type;\n")


def _tiny_csv(folder, parts=2, header=CSV_HEADER):
    """Parts of 3 fluid particles (Type 3) and 1 fixed boundary particle (Type 0) in the
    x-z plane, rows in a different order in each part (DualSPHysics' cell order)."""
    folder.mkdir(exist_ok=True)
    for k in range(parts):
        rows = [(0.1 + k, 0.0, 0.5, 12, 1.0, 0.0, -0.5 * k, 1000.5, 3),
                (0.2, 0.0, 0.25, 10, 2.0, 0.0, 0.0, 999.0, 3),
                (0.3, 0.0, 0.75 - k, 11, 0.0, 0.0, 3.0, 1001.0, 3),
                (0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 1000.0, 0)]
        rows = rows[k:] + rows[:k]
        text = "".join(";".join(repr(v) for v in row) + ";\n" for row in rows)
        (folder / f"PartAll_{k:04d}.csv").write_text(header + text)
    return str(folder / "PartAll_*.csv")


def test_a_tiny_hand_made_csv_reads_back_exactly_by_idp(tmp_path):
    ds = open_dualsphysics(_tiny_csv(tmp_path / "run"), kernel="wendland", spacing=0.1,
                           coefh=1.0, time_out=0.2, rho0=1000.0).load()
    assert dict(ds.sizes) == {"time": 2, "particle": 4, "space": 2}
    np.testing.assert_array_equal(ds.time, [0.0, 0.2])
    assert sorted(ds.particle.values.tolist()) == [0, 10, 11, 12]
    by_id = ds.sortby("particle")
    np.testing.assert_array_equal(by_id.kind, [1, 0, 0, 0])  # Type 0: boundary
    # x-z plane: the Dataset's y is DualSPHysics' z.
    np.testing.assert_array_equal(by_id.position[1], [[0.0, 0.0], [0.2, 0.25], [0.3, -0.25],
                                                      [1.1, 0.5]])
    np.testing.assert_array_equal(by_id.velocity[1], [[0.0, 0.0], [2.0, 0.0], [0.0, 3.0],
                                                      [1.0, -0.5]])
    np.testing.assert_array_equal(by_id.density[0], [1000.0, 999.0, 1001.0, 1000.5])


def test_a_csv_without_a_needed_column_names_the_file_and_the_variable(tmp_path):
    pattern = _tiny_csv(tmp_path / "run", parts=1, header=CSV_HEADER.replace("Idp;", "Id;"))
    with pytest.raises(HistoryFormatError,
                       match=r"PartAll_0000\.csv: missing variable\(s\) \['idp'\]"):
        open_dualsphysics(pattern, kernel="wendland", spacing=0.1, coefh=1.0, time_out=0.2,
                          rho0=1000.0)
