"""The readers package (flowstruct.io.readers): its public names, and the whole analysis
chain on a PySPH run and a DualSPHysics run, nothing specific to the source beyond the reader.

Each reader's own tests are in its file: test_pysph.py, test_pysph_domain.py,
test_dualsphysics.py, test_dualsphysics_bi4.py, test_legacy_vtk.py, test_vtk_xml.py,
test_vtk_xml_file.py, test_bi4.py (fixtures: tests/data/README.md).
"""

import os
from pathlib import Path

import numpy as np
import pytest

import flowstruct
from flowstruct import HistoryFormatError
from flowstruct.io import readers
from flowstruct.io.readers import open_dualsphysics, open_pysph

DATA = Path(__file__).resolve().parents[3] / "data"

PYSPH_2D = DATA / "pysph_dam_break_2d"
PYSPH_3D = DATA / "pysph_dam_break_3d"
DSPH_3D = DATA / "dualsphysics_3d"


def open_dsph_3d(**kw):
    args = {"kernel": "Wendland", "spacing": 0.1, "coefh": 0.7, "time_out": 0.05}
    args.update(kw)
    return open_dualsphysics([DSPH_3D / "PartFluid_*.vtk", DSPH_3D / "PartBound_*.vtk"], **args)


# -- the whole chain, nothing specific to the source beyond the reader --------------------


def chain(ds):
    A = flowstruct.velocity_gradient(ds, method="corrected")
    An = flowstruct.normalise_vgt(flowstruct.smooth_vgt(A, ds, eps_A=0.5))
    inv = flowstruct.invariants(An)
    return inv, flowstruct.classify_flow(inv)


@pytest.mark.parametrize("source", ["pysph_3d", "dualsphysics_3d"])
def test_chain_to_the_qr_pdf(source):
    ds = open_pysph(str(PYSPH_3D / "*.hdf5")) if source == "pysph_3d" else open_dsph_3d()
    inv, classes = chain(ds)
    classes = classes.compute()
    fluid = (ds.kind == 0).values
    # Every fluid particle of the moving frames is classified; the rest are undefined (-1).
    assert np.all(classes.values[:, ~fluid] == -1)
    moving = classes.isel(time=slice(1, None)).values[:, fluid]
    assert np.mean(moving >= 0) > 0.9
    assert {1, 2} <= set(np.unique(moving).tolist())  # rotation and strain both present
    pdf = flowstruct.qr_pdf(inv, dims=("time", "particle")).compute()
    dq = np.diff(pdf.attrs["Q_edges"])[:, None]
    dr = np.diff(pdf.attrs["R_edges"])[None, :]
    # A density over the normalised (Q, R) plane: it integrates to the fraction of samples
    # inside the bins (<= 1, and most of them for a normalised VGT).
    total = float((pdf.values * dq * dr).sum())
    assert 0.5 < total <= 1.0 + 1e-9


def test_chain_2d_pysph():
    ds = open_pysph(str(PYSPH_2D / "*.hdf5"))
    inv, classes = chain(ds)
    classes = classes.compute()
    fluid = (ds.kind == 0).values
    assert np.all(classes.values[:, ~fluid] == -1)
    assert np.mean(classes.values[1:, fluid] >= 0) > 0.9
    assert np.isfinite(inv.Q.values[1:, fluid]).mean() > 0.9
    assert os.path.exists(PYSPH_2D / "dam_break_2d.log")


def test_public_names_of_the_readers_package():
    from flowstruct.io.readers import (  # noqa: F401  (importable from the package)
        DSPH_TYPE_FLUID,
        PYSPH_DEFAULT_KERNEL,
        PYSPH_KERNELS,
        PickleRequiredError,
        read_legacy_vtk,
    )

    for name in readers.__all__:
        assert getattr(readers, name) is not None
    for name in ("open_pysph", "open_dualsphysics", "IncompleteOutputError"):
        assert getattr(flowstruct, name) is getattr(readers, name)
    assert issubclass(readers.PickleRequiredError, HistoryFormatError)
    points, point_data = read_legacy_vtk(DSPH_3D / "PartFluid_0000.vtk")
    assert points.shape[1] == 3
    assert {"idp", "vel", "type"} <= {name.lower() for name in point_data}
