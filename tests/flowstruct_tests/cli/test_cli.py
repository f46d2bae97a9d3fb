"""The command line as a user meets it: scenes, run, overrides, summary JSON, bad input."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flowstruct import open_history

FLOWSTRUCT = Path(sys.executable).with_name("flowstruct")


def _solver(*args):
    return subprocess.run([sys.executable, "-m", "solver", *args], check=False, capture_output=True,
                          text=True, timeout=600)


def test_scenes_lists_the_bundled_scenes():
    out = _solver("scenes")
    assert out.returncode == 0
    for name in ("still_water_2d", "still_water_3d", "dam_break_2d", "dam_break_3d",
                 "taylor_green_2d"):
        assert name in out.stdout


def test_run_with_overrides_and_summary_json(tmp_path):
    nc, js = tmp_path / "db.nc", tmp_path / "summary.json"
    out = _solver("run", "dam_break_2d", "--out", str(nc), "--set", "spacing=0.1",
                  "--set", "end_time=0.05", "--set", "output_interval=0.01",
                  "--summary-json", str(js), "--no-progress")
    assert out.returncode == 0, out.stderr
    assert "particle-steps/s" in out.stdout
    summary = json.loads(js.read_text())
    for key in ("particles", "steps", "wall_seconds", "compile_seconds",
                "stepping_seconds", "particle_steps_per_second"):
        assert key in summary
    assert summary["particles"]["fluid"] == 10 * 20
    assert summary["steps"] > 0 and summary["particle_steps_per_second"] > 0
    ds = open_history(nc)
    assert ds.sizes["time"] == 6
    assert ds.attrs["spacing"] == pytest.approx(0.1)


@pytest.mark.skipif(not FLOWSTRUCT.exists(), reason="flowstruct console script not installed")
def test_flowstruct_console_script_runs_a_scene(tmp_path):
    nc = tmp_path / "tg.nc"
    out = subprocess.run([str(FLOWSTRUCT), "run", "taylor_green_2d", "--out", str(nc),
                          "--set", "spacing=0.1", "--set", "end_time=0.01",
                          "--set", "output_interval=0.01", "--no-progress"],
                         check=False, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert open_history(nc).sizes["time"] == 2


@pytest.mark.parametrize("override,expected", [
    ("fluid.cs=3", "did you mean 'fluid.c_s'"),
    ("spacing=-0.1", "spacing"),
    ("fluid.c_s=0", "c_s"),
    ("output_interval=0", "output_interval"),
    ("block.0.upper=[9.0, 2.0]", "domain"),
])
def test_bad_input_is_refused_with_the_key_named(tmp_path, override, expected):
    nc = tmp_path / "bad.nc"
    out = _solver("run", "dam_break_2d", "--out", str(nc), "--set", override, "--no-progress")
    assert out.returncode == 2
    assert expected in out.stderr
    assert not nc.exists()  # nothing written for a refused scene


def test_unstable_run_reports_step_and_keeps_file(tmp_path):
    nc = tmp_path / "unstable.nc"
    out = _solver("run", "dam_break_2d", "--out", str(nc), "--set", "spacing=0.1",
                  "--set", "numerics.dt=0.01", "--no-progress")
    assert out.returncode == 1
    assert "CFL" in out.stderr and "step 0" in out.stderr
    assert open_history(nc).sizes["time"] >= 1


def test_ctrl_c_closes_the_file_cleanly(tmp_path):
    import signal
    import time

    nc = tmp_path / "interrupted.nc"
    proc = subprocess.Popen([sys.executable, "-m", "solver", "run", "dam_break_2d", "--out",
                             str(nc), "--set", "spacing=0.05", "--set", "output_interval=0.005",
                             "--set", "end_time=5.0", "--set", "numerics.alpha=0.1",
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while not nc.exists() and time.time() < deadline:
        time.sleep(0.2)
    # Let it compile (a cold numba cache takes a few seconds) and write several frames.
    time.sleep(8.0)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, f"exit code {proc.returncode}; stderr:\n{err}"
    assert "interrupted at step" in err, err
    ds = open_history(nc)
    assert ds.sizes["time"] >= 1
    assert (ds.time.diff("time") > 0).all()


def test_analyse_writes_classes_pdf_and_figures(tmp_path):
    # The README's main job: simulate a 3D scene, then the whole Eulerian chain on it.
    nc = tmp_path / "db3.nc"
    out = _solver("run", "dam_break_3d", "--out", str(nc), "--set", "spacing=0.15",
                  "--set", "end_time=0.03", "--set", "output_interval=0.01", "--no-progress")
    assert out.returncode == 0, out.stderr
    from flowstruct.cli import main

    assert main(["analyse", str(nc), "--out-dir", str(tmp_path / "an")]) == 0
    import xarray as xr

    classes = xr.open_dataset(tmp_path / "an" / "db3_classes.nc")
    assert set(classes.data_vars) >= {"P", "Q", "R", "Delta", "flow_class"}
    assert classes.flow_class.sizes["time"] == 4
    history = open_history(nc)
    fluid = history.kind.values == 0
    # Only the fluid is listed (walls have no VGT, so no class), by particle id.
    np.testing.assert_array_equal(classes.particle.values, history.particle.values[fluid])
    assert "fluid particles only" in classes.attrs["particles"]
    codes = classes.flow_class.values
    # At rest (frame 0) A = 0: nothing to classify, every particle undefined (-1). Once the
    # column moves, fluid particles are classed.
    assert np.all(codes[0] == -1)
    assert np.mean(np.isin(codes[-1], [0, 1, 2])) > 0.9
    # As lean as the history: float32 invariants, int8 classes, zlib, chunked by frame,
    # time in seconds (not decoded to dates).
    assert classes.Q.encoding["dtype"] == np.float32 and classes.flow_class.dtype == np.int8
    assert classes.Q.encoding["zlib"] and classes.Q.encoding["chunksizes"][0] == 1
    assert classes.time.attrs["units"] == "s" and classes.time.dtype == np.float64
    np.testing.assert_allclose(classes.time.values, history.time.values)
    assert (tmp_path / "an" / "db3_classes.nc").stat().st_size <= nc.stat().st_size
    pdf = xr.open_dataset(tmp_path / "an" / "db3_qr_pdf.nc")
    area = np.diff(pdf.Q_edges.values)[:, None] * np.diff(pdf.R_edges.values)[None, :]
    assert float((pdf.qr_pdf * area).sum()) == pytest.approx(1.0, rel=1e-9)
    assert pdf.sizes["Q"] == 20  # auto_bins: a few thousand samples, the fewest bins
    assert all("units" in pdf[c].attrs for c in ("Q", "R", "n_samples"))
    for png in ("db3_qr_pdf.png", "db3_flow_classes.png"):
        assert (tmp_path / "an" / png).stat().st_size > 1000


def test_analyse_refuses_a_file_that_is_not_a_history(tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"not netcdf")
    from flowstruct.cli import main

    assert main(["analyse", str(bad), "--out-dir", str(tmp_path / "an")]) == 2


def test_run_and_scenes_go_to_solver_main_unchanged(monkeypatch):
    import solver
    from flowstruct.cli import main

    calls = []
    monkeypatch.setattr(solver, "main", lambda argv, prog: calls.append((argv, prog)) or 7)
    assert main(["run", "dam_break_2d", "--out", "x.nc", "--set", "spacing=0.1"]) == 7
    assert main(["scenes"]) == 7
    assert calls == [(["run", "dam_break_2d", "--out", "x.nc", "--set", "spacing=0.1"],
                      "flowstruct"), (["scenes"], "flowstruct")]


def test_python_m_flowstruct_cli_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "flowstruct.cli", "--help"], check=False,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for command in ("run", "scenes", "analyse", "pdf", "sweep", "export-vtk"):
        assert command in out.stdout
    bad = subprocess.run([sys.executable, "-m", "flowstruct.cli", "pdf"], check=False,
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--out" in bad.stderr  # argparse's usage error


def test_the_library_modules_hold_no_command_line_code():
    """argparse and the commands live in flowstruct.cli only."""
    import ast

    root = Path(__file__).resolve().parents[3] / "flowstruct"
    for path in sorted(root.rglob("*.py")):
        if path.is_relative_to(root / "cli"):
            continue
        tree = ast.parse(path.read_text(), filename=str(path))
        imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                    for alias in node.names}
        imported |= {node.module for node in ast.walk(tree)
                     if isinstance(node, ast.ImportFrom) and node.module}
        assert "argparse" not in imported, f"{path.name} imports argparse"
        defined = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
        assert not defined & {"add_arguments", "command"}, f"{path.name} defines {defined}"


@pytest.mark.parametrize("program", [[str(FLOWSTRUCT)], [sys.executable, "-m", "flowstruct.cli"]],
                         ids=["console-script", "python-m"])
def test_ctrl_c_while_the_program_imports_the_toolkit_exits_130(program):
    # `import flowstruct` (numba, xarray, matplotlib) takes seconds: a Ctrl-C in it is one
    # line and 130, never a traceback, at any moment of it.
    import random
    import signal
    import time

    delays = [random.uniform(0.3, 2.5) for _ in range(2)]
    for delay in delays:
        proc = subprocess.Popen([*program, "pdf", "--help"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == 0:
            continue  # it had finished (a fast machine): nothing to interrupt
        assert proc.returncode == 130, (delay, err)
        assert "Traceback" not in err and err.strip().splitlines()[-1].endswith(
            "interrupted"), (delay, err)


def test_importing_flowstruct_in_a_program_keeps_pythons_ctrl_c():
    code = ("import signal, flowstruct, xarray as xr; "
            "assert signal.getsignal(signal.SIGINT) is signal.default_int_handler; "
            "assert hasattr(xr.Dataset(), 'flowstruct')")
    # Started as from a shell, with Ctrl-C's default action: an ignored SIGINT is inherited
    # across exec, and Python then installs no handler (a test before this one in the same
    # worker process left SIGINT ignored once, in CI's clean clone on 2026-12-25).
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True,
                         text=True, timeout=300,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert out.returncode == 0, out.stderr
