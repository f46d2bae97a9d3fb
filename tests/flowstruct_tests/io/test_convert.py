"""flowstruct convert: any reader's output as a CF-1.11 history with the solver's layout."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from flowstruct import open_history, open_pysph
from flowstruct.cli import main
from flowstruct.io.convert import convert
from solver.core import schema

DATA = Path(__file__).resolve().parents[2] / "data"
CHECKER = Path(sys.executable).parent / "compliance-checker"
DSPH_2D = {"kernel": "wendland_c2", "spacing": 0.05, "coefh": 1.0, "time_out": 0.1,
           "rho0": 1000.0}


def _same(a, b):
    for name in ("time", "particle", "position", "velocity", "density", "pressure", "mass",
                 "kind"):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


@pytest.fixture(scope="module")
def pysph_history(tmp_path_factory):
    return convert(DATA / "pysph_dam_break_3d", tmp_path_factory.mktemp("c") / "db3.nc")


def test_converted_pysph_run_reads_back_exactly_with_its_parameters(pysph_history):
    source = open_pysph(str(DATA / "pysph_dam_break_3d" / "*.hdf5"))
    ds = open_history(pysph_history)
    _same(ds, source)  # float64 throughout: every value as read from PySPH's files
    assert ds.attrs["input_format"] == "history"
    for key in ("kernel", "smoothing_length", "spacing", "pysph_kernel"):
        assert ds.attrs[key] == source.attrs[key], key
    assert (ds.attrs["code"], ds.attrs["scene"]) == ("PySPH", "dam_break_3d")
    assert "converted" in ds.attrs["source"] and "rho0" in ds.attrs["unknown_parameters"]
    assert np.isnan(ds.attrs["rho0"])  # PySPH's files do not record it: NaN, and listed
    # The domain is the particles' extent over all frames.
    position = source["position"].values
    np.testing.assert_array_equal(ds.attrs["domain_lower"], np.nanmin(position, axis=(0, 1)))
    np.testing.assert_array_equal(ds.attrs["domain_upper"], np.nanmax(position, axis=(0, 1)))


def test_converted_file_has_the_solver_layout(pysph_history):
    # Walls (PySPH's fixed boundary and obstacle arrays) once, chunked by frame, zlib.
    with netCDF4.Dataset(pysph_history) as nc:
        nc.set_auto_mask(False)
        assert list(nc.getncattr("static_kinds").ravel()) == list(schema.STATIC_KINDS)
        wall = np.flatnonzero(nc["kind"][:] == schema.KIND_BOUNDARY)
        assert np.isnan(nc["x"][1, wall]).all() and np.isfinite(nc["x"][0, wall]).all()
        assert nc["x"].chunking()[0] == 1
        assert nc["x"].filters()["zlib"] and nc["x"].filters()["fletcher32"]
        assert nc.getncattr("Conventions") == "CF-1.11"


@pytest.mark.skipif(importlib.util.find_spec("compliance_checker") is None
                    or not CHECKER.exists(), reason="compliance-checker is not installed")
def test_converted_history_passes_the_cf_checker(pysph_history, tmp_path):
    # As tests/solver_tests/test_cf_compliance.py runs it on the solver's histories.
    report = tmp_path / "report.json"
    result = subprocess.run([str(CHECKER), "-t", "cf:1.11", "-f", "json_new", "-o",
                             str(report), str(pysph_history)], capture_output=True, text=True,
                            check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    (entry,) = json.loads(report.read_text()).values()
    cf = entry["cf:1.11"]
    assert (cf["high_count"], cf["medium_count"], cf["low_count"]) == (0, 0, 0)
    assert cf["scored_points"] == cf["possible_points"]


def test_moving_walls_are_stored_in_every_frame(tmp_path):
    # The 2D DualSPHysics fixture's boundary ring moves (Type 1, it carries the flow):
    # walls cannot be stored once, so every particle is in every frame.
    source = open_history(DATA / "dualsphysics_2d", **DSPH_2D)
    wall = source["kind"].values == schema.KIND_BOUNDARY
    moved = source["position"].values[1, wall] != source["position"].values[0, wall]
    assert moved.any()
    out = convert(DATA / "dualsphysics_2d", tmp_path / "d2.nc", **DSPH_2D)
    _same(open_history(out), source)
    with netCDF4.Dataset(out) as nc:
        assert "static_kinds" not in nc.ncattrs()
        assert (nc.getncattr("code"), float(nc.getncattr("rho0"))) == ("DualSPHysics", 1000.0)


def test_cli_convert_refuses_an_existing_out_and_takes_reader_options(tmp_path, capsys):
    out = tmp_path / "d2.nc"
    options = [f"--reader-option={k}={v}" for k, v in DSPH_2D.items()]
    assert main(["convert", str(DATA / "dualsphysics_2d" / "*.csv"), "--out", str(out),
                 *options]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("input ") and "DualSPHysics run, 2 frames, 400 particles" in printed
    before = out.read_bytes()
    assert main(["convert", str(DATA / "dualsphysics_2d"), "--out", str(out), *options]) == 2
    assert "exists" in capsys.readouterr().err and out.read_bytes() == before
    assert main(["convert", str(DATA / "dualsphysics_2d"), "--out", str(out), *options,
                 "--overwrite"]) == 0


def test_a_declared_domain_is_kept(tmp_path):
    # A source that declares its domain (a periodic box) keeps it; others get the extent.
    from flowstruct import from_arrays, write_history

    rng = np.random.default_rng(3)
    position = rng.random((2, 20, 2))
    ds = from_arrays(position, np.zeros_like(position), 0.01, np.full((2, 20), 1000.0), 0.1,
                     domain_lower=[-1.0, -1.0], domain_upper=[2.0, 2.0], periodic=[1, 1])
    back = open_history(write_history(ds, tmp_path / "box.nc"))
    np.testing.assert_array_equal(back.attrs["domain_lower"], [-1.0, -1.0])
    np.testing.assert_array_equal(back.attrs["periodic"], [1, 1])
    _same(back, ds)
