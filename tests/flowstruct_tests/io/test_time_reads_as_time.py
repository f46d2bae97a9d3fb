"""Time reads as time everywhere: plain ``xr.open_dataset`` on every file the package
writes shows simulated seconds as floats, never 1970 dates (data_schema.md, "Time"); the
history stays CF-1.11 compliant (tests/solver_tests/test_cf_compliance.py)."""

import numpy as np
import pytest
import xarray as xr

import flowstruct
from flowstruct.batch.analyse import analyse_history
import solver


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("time")
    history = folder / "db.nc"
    solver.run(solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.04,
                                 output_interval=0.02), history, progress=False)
    written = analyse_history(history, folder / "analysis", figures=False)
    structures = flowstruct.write_structures(history, folder / "structures.nc",
                                             figure=False, progress=False)
    return {"history": history, "classes": written["classes"],
            "structures": structures["structures"]}


@pytest.mark.parametrize("name", ["history", "classes", "structures"])
def test_plain_xarray_shows_seconds(outputs, name):
    with xr.open_dataset(outputs[name]) as ds:
        time = ds["time"]
        assert time.dtype == np.float64, f"{name}: time decoded as {time.dtype}"
        np.testing.assert_allclose(np.unique(time.values[np.isfinite(time.values)]),
                                   [0.0, 0.02, 0.04], atol=1e-12)
        assert time.attrs.get("units") == "s"


def test_a_history_of_the_earlier_units_still_opens(outputs, tmp_path):
    import shutil

    import netCDF4

    old = tmp_path / "old.nc"
    shutil.copy(outputs["history"], old)
    with netCDF4.Dataset(old, "a") as nc:
        nc["time"].units = "seconds since 1970-01-01 00:00:00"
        nc["time"].standard_name = "time"
    ds = flowstruct.open_history(old)
    np.testing.assert_allclose(ds["time"].values, [0.0, 0.02, 0.04], atol=1e-12)
