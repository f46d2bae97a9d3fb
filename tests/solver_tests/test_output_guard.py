"""The output guard of every command (solver.core.output_guard) and the solver run's use of
it: existing files refused without --overwrite, no output over an input or another output
(symlinks, hard links), atomic writes, a rerun that does not complete keeps the file it was
to overwrite, a full disk and a file being written named as such."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import subprocess
import sys

import pytest

import solver
from flowstruct import open_history
from solver.cli import main
from solver.core import output_guard
from solver.core.history import HistoryWriter
from solver.core.output_guard import (
    DiskFullError,
    OutputAliasError,
    OutputBusyError,
    OutputExistsError,
    atomic_output,
    check_outputs,
)

QUICK = ["--set", "spacing=0.1", "--set", "end_time=0.02", "--set", "output_interval=0.01"]


def _run(out, *extra):
    return main(["run", "dam_break_2d", "--out", str(out), "--no-progress", *QUICK, *extra])


def _hidden(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture
def sleeper():
    """A live process that is not this one (the pid of a lock's run)."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield proc.pid
    proc.kill()
    proc.wait()


# ---- the guard itself ---------------------------------------------------------------------

def test_an_existing_output_is_refused_without_overwrite(tmp_path):
    out = tmp_path / "a.nc"
    out.write_bytes(b"old")
    with pytest.raises(OutputExistsError, match=f"^--out {out} exists: pass --overwrite"):
        check_outputs({"--out": out})
    assert check_outputs({"--out": out}, overwrite=True) == [out]
    assert check_outputs({"--out": out}, may_exist=[out]) == [out]


@pytest.mark.parametrize("alias", ["symlink", "hardlink", "dotdot"])
def test_an_output_that_is_an_input_under_another_name_is_refused(tmp_path, alias):
    given = tmp_path / "h.nc"
    given.write_bytes(b"history")
    other = tmp_path / "other.nc"
    if alias == "symlink":
        other.symlink_to(given)
    elif alias == "hardlink":
        os.link(given, other)
    else:
        (tmp_path / "sub").mkdir()
        other = tmp_path / "sub" / ".." / "h.nc"
    with pytest.raises(OutputAliasError, match="refusing to write over an input"):
        check_outputs([other], [given], overwrite=True)
    with pytest.raises(ValueError):  # an alias is bad input: a ValueError too
        check_outputs([other], [given], overwrite=True)
    assert given.read_bytes() == b"history"


def test_two_outputs_of_one_command_may_not_be_one_file(tmp_path):
    out, same = tmp_path / "run.nc", tmp_path / "x" / ".." / "run.nc"
    with pytest.raises(OutputAliasError, match=re.escape(
            f"--summary-json {same}: is also the output --out {out}; refusing to write two "
            "outputs to one file")):
        check_outputs({"--out": out, "--summary-json": same})


def test_a_folder_or_a_file_in_the_way_is_refused(tmp_path):
    with pytest.raises(IsADirectoryError, match="is a folder: expected a file path"):
        check_outputs([tmp_path])
    (tmp_path / "f").write_text("")
    with pytest.raises(NotADirectoryError, match="is not a folder"):
        check_outputs([tmp_path / "f" / "a.nc"])
    assert check_outputs([tmp_path / "new" / "deeper" / "a.nc"])  # created when written
    if os.path.isdir("/proc/self"):  # os.access says "writable" to root here; a probe not
        with pytest.raises(PermissionError, match="folder /proc is not writable"):
            check_outputs(["/proc/no/such/summary.json"])
    assert _hidden(tmp_path) == []  # the probe folder is gone


def test_an_atomic_write_that_fails_leaves_the_old_file_and_no_other(tmp_path):
    out = tmp_path / "a.json"
    out.write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_output(out) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert out.read_text() == "old" and _hidden(tmp_path) == []
    with atomic_output(tmp_path / "new" / "b.json") as tmp:  # the folder is created
        tmp.write_text("new")
    assert (tmp_path / "new" / "b.json").read_text() == "new"


def test_without_overwrite_a_file_that_appeared_meanwhile_is_not_replaced(tmp_path):
    out = tmp_path / "a.json"
    with pytest.raises(OutputExistsError, match="appeared while it was written"):
        with atomic_output(out, overwrite=False) as tmp:
            tmp.write_text("mine")
            out.write_text("theirs")
    assert out.read_text() == "theirs" and _hidden(tmp_path) == []


def test_a_full_disk_is_named_with_its_device_and_file(tmp_path, monkeypatch):
    out = tmp_path / "a.nc"
    with pytest.raises(DiskFullError, match=f"^no space left on .* writing {out}"):
        with atomic_output(out):
            raise OSError(errno.ENOSPC, "No space left on device")
    # netCDF says only "HDF error": a full disk when the free space is gone ...
    monkeypatch.setattr(output_guard, "free_bytes", lambda path: 4096)
    with pytest.raises(DiskFullError, match=r"writing .*a\.nc \(4,096 bytes free\)"):
        with atomic_output(out):
            raise RuntimeError("NetCDF: HDF error")
    # ... as is netCDF's "Permission denied" creating a file in a writable folder then.
    with pytest.raises(DiskFullError, match="no space left on"), atomic_output(out):
        raise PermissionError(errno.EACCES, "Permission denied")
    # ... and another HDF error, unchanged, when there is room.
    monkeypatch.setattr(output_guard, "free_bytes", lambda path: 2**40)
    with pytest.raises(RuntimeError, match="^NetCDF: HDF error$"), atomic_output(out):
        raise RuntimeError("NetCDF: HDF error")
    assert not out.exists() and _hidden(tmp_path) == []


def test_a_live_lock_names_its_run_and_a_stale_one_nothing(tmp_path, sleeper):
    out = tmp_path / "h.nc"
    lock = tmp_path / ".h.nc.lock"
    lock.write_text(f"{sleeper}\n")
    busy = output_guard.busy_error(out)
    assert str(busy).startswith(f"{out} is being written by run {sleeper} (lock {lock})")
    with pytest.raises(OutputBusyError, match=f"being written by run {sleeper}"):
        check_outputs([out], overwrite=True)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(f"{dead.pid}\n")
    assert output_guard.busy_error(out) is None


def test_a_reader_that_cannot_open_a_history_names_the_run_writing_it(tmp_path, sleeper):
    # What a reader meets while a run writes (HDF5 locks the file; here: not netCDF yet).
    out = tmp_path / "h.nc"
    out.write_bytes(b"\x89HDF\r\n\x1a\n half a header")
    with pytest.raises(ValueError, match="cannot be read as a netCDF file"):
        open_history(out)
    (tmp_path / ".h.nc.lock").write_text(f"{sleeper}\n")
    with pytest.raises(OutputBusyError, match=f"^{out} is being written by run {sleeper}"):
        open_history(out)
    from flowstruct.cli import main as flowstruct_main

    assert flowstruct_main(["analyse", str(out), "--out-dir", str(tmp_path / "an")]) == 2


# ---- the run's --summary-json ---------------------------------------------------------------

def test_summary_json_onto_the_history_is_refused_and_the_history_kept(tmp_path, capsys):
    out = tmp_path / "db.nc"
    assert _run(out) == 0
    before = out.read_bytes()
    link = tmp_path / "link.json"
    os.link(out, link)
    for summary in (out, link, tmp_path / "sub" / ".." / "db.nc"):
        capsys.readouterr()
        assert _run(out, "--overwrite", "--summary-json", str(summary)) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is also the output --out" in err[0], err
    assert out.read_bytes() == before


def test_summary_json_is_guarded_like_the_history(tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    shutil.copyfile(os.path.join(os.path.dirname(solver.__file__), "scenes",
                                 "dam_break_2d.toml"), scene)
    text = scene.read_text()
    run = ["run", str(scene), "--no-progress", *QUICK]
    assert main([*run, "--out", str(tmp_path / "a.nc"), "--summary-json", str(scene)]) == 2
    assert "is the input" in capsys.readouterr().err and scene.read_text() == text
    assert main([*run, "--out", str(scene), "--overwrite"]) == 2
    assert "refusing to write over an input" in capsys.readouterr().err
    summary = tmp_path / "s.json"
    summary.write_text("an earlier summary")
    assert main([*run, "--out", str(tmp_path / "b.nc"), "--summary-json", str(summary)]) == 2
    assert f"--summary-json {summary} exists" in capsys.readouterr().err
    assert summary.read_text() == "an earlier summary"
    nested = tmp_path / "new" / "folder" / "s.json"  # created, as --out's folder is
    assert main([*run, "--out", str(tmp_path / "c.nc"), "--summary-json", str(nested)]) == 0
    assert json.loads(nested.read_text())["status"] == "completed"


# ---- a rerun that does not complete ---------------------------------------------------------

def _stop_at_frame(monkeypatch, frame, error):
    """Raise ``error`` instead of writing frame ``frame`` (0-based) of any history."""
    real = HistoryWriter.write_frame

    def write_frame(self, *args, **kwargs):
        if self.frames_written == frame:
            raise error
        return real(self, *args, **kwargs)

    monkeypatch.setattr(HistoryWriter, "write_frame", write_frame)


def test_an_interrupted_overwrite_keeps_the_old_history(tmp_path, monkeypatch):
    out = tmp_path / "db.nc"
    assert _run(out, "--set", "end_time=0.01") == 0  # two frames
    before = out.read_bytes()
    _stop_at_frame(monkeypatch, 1, KeyboardInterrupt())
    scene = solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.03, output_interval=0.01)
    with pytest.raises(KeyboardInterrupt) as info:
        solver.run(scene, out, progress=False, overwrite=True)
    kept = tmp_path / "db.partial.nc"
    assert out.read_bytes() == before
    assert open_history(kept).sizes["time"] == 1
    summary = info.value.summary
    assert summary.status == "interrupted" and summary.out == str(kept)
    assert f"1 frames in {kept}; {out}, which it was to overwrite, is kept" in summary.message
    assert _hidden(tmp_path) == []


def test_a_full_disk_ends_the_run_with_its_cause_exit_1(tmp_path, monkeypatch, capsys):
    # HDF5 reports ENOSPC as netCDF's "HDF error" (once a run's exit 2, "bad input").
    monkeypatch.setattr(output_guard, "free_bytes", lambda path: 0)
    _stop_at_frame(monkeypatch, 1, RuntimeError("NetCDF: HDF error"))
    new, old = tmp_path / "new.nc", tmp_path / "old.nc"
    assert _run(new) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("error: no space left on ") and err[0].endswith(
        f"writing {new} (0 bytes free)"), err
    assert "failed" in err[1] and open_history(new).sizes["time"] == 1  # as a new --out does
    old.write_bytes(b"the history to overwrite")
    assert _run(old, "--overwrite") == 1
    err = capsys.readouterr().err
    assert f"the history up to the last good frame is in {tmp_path / 'old.partial.nc'}" in err
    assert old.read_bytes() == b"the history to overwrite"
    assert _hidden(tmp_path) == []
