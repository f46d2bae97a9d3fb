"""Every file an analysis command writes goes through one guard (solver.core.output_guard):
an existing one is refused without --overwrite (left byte-identical, nothing else written),
every output is written atomically into a folder created if missing, a full disk and a
file being written are named as such."""

from __future__ import annotations

import subprocess
import sys

import pytest
import xarray as xr
from _structure_flows import abc_history
from test_fuzz_histories import write_solver_history

import flowstruct
from flowstruct.batch import sweep
from flowstruct.cli import main
from solver.core import output_guard
from solver.core.output_guard import OutputExistsError

OLD = b"an earlier output"


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    return write_solver_history(tmp_path_factory.mktemp("h") / "base.nc")


def _files(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


# Each command, and one of its outputs made to exist first (relative to tmp_path).
COMMANDS = {
    "analyse classes": (["analyse", "{h}", "--out-dir", "{t}/an", "--no-figures"],
                        "an/base_classes.nc"),
    "analyse figure": (["analyse", "{h}", "--out-dir", "{t}/an"], "an/base_flow_classes.png"),
    "pdf": (["pdf", "{h}", "--out", "{t}/pdf.nc", "--no-progress"], "pdf.nc"),
    "export-vtk frame": (["export-vtk", "{h}", "--out", "{t}/vtk", "--no-progress"],
                         "vtk/base_0001.vtu"),
    "export-vtk pvd": (["export-vtk", "{h}", "--out", "{t}/vtk", "--no-progress"],
                       "vtk/base.pvd"),
    "structures figure": (["structures", "{h}", "--out", "{t}/s.nc"], "s.png"),
    "sweep history": (["sweep", "dam_break_2d", "--param", "numerics.alpha=0.1,0.2",
                       "--out-dir", "{t}/sw"], "sw/dam_break_2d_alpha_0.2.nc"),
    "sweep result": (["sweep", "dam_break_2d", "--param", "numerics.alpha=0.1,0.2",
                      "--out-dir", "{t}/sw"], "sw/sweep.nc"),
    "sweep figure": (["sweep", "dam_break_2d", "--param", "numerics.alpha=0.1,0.2",
                      "--out-dir", "{t}/sw"], "sw/sweep_R_var.png"),
}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_an_existing_output_is_refused_without_overwrite(history, tmp_path, capsys, name):
    # Refused before any work (a sweep before its cluster starts and any run).
    args, existing = COMMANDS[name]
    path = tmp_path / existing
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(OLD)
    before = _files(tmp_path)
    capsys.readouterr()
    assert main([a.format(h=history, t=tmp_path) for a in args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")  # "error: [--out ]PATH exists"
    assert err[0].endswith(f"{path} exists: pass --overwrite (overwrite=True) to replace it")
    assert path.read_bytes() == OLD and _files(tmp_path) == before


def test_overwrite_replaces_every_output_atomically(history, tmp_path):
    out_dir = tmp_path / "an"
    out_dir.mkdir()
    (out_dir / "base_classes.nc").write_bytes(OLD)
    assert main(["analyse", str(history), "--out-dir", str(out_dir), "--overwrite"]) == 0
    with xr.open_dataset(out_dir / "base_classes.nc") as classes:
        assert "flow_class" in classes
    assert _files(out_dir) == ["base_classes.nc", "base_flow_classes.png", "base_qr_pdf.nc",
                               "base_qr_pdf.png"]  # no temporary file left


def test_structures_creates_a_missing_folder_like_every_command(tmp_path, capsys):
    # It said "Permission denied" (netCDF's message for a missing folder).
    history = abc_history(tmp_path / "abc.nc")
    out = tmp_path / "new" / "deeper" / "s.nc"
    assert main(["structures", str(history), "--out", str(out)]) == 0, capsys.readouterr().err
    assert _files(out.parent) == ["s.nc", "s.png"]


def test_the_figure_may_not_be_the_structures_file(history, tmp_path, capsys):
    out = tmp_path / "s.png"
    assert main(["structures", str(history), "--out", str(out)]) == 2
    assert "is also the output --out" in capsys.readouterr().err
    assert not out.exists()


def test_run_sweep_refuses_an_existing_history_before_any_run(tmp_path):
    existing = tmp_path / "dam_break_2d_alpha_0.1.nc"
    existing.write_bytes(OLD)
    with pytest.raises(OutputExistsError, match="dam_break_2d_alpha_0.1.nc exists"):
        sweep.run_sweep("dam_break_2d", {"numerics.alpha": [0.1, 0.2]}, tmp_path,
                        overwrite=False, progress=False)
    assert _files(tmp_path) == [existing.name] and existing.read_bytes() == OLD


def test_a_full_disk_is_named_not_an_hdf_error(history, tmp_path, capsys, monkeypatch):
    def full(self, path, *args, **kwargs):
        open(path, "wb").close()
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(output_guard, "free_bytes", lambda path: 0)
    monkeypatch.setattr(xr.Dataset, "to_netcdf", full)
    out = tmp_path / "pdf.nc"
    capsys.readouterr()
    assert main(["pdf", str(history), "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no space left on "), err
    assert err[0].endswith(f"writing {out} (0 bytes free)")
    assert _files(tmp_path) == []  # no partial file


def test_an_output_being_written_by_a_run_is_refused(history, tmp_path, capsys):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        out = tmp_path / "pdf.nc"
        (tmp_path / ".pdf.nc.lock").write_text(f"{sleeper.pid}\n")
        capsys.readouterr()
        assert main(["pdf", str(history), "--out", str(out), "--overwrite"]) == 2
        err = capsys.readouterr().err
        assert f"{out} is being written by run {sleeper.pid}" in err
    finally:
        sleeper.kill()
        sleeper.wait()


def test_library_calls_keep_replacing_by_default(history, tmp_path):
    # The functions' documented default (overwrite=True); the commands default to refusing.
    ds = flowstruct.open_history(history)
    flowstruct.export_vtk(ds, tmp_path, stem="x", progress=False)
    pvd = flowstruct.export_vtk(ds, tmp_path, stem="x", progress=False)
    with pytest.raises(OutputExistsError, match="x.pvd exists"):
        flowstruct.export_vtk(ds, tmp_path, stem="x", progress=False, overwrite=False)
    assert pvd.exists()
