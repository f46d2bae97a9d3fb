"""One flow read three ways gives the same classes and Q-R PDF (issue 25).

PySPH's 3D dam break (tests/data/pysph_dam_break_3d: 3 frames, 3,291 particles) is
analysed (``flowstruct analyse``) as PySPH's files, as the history ``flowstruct convert``
writes from them, and as that history exported to VTU (``flowstruct export-vtk``) and read
back with the generic VTK XML reader. Every reader gives float64 values as stored, and
the VTU files store float64 positions and fields, so the three analyses see the same
numbers: the invariants, classes and PDF must agree exactly (no tolerance is needed; one
would hide a particle out of order or a field mapped to the wrong array).
"""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from flowstruct.cli import main

DATA = Path(__file__).resolve().parents[3] / "data"
RUN = DATA / "pysph_dam_break_3d"


@pytest.fixture(scope="module")
def analyses(tmp_path_factory):
    """{way: (classes Dataset, Q-R PDF Dataset)} for the three ways."""
    tmp = tmp_path_factory.mktemp("agree")
    history = tmp / "dam_break_3d.nc"
    assert main(["convert", str(RUN), "--out", str(history)]) == 0
    # The walls in every frame: their file written once holds frame 0's density only.
    assert main(["export-vtk", str(history), "--out", str(tmp / "vtk"), "--no-progress",
                 "--walls-in-frames",
                 "--only-fields", "velocity,density,pressure,mass,kind,particle"]) == 0
    pvd = tmp / "vtk" / "dam_break_3d.pvd"
    ways = {"pysph": [str(RUN)], "history": [str(history)],
            "vtu": [str(pvd), "--reader-option", "kernel=wendland_c2",
                    "--reader-option", "smoothing_length=0.13"]}
    out = {}
    for way, args in ways.items():
        folder = tmp / way
        assert main(["analyse", *args, "--out-dir", str(folder), "--no-figures"]) == 0
        stem = Path(args[0]).stem
        out[way] = (xr.load_dataset(folder / f"{stem}_classes.nc"),
                    xr.load_dataset(folder / f"{stem}_qr_pdf.nc"))
    return out


@pytest.mark.parametrize("way", ["history", "vtu"])
def test_same_classes_and_qr_pdf(analyses, way):
    classes, pdf = analyses[way]
    ref_classes, ref_pdf = analyses["pysph"]
    assert int(np.isfinite(ref_classes["Q"]).sum()) > 1000  # a real comparison
    for name in ("P", "Q", "R", "Delta", "flow_class"):
        np.testing.assert_array_equal(classes[name].values, ref_classes[name].values,
                                      err_msg=name)
    np.testing.assert_array_equal(classes["particle"].values, ref_classes["particle"].values)
    for name in pdf.data_vars:
        np.testing.assert_array_equal(pdf[name].values, ref_pdf[name].values, err_msg=name)


def test_pdf_of_pysph_files_is_the_pdf_of_their_history(tmp_path, capsys):
    # flowstruct pdf reads histories frame by frame with netCDF (on dask workers too):
    # PySPH's files are converted beside --out first, and that folder is removed after.
    history = tmp_path / "h.nc"
    assert main(["convert", str(RUN), "--out", str(history)]) == 0
    for name, source in (("a.nc", RUN), ("b.nc", history)):
        assert main(["pdf", str(source), "--out", str(tmp_path / name), "--no-progress",
                     "--eps-A", "0.5"]) == 0
    a, b = xr.load_dataset(tmp_path / "a.nc"), xr.load_dataset(tmp_path / "b.nc")
    assert int(a["count"].sum()) > 1000
    for name in ("qr_counts", "count", "Q_var", "R_var"):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.nc", "b.nc", "h.nc"]
