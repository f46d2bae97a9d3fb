"""solver.runner: what a run checks before any work (backend, threads, outputs, resume, size),
leaving every file as it was, and the stepper it makes for a backend. Runs themselves:
test_run_* and test_output_safety."""

from __future__ import annotations

import numpy as np
import pytest

from _scene_texts import MINIMAL
from solver import runner
from solver.geometry import build_particles
from solver.output_file import Destination
from solver.runner import BACKENDS, RunOptions, check_run, make_stepper
from solver.scene import SceneError, load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene("dam_break_2d", spacing=0.05)


def test_the_backends_and_the_default_options():
    assert BACKENDS == ("cpu", "cpu-gather", "cuda")
    assert RunOptions() == RunOptions("cpu", True, None, None, False, False)


def test_check_run_returns_the_destination_and_touches_nothing(scene, tmp_path):
    out = tmp_path / "h.nc"
    destination = check_run(scene, out, RunOptions())
    assert isinstance(destination, Destination) and destination.out == out
    assert list(tmp_path.iterdir()) == []  # no lock, no temporary file before the run


@pytest.mark.parametrize("options, error, message", [
    (RunOptions(backend="gpu"), ValueError, "unknown backend 'gpu'; available: cpu, cpu-gather, cuda"),
    (RunOptions(threads=0), ValueError, "--threads 0: expected an integer from 1"),
    (RunOptions(threads=True), ValueError, "--threads True"),
    (RunOptions(resume=True), FileNotFoundError, "--resume: .*h.nc does not exist"),
])
def test_check_run_refusals(scene, tmp_path, options, error, message):
    with pytest.raises(error, match=message):
        check_run(scene, tmp_path / "h.nc", options)
    assert list(tmp_path.iterdir()) == []


def test_check_run_refuses_outputs_that_exist_or_are_inputs(scene, tmp_path):
    out = tmp_path / "h.nc"
    out.write_bytes(b"old history")
    with pytest.raises(FileExistsError, match="--overwrite"):
        check_run(scene, out, RunOptions())
    with pytest.raises(ValueError):
        check_run(scene, out, RunOptions(summary_json=out, overwrite=True))
    assert out.read_bytes() == b"old history"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.nc"]
    path = tmp_path / "tank.toml"
    path.write_text(MINIMAL)
    from_file = load_scene(path)
    assert runner._scene_inputs(from_file) == {"scene": str(path)}
    assert runner._scene_inputs(scene) == {}  # bundled: no file of the user's
    with pytest.raises(ValueError, match="tank.toml"):
        check_run(from_file, path, RunOptions(overwrite=True))
    assert path.read_text() == MINIMAL


def test_check_run_refuses_a_run_too_long_naming_the_key(tmp_path):
    long = load_scene("dam_break_2d", end_time=1e5)
    with pytest.raises(SceneError, match="'output_interval'.* frames"):
        check_run(long, tmp_path / "h.nc", RunOptions())


def test_run_checks_before_any_work(tmp_path):
    with pytest.raises(SceneError, match="unknown scene 'no_such_scene'"):
        runner.run("no_such_scene", tmp_path / "h.nc")
    with pytest.raises(ValueError, match="unknown backend 'tpu'"):
        runner.run("dam_break_2d", tmp_path / "h.nc", backend="tpu", progress=False)
    assert list(tmp_path.iterdir()) == []


def test_make_stepper_for_each_backend(scene, monkeypatch):
    particles = build_particles(scene)
    stepper = make_stepper(scene, particles, "cpu")
    for name in ("initialise", "step", "refresh_density", "frame", "counts", "timers",
                 "kernel", "ids", "time", "step_count", "list_builds"):
        assert hasattr(stepper, name), name
    with pytest.raises(ValueError, match="unknown backend 'gpu'; available: cpu, cpu-gather, cuda"):
        make_stepper(scene, particles, "gpu")
    # CUDA where it cannot run fails at once: nothing falls back to the CPU.
    cuda = pytest.importorskip("numba.cuda")
    from solver.core import cuda_target

    monkeypatch.setattr(cuda_target, "simulator_enabled", lambda: False)
    monkeypatch.setattr(cuda, "is_available", lambda: False)
    with pytest.raises(RuntimeError, match="backend 'cuda' needs an NVIDIA GPU"):
        make_stepper(scene, particles, "cuda")


def test_a_run_on_the_cpu_gather_backend_agrees_with_the_cpu(tmp_path):
    """``backend="cpu-gather"`` (the GPU's gathers on the CPU) runs end to end through
    :func:`solver.run` and the CLI's choice, and gives the CPU's
    history to round-off: the two sum the same pair terms in another order (1e-12 of the
    fields' scale after a few steps: a gather and a scatter of ~30 terms per particle
    differ by a few eps per step: 1e-15 relative after two steps)."""
    import xarray as xr

    from solver.cli import build_parser

    assert build_parser().parse_args(["run", "dam_break_2d", "--out", "x.nc", "--backend",
                                      "cpu-gather"]).backend == "cpu-gather"
    scene = load_scene("dam_break_2d", {"spacing": 0.1, "end_time": 0.004,
                                        "output_interval": 0.002})
    paths = {b: tmp_path / f"{b}.nc" for b in ("cpu", "cpu-gather")}
    for backend, path in paths.items():
        runner.run(scene, path, backend=backend, progress=False)
    with xr.open_dataset(paths["cpu"]) as cpu, xr.open_dataset(paths["cpu-gather"]) as gather:
        assert gather.sizes == cpu.sizes and gather.sizes["obs"] == 3
        for name in ("x", "y", "vx", "vy", "density"):
            scale = float(abs(cpu[name]).max())
            assert scale > 0.0
            np.testing.assert_allclose(gather[name], cpu[name], rtol=0.0, atol=1e-12 * scale,
                                       err_msg=name)
