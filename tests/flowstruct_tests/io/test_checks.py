"""Value checks of open_history (lazy and eager), the commands' shared checks, one-line
errors and exit codes, outputs never written over inputs, contained and escaped names."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from test_fuzz_histories import (
    N,
    read_description,
    run_cli,
    write_description,
    write_solver_history,
)

import flowstruct
from flowstruct import HistoryFormatError, open_history
from flowstruct.batch.reduce import write_netcdf
from flowstruct.cli import main
from flowstruct.export.vtk import export_vtk, write_xdmf
from solver.core import schema


@pytest.fixture
def history(tmp_path):
    return write_solver_history(tmp_path / "base.nc")


def _mutant(history, path, name, frame, value, fletcher32=False):
    desc = read_description(history)
    desc["vars"][name]["data"][frame, 7] = value
    return write_description(desc, path, fletcher32=fletcher32)


def test_a_middle_frame_is_checked_when_read_lazily(history, tmp_path):
    path = _mutant(history, tmp_path / "mid.nc", "x", 1, 1.3e308)
    ds = open_history(path, chunks={"time": 1})  # first and last frames are fine
    try:
        ds.position.isel(time=0).load()
        with pytest.raises(HistoryFormatError, match=r"variable 'x', frame 1: value 1\.3e\+308"):
            ds.position.isel(time=1).load()
    finally:
        ds.close()
    with pytest.raises(HistoryFormatError, match="frame 1"):
        open_history(path)  # eager: every frame at open


def test_a_checksum_mismatch_names_file_variable_and_frame(history, tmp_path):
    marker = 0.123456789012345
    path = _mutant(history, tmp_path / "f32.nc", "vx", 1, marker, fletcher32=True)
    data = bytearray(path.read_bytes())
    data[data.find(np.float64(marker).tobytes()) + 3] ^= 0x11
    path.write_bytes(bytes(data))
    ds = open_history(path, chunks={"time": 1})
    try:
        with pytest.raises(HistoryFormatError, match=r"f32\.nc: variable 'vx', frames 1 to 1: "
                                                     "cannot be read .*fletcher32"):
            ds.velocity.isel(time=1).load()
    finally:
        ds.close()


def test_tracers_may_have_zero_mass_and_walls_may_not(tmp_path):
    kind = np.zeros(N, np.int8)
    kind[:3] = schema.KIND_TRACER
    path = write_solver_history(tmp_path / "tracers.nc", kind=kind)
    desc = read_description(path)
    desc["vars"]["mass"]["data"][:3] = 0.0
    assert open_history(write_description(desc, tmp_path / "ok.nc")).sizes["particle"] == N
    desc["vars"]["kind"]["data"][:3] = schema.KIND_BOUNDARY
    with pytest.raises(HistoryFormatError, match=r"'mass': particle 0 has mass 0\.0"):
        open_history(write_description(desc, tmp_path / "bad.nc"))


@pytest.mark.parametrize("command", ["analyse", "pdf"])
def test_no_usable_data_is_an_error_not_nan(tmp_path, capsys, command):
    # Tracers alone open (the Lagrangian tools use them) but give no VGT: walls alone are
    # refused at open (test_fuzz_histories' "walls-only").
    path = write_solver_history(tmp_path / "tracers.nc", kind=np.full(N, 2, np.int8))
    status, lines = run_cli(command, path, tmp_path / "out", capsys)
    assert status == 2
    assert lines == [(f"error: {path}: no usable data: no fluid particle has a valid velocity "
                      "gradient in any frame (no fluid, or too few neighbours)")]
    assert not list((tmp_path / "out").glob("*.nc"))


@pytest.mark.parametrize("args,expected", [
    (["pdf", "H", "--out", "P", "--iterations", "-1"],
     "--iterations -1: expected an integer from 0 to"),
    (["pdf", "H", "--out", "P", "--eps-A", "nan"], "eps_A must be finite and >= 0"),
    (["analyse", "H", "--out-dir", "D", "--eps-A", "-1"], "eps_A must be finite and >= 0"),
    (["export-vtk", "H", "--out", "D", "--eps-A", "inf"], "eps_A must be finite and >= 0"),
    (["analyse", "H", "--out-dir", "D", "--frame", "99"], "frame 99 out of range"),
    (["pdf", "H", "--out", "H"], "refusing to write over an input"),
])
def test_bad_options_are_one_line(history, tmp_path, capsys, args, expected):
    names = {"H": str(history), "P": str(tmp_path / "p.nc"), "D": str(tmp_path / "d")}
    capsys.readouterr()
    assert main([names.get(a, a) for a in args]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0]


def test_outputs_that_resolve_to_an_input_are_refused(history, tmp_path, capsys):
    before = history.read_bytes()
    link = tmp_path / "link.nc"
    os.symlink(history, link)
    assert main(["pdf", str(history), "--out", str(link), "--no-progress"]) == 2
    pvd_named = tmp_path / "base.pvd"  # a history named like export-vtk's .pvd
    os.replace(history, pvd_named)
    assert main(["export-vtk", str(pvd_named), "--out", str(tmp_path), "--no-progress"]) == 2
    xdmf_named = tmp_path / "h.xdmf"
    os.replace(pvd_named, xdmf_named)
    assert main(["export-vtk", str(xdmf_named), "--out", str(tmp_path / "v"), "--xdmf"]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all("refusing to write over an input" in e for e in errors)
    assert xdmf_named.read_bytes() == before


def test_export_stem_stays_inside_the_folder(tmp_path):
    ds = flowstruct.from_arrays(np.random.default_rng(0).random((8, 2)), np.zeros((8, 2)),
                                1.0, np.full(8, 1000.0), 0.3)
    out = tmp_path / "deep" / "out"
    pvd = export_vtk(ds, out, fields="density", stem="../../x", progress=False)
    assert pvd.parent == out.resolve()
    assert sorted(p.parent for p in tmp_path.rglob("*") if p.is_file()) == [out.resolve()] * 2


def test_export_checks_the_kernel_and_h_like_analyse(tmp_path):
    ds = flowstruct.from_arrays(np.random.default_rng(0).random((8, 2)), np.zeros((8, 2)),
                                1.0, np.full(8, 1000.0), 0.3, kernel="quintic")
    with pytest.raises(HistoryFormatError, match="'kernel' is 'quintic'"):
        export_vtk(ds, tmp_path, fields="Q", progress=False)


def test_xdmf_of_a_hostile_file_name_is_well_formed(history, tmp_path):
    hostile = tmp_path / 'a<&"b>.nc'
    os.replace(history, hostile)
    root = ET.parse(write_xdmf(hostile)).getroot()
    refs = [e.text for e in root.iter("DataItem") if e.get("Format") == "HDF"]
    assert refs and all(r.startswith('a<&"b>.nc:/') for r in refs)


@pytest.mark.parametrize("error,status,line", [
    (KeyboardInterrupt(), 130, "error: interrupted"),
    (MemoryError(), 1, "error: MemoryError"),
    (RecursionError("maximum recursion depth exceeded"), 2,
     "error: RecursionError: maximum recursion depth exceeded"),
    (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), 2,
     "error: 'utf-8' codec can't decode byte 0xff in position 0: invalid start byte"),
    (OSError(28, "No space left on device"), 1,
     "error: OSError: [Errno 28] No space left on device"),
    (HistoryFormatError("h.nc: bad\nsecond line"), 2, "error: h.nc: bad second line"),
])
def test_every_error_is_one_line_and_a_status(monkeypatch, capsys, error, status, line):
    from flowstruct.cli import analyse

    def fail(args):
        raise error

    monkeypatch.setattr(analyse, "command", fail)
    assert main(["analyse", "x.nc", "--out-dir", "d"]) == status
    assert capsys.readouterr().err.splitlines() == [line]


def test_an_interrupted_write_leaves_no_file(tmp_path):
    ds = flowstruct.from_arrays(np.zeros((4, 2)), np.zeros((4, 2)), 1.0, np.ones(4), 0.1)

    def interrupt(tmp):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_netcdf(ds, tmp_path / "out.nc", verify=interrupt)
    assert list(tmp_path.iterdir()) == []
