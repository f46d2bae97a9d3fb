"""--resume continues a history bit for bit (solver.resume): resumes of 1, 5 and 50 frames,
after kills at random steps (in-process: a step cap and a half-written frame; and one real
SIGKILL), in every scheme, on the CPU and under the CUDA simulator; and what cannot be
continued exactly (a damaged file, another state version, another scene) is refused
before anything is appended.

Why bitwise and not "to 1e-9 of the spacing": the dam break is chaotic, so a difference of
one rounding in a step grows by orders of magnitude per tenth of a second (a resume that
summed its pairs in another storage order drifted to 0.14 spacing by t = 0.8 s). A small
difference at the end of a short test would hide that; an exact one cannot.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import netCDF4
import numpy as np
import pytest

import solver
from solver.core import layout

REPO = Path(__file__).resolve().parents[2]

#: A coarse 2D dam break: 72 fluid and 219 wall particles, about 1.5 steps a frame.
COARSE = {"spacing": 0.16, "output_interval": 0.002}
SCHEMES = {"paper": {}, "delta": {"numerics__scheme": "delta"},
           "corrected": {"numerics__scheme": "corrected", "numerics__shifting": 0.1}}
#: Frames 0..57: a run to 0.002 s resumed for 50 frames, then 5, then 1 (every frame).
END = 0.114
LEGS = (0.002, 0.102, 0.112, END)


def dam_break(scheme, end_time, **more):
    return solver.load_scene("dam_break_2d", end_time=end_time, **COARSE, **SCHEMES[scheme],
                             **more)


def run(scene, out, resume=False):
    # One thread: these runs are tiny, and CI shares two cores.
    summary = solver.run(scene, out, progress=False, resume=resume, threads=1)
    assert summary.status == "completed", summary.message
    return summary


def assert_identical(full, resumed):
    """Every variable of every frame and the resume_* state, bit for bit."""
    with netCDF4.Dataset(full) as a, netCDF4.Dataset(resumed) as b:
        a.set_auto_mask(False)
        b.set_auto_mask(False)
        assert layout.complete_frames(a) == layout.complete_frames(b)
        assert set(a.variables) == set(b.variables)
        for name in a.variables:
            np.testing.assert_array_equal(a[name][:], b[name][:], err_msg=name)
        for name in ("resume_step", "resume_vmax", "resume_amax", "resume_time"):
            assert a.getncattr(name) == b.getncattr(name), name


def half_write_a_frame(path):
    """What a kill inside a frame leaves: the next frame's fields, no time
    (solver.core.history.HistoryWriter.write_frame); --resume writes that slot again."""
    with netCDF4.Dataset(path, "a") as nc:
        k = layout.complete_frames(nc)
        for name in ("x", "y", "vx", "vy", "density", "pressure"):
            nc[name][k, :] = 1.0
    with netCDF4.Dataset(path) as nc:
        assert nc.dimensions["obs"].size == k + 1 and layout.complete_frames(nc) == k


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_resumes_of_50_5_and_1_frames_equal_the_uninterrupted_run(tmp_path, scheme):
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    run(dam_break(scheme, END), full)
    run(dam_break(scheme, LEGS[0]), resumed)
    for end in LEGS[1:]:
        run(dam_break(scheme, end), resumed, resume=True)
    assert_identical(full, resumed)


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_resumes_after_kills_at_random_steps_equal_the_uninterrupted_run(tmp_path, scheme):
    """Two kills at random steps, each inside a frame: the step cap stops the run at the
    first frame after that step (what a kill leaves, less the lost steps), and a
    half-written frame follows it."""
    rng = random.Random(f"resume-{scheme}")
    first, second = sorted(rng.sample(range(5, 160), 2))
    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    run(dam_break(scheme, END), full)
    run(dam_break(scheme, END, numerics__max_steps=first), resumed)
    for cap in ({"numerics__max_steps": second}, {}):
        half_write_a_frame(resumed)
        run(dam_break(scheme, END, **cap), resumed, resume=True)
    assert_identical(full, resumed)


KILLED_RUN = [sys.executable, "-m", "solver", "run", "dam_break_2d", "--no-progress",
              "--threads", "1", "--set", "spacing=0.16", "--set", "output_interval=0.01",
              "--set", "end_time=0.4"]


def test_a_run_killed_by_sigkill_resumes_to_the_uninterrupted_run(tmp_path):
    """A real SIGKILL at a random moment of the run (after its second frame is
    published, so that some frames are written): the resumed history is the
    uninterrupted run's."""
    full, killed = tmp_path / "full.nc", tmp_path / "killed.nc"
    proc = subprocess.Popen([*KILLED_RUN, "--out", str(killed)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for_frames(proc, killed)
    time.sleep(random.Random(7).uniform(0.0, 0.3))
    alive = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    scene = solver.load_scene("dam_break_2d", spacing=0.16, output_interval=0.01, end_time=0.4)
    if not alive or _frames(killed) == 41:
        pytest.skip("the run ended before it could be killed")
    run(scene, full)
    run(scene, killed, resume=True)
    assert_identical(full, killed)


def _wait_for_frames(proc, path):
    """Until the history being written has grown past its first frame (its size: HDF5's
    file lock keeps a reader out while the run writes)."""
    deadline = time.time() + 300
    first = None
    while proc.poll() is None and time.time() < deadline:
        size = path.stat().st_size if path.exists() else None
        first = first or size
        if size and size > first + 2000:
            return
        time.sleep(0.02)


def _frames(path) -> int:
    with netCDF4.Dataset(path) as nc:
        return layout.complete_frames(nc)


# ---- refused: what cannot be continued exactly ------------------------------------------------
@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """A finished paper-scheme history to t = 0.01 s (6 frames)."""
    path = tmp_path_factory.mktemp("resume") / "db.nc"
    run(dam_break("paper", 0.01), path)
    return path


def damaged_copy(history, tmp_path, variable, frame):
    """A copy of ``history`` with one byte flipped inside ``variable``'s chunk of
    ``frame`` (a disk or copy error)."""
    path = tmp_path / f"damaged_{variable}_{frame}.nc"
    path.write_bytes(history.read_bytes())
    with h5py.File(path, "r") as f:
        ds = f[variable]
        chunk = next(ds.id.get_chunk_info(i) for i in range(ds.id.get_num_chunks())
                     if ds.id.get_chunk_info(i).chunk_offset[0] == frame)
    with open(path, "r+b") as fh:
        fh.seek(chunk.byte_offset + chunk.size // 2)
        byte = fh.read(1)[0]
        fh.seek(chunk.byte_offset + chunk.size // 2)
        fh.write(bytes([byte ^ 0xFF]))
    return path


@pytest.mark.parametrize("variable, frame", [("x", 1), ("vy", 5), ("density", 3)],
                         ids=["early-frame", "last-frame", "density"])
def test_a_damaged_history_is_refused_and_left_as_it_was(history, tmp_path, variable, frame):
    path = damaged_copy(history, tmp_path, variable, frame)
    before = path.read_bytes()
    with pytest.raises(ValueError, match=rf"{path.name} is damaged: variable '{variable}' "
                                         rf"of frame {frame} does not read back"):
        solver.run(dam_break("paper", 0.02), path, progress=False, resume=True)
    assert path.read_bytes() == before


def test_a_history_that_is_not_netcdf_is_refused(tmp_path):
    path = tmp_path / "db.nc"
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(4000))
    with pytest.raises(ValueError, match="cannot be opened as netCDF"):
        solver.run(dam_break("paper", 0.02), path, progress=False, resume=True)


@pytest.mark.parametrize("attribute, value, message", [
    ("resume_version", None, "resume state version 1"),
    ("resume_version", 3, "resume state version 3"),
    ("code_version", "0.0.1", "written by solver 0.0.1"),
], ids=["no-state-version", "newer-state-version", "another-code-version"])
def test_a_history_of_another_version_is_refused(history, tmp_path, attribute, value, message):
    path = tmp_path / "db.nc"
    path.write_bytes(history.read_bytes())
    with netCDF4.Dataset(path, "a") as nc:
        if value is None:
            nc.delncattr(attribute)
        else:
            nc.setncattr(attribute, value)
    before = path.read_bytes()
    with pytest.raises(ValueError, match=message):
        solver.run(dam_break("paper", 0.02), path, progress=False, resume=True)
    assert path.read_bytes() == before


def test_a_history_of_another_scene_is_refused(history, tmp_path):
    path = tmp_path / "db.nc"
    path.write_bytes(history.read_bytes())
    with pytest.raises(ValueError, match=r"scene differs .*\(spacing"):
        solver.run(solver.load_scene("dam_break_2d", end_time=0.02, spacing=0.125,
                                     output_interval=0.002), path, progress=False, resume=True)


# ---- the CUDA backend, under the simulator ----------------------------------------------------
#: A tiny dam break for the simulator, which runs every GPU thread in Python: 12 fluid and
#: 26 wall particles (one layer: enough for these few steps), a fixed step, one a frame.
BOX = """
dimension = 2
spacing = 0.1
neighbours = 16
end_time = 0.01
output_interval = 0.001

[fluid]
c_s = 20.0
clamp_negative_pressure = true

[numerics]
alpha = 0.1
dt = 0.001

[gravity]
g = [0.0, -9.81]

[domain]
lower = [-0.4, -0.4]
upper = [1.4, 1.4]

[[block]]
lower = [0.0, 0.0]
upper = [0.3, 0.4]
pressure = "hydrostatic"

[[wall]]
lower = [0.0, 0.0]
upper = [0.8, 0.8]
faces = ["-x", "+x", "-y"]
layers = 1
"""

CUDA_RESUMES = """
import json, sys
import netCDF4, numpy as np
import solver
from solver.core import layout
for case in json.loads(sys.argv[1]):
    def scene(end, **more):
        return solver.load_scene(case["toml"], end_time=end, **case["scene"], **more)
    full, resumed, legs = case["full"], case["resumed"], case["legs"]
    solver.run(scene(legs[-1]), full, backend="cuda", progress=False)
    solver.run(scene(legs[0], **case["first"]), resumed, backend="cuda", progress=False)
    for end in legs[1:]:
        s = solver.run(scene(end), resumed, backend="cuda", progress=False, resume=True)
        assert s.status == "completed", s.message
    with netCDF4.Dataset(full) as a, netCDF4.Dataset(resumed) as b:
        assert layout.complete_frames(a) == layout.complete_frames(b) == case["frames"]
        for name in a.variables:
            assert np.array_equal(a[name][:], b[name][:], equal_nan=True), (case, name)
print("ok")
"""


def _cuda_resumes(tmp_path, cases):
    """Run ``cases`` under the CUDA simulator, in one subprocess (the simulator must be on
    before numba is imported; tests/solver_tests/test_cuda_backend.py)."""
    toml = tmp_path / "box.toml"
    toml.write_text(BOX)
    for k, case in enumerate(cases):
        case.update(toml=str(toml), full=str(tmp_path / f"full_{k}.nc"),
                    resumed=str(tmp_path / f"resumed_{k}.nc"))
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    proc = subprocess.run([sys.executable, "-c", CUDA_RESUMES, json.dumps(cases)], env=env,
                          cwd=REPO, capture_output=True, text=True, check=False, timeout=3000)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]


@pytest.mark.slow  # about 4 min under the CUDA simulator on 2 cores
def test_a_cuda_run_resumed_for_one_frame_equals_the_uninterrupted_run(tmp_path):
    # The smallest case: two steps, resumed for the second (walls, gravity, paper scheme).
    _cuda_resumes(tmp_path, [{"scene": {}, "first": {}, "legs": [0.001, 0.002], "frames": 3}])


@pytest.mark.slow
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_cuda_resumes_of_1_and_5_frames_and_after_a_kill(tmp_path, scheme):
    # 1, 5 and 1 frames; then a kill at step 4 of 8 (the step cap) resumed to the end.
    _cuda_resumes(tmp_path, [
        {"scene": SCHEMES[scheme], "first": {}, "legs": [0.001, 0.006, 0.007], "frames": 8},
        {"scene": SCHEMES[scheme], "first": {"numerics__max_steps": 4}, "legs": [0.008, 0.008],
         "frames": 9},
    ])


@pytest.mark.slow
def test_a_cuda_resume_of_50_frames_equals_the_uninterrupted_run(tmp_path):
    _cuda_resumes(tmp_path, [{"scene": {}, "first": {}, "legs": [0.001, 0.051],
                              "frames": 52}])


#: A subprocess that fills a fresh numba cache in a chosen order: with ``gather_first`` the
#: parity mode's gathers compile the shared kernels and pair formulas before the default
#: backend does; then it runs (or resumes) ``argv[2]`` to ``argv[3]`` seconds.
FILL_AND_RUN = """
import sys, tempfile, os
import solver
gather_first, out, end = sys.argv[1] == "1", sys.argv[2], float(sys.argv[3])
scene = dict(spacing=0.16, output_interval=0.002)
if gather_first:
    solver.run(solver.load_scene("dam_break_2d", end_time=0.002, **scene),
               os.path.join(tempfile.mkdtemp(), "g.nc"), backend="cpu-gather",
               progress=False, threads=1)
summary = solver.run(solver.load_scene("dam_break_2d", end_time=end, **scene), out,
                     progress=False, threads=1, resume=os.path.exists(out))
assert summary.status == "completed", summary.message
"""


@pytest.mark.slow
def test_a_resume_is_bitwise_whatever_numba_compiled_first(tmp_path):
    """A run compiled cold, then resumed by a process whose fresh numba cache was filled
    in another order (the CPU gathers first), equals the run made in one go: no compiled
    primitive's bits depend on its first caller (numba compiles a shared callee with its
    first caller's flags, so one ``fastmath`` pass once broke this;
    tests/test_architecture.py::test_nothing_is_compiled_with_fastmath)."""
    def fill_and_run(cache, gather_first, out, end):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / cache))
        env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
        proc = subprocess.run([sys.executable, "-c", FILL_AND_RUN, "1" if gather_first else "0",
                               str(out), str(end)], env=env, capture_output=True, text=True,
                              timeout=1800)
        assert proc.returncode == 0, proc.stderr[-3000:]

    full, resumed = tmp_path / "full.nc", tmp_path / "resumed.nc"
    fill_and_run("default_first", False, full, 0.03)
    fill_and_run("default_first", False, resumed, 0.01)
    fill_and_run("gather_first", True, resumed, 0.03)
    assert_identical(full, resumed)
