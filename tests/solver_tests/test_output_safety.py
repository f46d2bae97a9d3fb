"""A run's history is never destroyed by accident (solver.output_file), and a run guards
itself (solver.runner): an existing file is refused without --overwrite, a second writer is
refused, a killed or interrupted run leaves a valid history (or none) and no lock in the way
of the next one; too fast a flow warns, too compressed a fluid stops the run.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import solver
from flowstruct import open_history
from solver.cli import main
from solver.output_file import Destination, OutputBusyError, partial_path

QUICK = ["--set", "spacing=0.1", "--set", "end_time=0.02", "--set", "output_interval=0.01"]
# A run that lasts until it is killed: alpha = 0.1 keeps the sloshing in the tank for as
# long as it is given (at the scene's 0.01 a droplet off the far-wall jet leaves the domain
# near t = 1.3 s, and the run stops there with its message).
LONG = ["--set", "spacing=0.1", "--set", "end_time=20.0", "--set", "output_interval=0.005",
        "--set", "numerics.alpha=0.1"]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _leftovers(out):
    """Lock and temporary files beside ``out``."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _assert_valid_or_absent(out):
    if not out.exists():
        return 0
    ds = open_history(out)
    assert ds.sizes["time"] >= 1
    assert bool((ds.time.diff("time") > 0).all())
    assert np.isfinite(ds.position.values[-1][ds.kind.values == 1]).all()
    return ds.sizes["time"]


# ---- refusals before any work (in-process, no run) ---------------------------------------

def test_existing_output_is_refused_and_left_byte_identical(tmp_path, capsys):
    out = tmp_path / "db.nc"
    content = os.urandom(4096)
    out.write_bytes(content)
    code = main(["run", "dam_break_2d", "--out", str(out), "--no-progress", *QUICK])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().splitlines() == [
        f"error: --out {out} exists: pass --overwrite (solver.run(..., overwrite=True)) to "
        "replace it"]
    assert out.read_bytes() == content
    assert _leftovers(out) == []
    with pytest.raises(FileExistsError, match="overwrite=True"):
        solver.run(solver.load_scene("dam_break_2d", spacing=0.1), out, progress=False)
    assert out.read_bytes() == content


def test_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path, capsys):
    out = tmp_path / "db.nc"
    with Destination(out):
        code = main(["run", "dam_break_2d", "--out", str(out), "--overwrite", "--no-progress",
                     *QUICK])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1
        assert f"{out} is being written by run {os.getpid()} (lock " in err[0]
        with pytest.raises(OutputBusyError):
            Destination(out, overwrite=True).__enter__()
    assert _leftovers(out) == []  # released


def test_stale_lock_is_taken_over_and_the_dead_runs_files_removed(tmp_path):
    out = tmp_path / "db.nc"
    pid = _dead_pid()
    (tmp_path / ".db.nc.lock").write_text(f"{pid}\n")
    partial_path(out, pid).write_bytes(b"half a history")
    with Destination(out) as destination:
        assert (tmp_path / ".db.nc.lock").read_text().strip() == str(os.getpid())
        assert not partial_path(out, pid).exists()
        assert destination.early
    assert _leftovers(out) == []


def test_a_run_without_frames_leaves_no_file_and_an_existing_one_as_it_was(tmp_path):
    out = tmp_path / "db.nc"
    with Destination(out) as destination:
        destination.partial.write_bytes(b"header only")
        destination.finish(destination.partial, frames=0)
    assert not out.exists() and _leftovers(out) == []
    out.write_bytes(b"old history")
    with Destination(out, overwrite=True) as destination:
        destination.partial.write_bytes(b"new")
        destination.publish(destination.partial)  # existing out: nothing until the end
        assert out.read_bytes() == b"old history"
        destination.finish(destination.partial, frames=0)
    assert out.read_bytes() == b"old history"


def test_overwrite_replaces_at_the_end(tmp_path):
    out = tmp_path / "db.nc"
    out.write_bytes(b"old history")
    with Destination(out, overwrite=True) as destination:
        destination.partial.write_bytes(b"new history")
        destination.publish(destination.partial)
        assert out.read_bytes() == b"old history"
        destination.finish(destination.partial, frames=3)
    assert out.read_bytes() == b"new history" and _leftovers(out) == []


def test_a_new_output_is_published_at_its_first_frame(tmp_path):
    out = tmp_path / "db.nc"
    with Destination(out) as destination:
        destination.partial.write_bytes(b"frame 0")
        destination.publish(destination.partial)
        assert out.read_bytes() == b"frame 0"  # a killed run still leaves this
        destination.finish(destination.partial, frames=1)
    assert out.read_bytes() == b"frame 0" and _leftovers(out) == []


# ---- killed and interrupted runs (subprocesses) ------------------------------------------

def _start(out, *extra):
    return subprocess.Popen([sys.executable, "-m", "solver", "run", "dam_break_2d", "--out",
                             str(out), "--no-progress", *LONG, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path, proc, timeout=300.0):
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert path.exists(), f"{path} never appeared"


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_a_run_killed_at_a_random_point_leaves_a_valid_history(tmp_path, signum):
    seed = random.randrange(2**32)
    delay = random.Random(seed).uniform(0.0, 2.0)
    out = tmp_path / "db.nc"
    proc = _start(out)
    _wait_for(out, proc)  # the first frame is on disk
    time.sleep(delay)
    assert proc.poll() is None, "the run ended before it was killed"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    where = f"seed {seed}, killed {delay:.2f} s after the first frame; stderr:\n{err}"
    assert _assert_valid_or_absent(out) >= 1, where
    if signum == signal.SIGINT:
        assert proc.returncode == 130 and "Traceback" not in err, where
        assert "interrupted at step" in err, where
        assert _leftovers(out) == [], where
    else:
        assert proc.returncode == -signal.SIGKILL
        with Destination(out, overwrite=True):  # the stale lock is no problem
            pass
        assert _leftovers(out) == [], where


def test_ctrl_c_during_start_up_exits_130_without_a_file(tmp_path):
    # Two races were here (solver.cli.exit_process, solver.run_interrupt.sigint_latch): an
    # interrupt that passed through numba's exec'd code made `python -m` end by SIGINT
    # (-2) after printing "interrupted"; one inside llvmlite's ctypes callback was lost
    # and the run went on.
    out = tmp_path / "db.nc"
    proc = _start(out)
    _wait_for(tmp_path / ".db.nc.lock", proc)  # past the checks: building, compiling
    time.sleep(random.uniform(0.0, 0.3))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    _assert_valid_or_absent(out)
    assert _leftovers(out) == [], err


def test_a_rerun_cannot_truncate_a_complete_history(tmp_path):
    # The issues: Ctrl-C 1.2 s into a rerun left 8 of 151 frames, then (with --overwrite)
    # 9 of 41. Now the rerun is refused without --overwrite, and with it an interrupted
    # rerun never replaces the old history: its frames go to db.partial.nc beside it.
    out = tmp_path / "db.nc"
    assert main(["run", "dam_break_2d", "--out", str(out), "--no-progress", *QUICK]) == 0
    before = out.read_bytes()
    proc = _start(out, "--overwrite")
    _wait_for(partial_path(out, proc.pid), proc)  # its history is started
    time.sleep(random.uniform(0.5, 1.5))
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert out.read_bytes() == before, err  # the complete history, whole
    kept = tmp_path / "db.partial.nc"
    if "no frame written" in err:
        assert not kept.exists(), err
    else:
        assert f"frames in {kept}; {out}, which it was to overwrite, is kept" in err, err
        assert _assert_valid_or_absent(kept) >= 1
    assert _leftovers(out) == []


# ---- guards of a running simulation ------------------------------------------------------

def test_too_fast_a_flow_warns_once(tmp_path):
    # Taylor-Green with U = 1 m/s and c_s = 5 m/s: Mach 0.2.
    scene = solver.load_scene("taylor_green_2d", spacing=0.1, end_time=0.01,
                              output_interval=0.01, fluid__c_s=5.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = solver.run(scene, tmp_path / "tg.nc", progress=False)
    mach = [w for w in caught if issubclass(w.category, RuntimeWarning)
            and "c_s / 10" in str(w.message)]
    assert len(mach) == 1
    assert summary.status == "completed"
    assert "warning: |v|max" in summary.message and "warning" in str(summary)


def test_a_compressed_fluid_stops_the_run_before_its_first_frame(tmp_path):
    # The dam break with c_s = 2 m/s: the column's own weight compresses it by 66%.
    out = tmp_path / "db.nc"
    out.write_bytes(b"an earlier history")
    scene = solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.1, fluid__c_s=2.0)
    with pytest.raises(solver.SimulationError, match="max_density_deviation = 0.25") as info:
        solver.run(scene, out, progress=False, overwrite=True)
    assert info.value.summary.status == "unstable" and info.value.summary.frames == 0
    assert out.read_bytes() == b"an earlier history"  # nothing good to replace it with
    assert _leftovers(out) == []

def test_a_carried_density_that_falls_stops_the_run_at_the_last_good_frame(tmp_path):
    # Test Case I's jet under the delta scheme: its carried density stretches to 0.75 rho0
    # by t = 0.35 s at this spacing (0.7 later, before the jet breaks through the floor at
    # t ~ 0.9 s). The paper's summation density, which drops at any free surface, is held
    # to compression only and runs on.
    overrides = {"spacing": 0.15, "end_time": 0.4, "output_interval": 0.05,
                 "numerics.max_density_deviation": 0.25}
    out = tmp_path / "jet.nc"
    delta = solver.load_scene("test_case_1", {**overrides, "numerics.scheme": "delta"})
    with pytest.raises(solver.SimulationError, match=r"fell to 0\.7.*scheme = \"delta\""):
        solver.run(delta, out, progress=False)
    ds = open_history(out)
    fluid = ds.kind.values == 0
    assert 2 <= ds.sizes["time"] < 9
    assert np.nanmin(ds.density.values[:, fluid]) / 1000.0 >= 0.75
    paper = solver.load_scene("test_case_1", {**overrides, "numerics.scheme": "paper"})
    assert solver.run(paper, tmp_path / "paper.nc", progress=False).status == "completed"



@pytest.mark.slow
def test_a_compressed_fluid_stops_the_run_at_the_last_good_frame(tmp_path):
    # The default dam break compresses by 0.5% at rest and by ~0.7% after 0.35 s: a bound
    # of 0.6% stops it there, with the good frames before in the file.
    bound = 0.006
    scene = solver.load_scene("dam_break_2d", spacing=0.1, end_time=0.5, output_interval=0.05,
                              numerics__max_density_deviation=bound)
    out = tmp_path / "db.nc"
    with pytest.raises(solver.SimulationError, match="max_density_deviation"):
        solver.run(scene, out, progress=False)
    ds = open_history(out)
    fluid = ds.kind.values == 0
    assert 1 <= ds.sizes["time"] < 11
    assert np.nanmax(ds.density.values[:, fluid]) / 1000.0 - 1.0 <= bound
