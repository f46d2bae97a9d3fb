"""--resume (solver.resume): a history continued from its last frame has the frames of the
uninterrupted run, bit for bit (to 1e-9 of the spacing where the resumed run is another
backend's); what cannot be resumed is refused before any work. test_resume_exact.py resumes
1, 5 and 50 frames and after kills, per scheme and backend.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import netCDF4
import numpy as np
import pytest
from test_inlet import TANK

import solver
from flowstruct import open_history
from solver.cli import main

SPACING = 0.1
QUICK = {"spacing": SPACING, "output_interval": 0.02}

# Taylor-Green in a periodic box with tracers seeded at 0.04 s around the centre.
TRACERS = """
[tracers]
radius = 0.3
start = 0.04
core = [0.5, 0.5]
"""


def _assert_same_frames(full, resumed, spacing, tolerance=0.0):
    """Positions and velocities equal to ``tolerance`` x ``spacing`` (0: bitwise)."""
    a, b = open_history(full), open_history(resumed)
    assert a.sizes == b.sizes
    np.testing.assert_array_equal(a.time.values, b.time.values)
    for name in ("position", "velocity"):
        diff = np.abs(a[name].values - b[name].values)
        assert np.isnan(a[name].values).sum() == np.isnan(b[name].values).sum(), name
        assert np.nanmax(diff) <= tolerance * spacing, name
    np.testing.assert_array_equal(a.kind.values, b.kind.values)


def _resume_in_two(scene_of, tmp_path, split, end):
    """The run to ``end`` at once (full.nc), and to ``split`` then resumed to ``end``."""
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    solver.run(scene_of(end), full, progress=False)
    solver.run(scene_of(split), resumed, progress=False)
    summary = solver.run(scene_of(end), resumed, progress=False, resume=True)
    assert summary.status == "completed"
    return full, resumed


@pytest.mark.parametrize("layout", ["frames", "compact"])
def test_resumed_dam_break_equals_the_uninterrupted_run(tmp_path, layout):
    # Walls: their effective masses are state the resumed run takes from the last frame;
    # in the compact layout their positions come from frame 0.
    def scene_of(end):
        return solver.load_scene("dam_break_2d", end_time=end, output__layout=layout,
                                 **QUICK)

    full, resumed = _resume_in_two(scene_of, tmp_path, 0.06, 0.1)
    _assert_same_frames(full, resumed, SPACING)
    with netCDF4.Dataset(resumed) as nc:  # appended in its own layout
        assert nc["time"].ndim == (2 if layout == "frames" else 1)
    assert open_history(resumed).attrs["resume_step"] == open_history(full).attrs["resume_step"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.nc", "resumed.nc"]


@pytest.mark.parametrize("split", [None, 0.06], ids=["before-seeding", "after-seeding"])
def test_resumed_tracers_equal_the_uninterrupted_run(tmp_path, split):
    path = tmp_path / "tg.toml"
    base = solver.load_scene("taylor_green_2d", spacing=SPACING, output_interval=0.02)
    path.write_text(base.toml_text + TRACERS)
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    solver.run(solver.load_scene(path, end_time=0.08), full, progress=False)
    if split is None:
        # tracers.start must be before end_time: a step cap stops the run before seeding.
        first = solver.load_scene(path, end_time=0.08, numerics__max_steps=3)
    else:
        first = solver.load_scene(path, end_time=split)
    solver.run(first, resumed, progress=False)
    if split is None:
        assert not (open_history(resumed).kind.values == 2).any()  # not seeded yet
    solver.run(solver.load_scene(path, end_time=0.08), resumed, progress=False, resume=True)
    _assert_same_frames(full, resumed, SPACING)
    ds = open_history(resumed)
    assert (ds.kind.values == 2).sum() > 0 and "parent" in ds


def test_resume_through_the_command_line(tmp_path, capsys):
    out = tmp_path / "db.nc"
    common = ["run", "dam_break_2d", "--out", str(out), "--no-progress", "--set",
              f"spacing={SPACING}", "--set", "output_interval=0.02"]
    assert main([*common, "--set", "end_time=0.04"]) == 0
    assert main([*common, "--set", "end_time=0.06", "--resume"]) == 0
    assert open_history(out).sizes["time"] == 4
    capsys.readouterr()
    # Already at end_time, a changed scene, a missing file: one line each, nothing touched.
    before = out.read_bytes()
    for extra, message in [
        (["--set", "end_time=0.06"], "already reaches t = 0.06"),
        (["--set", "end_time=0.1", "--set", "fluid.c_s=40"], "(fluid)"),
    ]:
        assert main([*common, *extra, "--resume"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --resume") and message in err[0], err
    assert out.read_bytes() == before
    code = main(["run", "dam_break_2d", "--out", str(tmp_path / "none.nc"), "--resume"])
    assert code == 2 and "does not exist" in capsys.readouterr().err


# A tank filled by a slot: tests/solver_tests/test_inlet.py's scene (TANK), to t = 0.2 s.
@pytest.mark.parametrize("close, split, end", [
    ("close_time = 0.12", 0.1, 0.2),   # killed while injecting, closes after the split
    ("", 0.1, 0.15),                   # open to the end: a later end_time, more particles
], ids=["close-time", "open-to-the-end"])
def test_resumed_inlet_equals_the_uninterrupted_run(tmp_path, close, split, end):
    path = tmp_path / "tank.toml"
    path.write_text(TANK.format(close=close, end_time=0.2))

    def scene_of(end_time):
        return solver.load_scene(path, end_time=end_time)

    full, resumed = _resume_in_two(scene_of, tmp_path, split, end)
    _assert_same_frames(full, resumed, 0.05)
    with netCDF4.Dataset(resumed) as nc:
        layers, closed_at = nc.getncattr("resume_inlet")
        assert layers > 3 and (np.isnan(closed_at) if not close else closed_at >= 0.12)


def test_resumed_delta_scheme_equals_the_uninterrupted_run(tmp_path):
    # The delta scheme carries density in time: the resumed run restarts from the frame's.
    def scene_of(end):
        return solver.load_scene("dam_break_2d", end_time=end, numerics__scheme="delta",
                                 **QUICK)

    full, resumed = _resume_in_two(scene_of, tmp_path, 0.04, 0.08)
    _assert_same_frames(full, resumed, SPACING)
    a, b = open_history(full), open_history(resumed)
    np.testing.assert_array_equal(a.density.values, b.density.values)


def test_a_float32_output_of_a_float64_run_is_refused(tmp_path):
    out = tmp_path / "tg.nc"
    base = {"spacing": 0.1, "output_interval": 0.01, "output__precision": "float32"}
    solver.run(solver.load_scene("taylor_green_2d", end_time=0.01, **base), out,
               progress=False)
    with pytest.raises(ValueError, match="less than the run's precision"):
        solver.run(solver.load_scene("taylor_green_2d", end_time=0.02, **base), out,
                   progress=False, resume=True)


def test_a_state_of_another_frame_is_refused(tmp_path):
    """The resume_* state is the last complete frame's (resume_time says which); a file
    whose state is another frame's (a kill between a frame's state and its time reaching
    the disk) is refused before any work, and left as it was."""
    out = tmp_path / "tg.nc"
    base = {"spacing": 0.1, "output_interval": 0.01}
    solver.run(solver.load_scene("taylor_green_2d", end_time=0.02, **base), out,
               progress=False)
    with netCDF4.Dataset(out) as nc:
        assert nc.getncattr("resume_time") == pytest.approx(0.02)
    with netCDF4.Dataset(out, "a") as nc:
        nc.setncattr("resume_time", 0.03)
    before = out.read_bytes()
    with pytest.raises(ValueError, match=r"resume state is for t = 0\.03 s"):
        solver.run(solver.load_scene("taylor_green_2d", end_time=0.04, **base), out,
                   progress=False, resume=True)
    assert out.read_bytes() == before


#: Taylor-Green as tests/solver_tests/test_cuda_backend.py runs it (64 particles, fixed dt).
CUDA_SCENE = {"spacing": 0.125, "neighbours": 16, "numerics__dt": 1e-3, "output_interval": 1e-3}

CUDA_RESUME = """
import json
import sys
import solver
scene = solver.load_scene("taylor_green_2d", end_time=3e-3, **json.loads(sys.argv[2]))
summary = solver.run(scene, sys.argv[1], backend="cuda", progress=False, resume=True)
assert summary.status == "completed", summary
"""


def test_resumed_cuda_run_equals_the_uninterrupted_run(tmp_path):
    # The CUDA backend continues a history (here the CPU's: the simulator's float64 results
    # equal the CPU's exactly, test_cuda_backend.py) under numba's CUDA simulator, in a
    # subprocess (the simulator must be on before numba is imported): tiny, two steps.
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    solver.run(solver.load_scene("taylor_green_2d", end_time=3e-3, **CUDA_SCENE), full,
               progress=False)
    solver.run(solver.load_scene("taylor_green_2d", end_time=1e-3, **CUDA_SCENE), resumed,
               progress=False)
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    proc = subprocess.run([sys.executable, "-c", CUDA_RESUME, str(resumed), json.dumps(CUDA_SCENE)],
                          check=False, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _assert_same_frames(full, resumed, 0.125, tolerance=1e-9)
