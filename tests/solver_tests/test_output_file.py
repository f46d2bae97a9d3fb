"""solver.output_file: a run's history destination (checked first, locked while written,
published at its first frame when new, put in place at the end, an unfinished rerun's
history kept beside the old one). Killed runs in child processes: test_output_safety."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from solver import output_file
from solver.output_file import (
    Destination,
    OutputBusyError,
    check_destination,
    kept_path,
    partial_path,
)


def test_the_temporary_and_kept_names():
    out = Path("/runs/dam.nc")
    assert partial_path(out) == Path(f"/runs/.dam.nc.partial-{os.getpid()}")
    assert partial_path(out, 42) == Path("/runs/.dam.nc.partial-42")
    assert kept_path(out) == Path("/runs/dam.partial.nc")
    assert kept_path("/runs/history") == Path("/runs/history.partial")


def test_check_destination_refusals(tmp_path):
    out = tmp_path / "h.nc"
    assert check_destination(str(out), overwrite=False) == out
    with pytest.raises(IsADirectoryError):
        check_destination(tmp_path, overwrite=True)
    out.write_bytes(b"old")
    with pytest.raises(FileExistsError, match=output_file.OVERWRITE_HINT.split(" (")[0]):
        check_destination(out, overwrite=False)
    assert check_destination(out, overwrite=False, extends=True) == out  # --resume
    assert check_destination(out, overwrite=True) == out
    with pytest.raises(ValueError):
        check_destination(out, overwrite=True, inputs={"scene": out})


def _frames(destination, text=b"history"):
    """What a writer does: the temporary file, published after its first frame."""
    destination.partial.write_bytes(text)
    destination.publish(destination.partial)
    return destination.partial


def test_the_lock_holds_the_pid_and_goes_with_the_run(tmp_path):
    out = tmp_path / "new" / "deeper" / "h.nc"
    with Destination(out) as destination:
        assert destination.lock == out.with_name(".h.nc.lock")
        assert destination.lock.read_text() == f"{os.getpid()}\n"  # the folder was made
        with pytest.raises(OutputBusyError):
            Destination(out).__enter__()  # a second run on the same out, while this lives
        destination.partial.write_bytes(b"never finished")
    assert not destination.lock.exists()
    assert not destination.partial.exists() and not out.exists()  # no frame: no file


def test_a_new_out_is_published_at_the_first_frame_and_finished_in_place(tmp_path):
    out = tmp_path / "h.nc"
    with Destination(out) as destination:
        assert destination.early
        path = _frames(destination)
        assert out.read_bytes() == b"history" and os.path.samefile(out, path)
        destination.finish(path, frames=3)
    assert out.read_bytes() == b"history" and not path.exists()
    assert destination.kept is None


def test_an_existing_out_is_replaced_only_by_a_complete_run(tmp_path):
    out = tmp_path / "h.nc"
    out.write_bytes(b"old")
    with Destination(out, overwrite=True) as destination:
        assert not destination.early
        path = _frames(destination, b"rerun")
        assert out.read_bytes() == b"old"  # not published: out existed
        destination.finish(path, frames=2, complete=False)
    assert out.read_bytes() == b"old"
    assert destination.kept == kept_path(out) and kept_path(out).read_bytes() == b"rerun"
    with Destination(out, overwrite=True) as destination:
        destination.finish(_frames(destination, b"complete"), frames=2)
    assert out.read_bytes() == b"complete"


def test_a_resumed_run_replaces_out_however_it_ends(tmp_path):
    out = tmp_path / "h.nc"
    out.write_bytes(b"old frames")
    with Destination(out, extends=True) as destination:
        destination.finish(_frames(destination, b"old frames and new"), frames=5,
                           complete=False)
    assert out.read_bytes() == b"old frames and new" and destination.kept is None


def test_no_frame_removes_the_published_file(tmp_path):
    out = tmp_path / "h.nc"
    with Destination(out) as destination:
        path = _frames(destination)
        destination.finish(path, frames=0)
    assert not out.exists() and not path.exists()


def test_without_hard_links_out_appears_at_the_end(tmp_path, monkeypatch):
    def no_links(*args):
        raise OSError("hard links not supported")

    out = tmp_path / "h.nc"
    monkeypatch.setattr(os, "link", no_links)
    with Destination(out) as destination:
        path = _frames(destination)
        assert not destination.early and not out.exists()
        assert not Path(f"{path}.link").exists()
        destination.finish(path, frames=1)
    assert out.read_bytes() == b"history"


def test_a_lock_of_a_live_process_is_refused_and_a_dead_one_taken_over(tmp_path):
    out = tmp_path / "h.nc"
    lock = out.with_name(".h.nc.lock")
    lock.write_text(f"{os.getppid()}\n")  # alive: the process that started this one
    with pytest.raises(OutputBusyError, match=str(os.getppid())):
        Destination(out).__enter__()
    assert lock.read_text() == f"{os.getppid()}\n"  # left to its owner
    dead = 2**22 + 12345  # above any pid_max: no such process
    lock.write_text(f"{dead}\n")
    partial_path(out, dead).write_bytes(b"the dead run's")
    with Destination(out):
        assert lock.read_text() == f"{os.getpid()}\n"
        assert not partial_path(out, dead).exists()
