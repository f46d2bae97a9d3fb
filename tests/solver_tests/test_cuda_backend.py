"""The CUDA backend against the CPU backend, under numba's CUDA simulator (no GPU needed).

The simulator must be switched on before numba is imported (``NUMBA_ENABLE_CUDASIM=1``),
and the rest of the suite needs real numba compilation, so the CUDA side runs in one
subprocess (all cases together, to pay its start-up once) that saves its results to an
.npz; the CPU references run here. The simulator executes every CUDA thread as a Python
thread, so the scenes are tiny (64-100 particles) and a few steps long.

What is compared, and to what tolerance (``tests/cuda_tools/cuda_parity.py`` says why in full):

* float64 under the simulator: **exactly equal** where both backends run the same loop (the
  corrected scheme's passes, density, walls, tracers, integration). The device
  keeps the CPU's neighbour order (its cell sort is made stable) and the simulator performs
  the same IEEE operations in the same order, so any difference at all would be a
  transcription error in a kernel. The symmetric force is the exception: the CPU visits
  each fluid pair once and adds its terms to both particles
  (:func:`solver.backends.cpu.force_pass`; in the delta scheme with the density rate of
  the continuity equation), the device gathers them per particle, so
  the same terms are summed in another order: equal to :data:`ROUND_OFF` of each field's
  scale (measured: 6e-15 relative after two steps). A transcription error in one term of
  one pair would be of the order of that term. On a real GPU, fused multiply-adds and libdevice's last-bit differences make it not
  bitwise; ``cuda_parity.TOLERANCE`` (1e-9 h, 1e-9 c_s after a few steps) is what
  benchmarks/gpu_check.py asserts there, and is asserted here too.
* float32: within 1e-4 h and 1e-4 c_s. Under the simulator float32 arithmetic is NumPy's
  (float32 stays float32) while numba's CPU code promotes to float64, so results differ by
  float32 rounding (measured: ~4e-7 h).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from cuda_tools import cuda_parity

import solver
from solver.core import cuda_target
from solver.integrator import Stepper

REPO = Path(__file__).resolve().parents[2]
HAS_ADD_PARTICLES = hasattr(Stepper, "add_particles")

#: float64 agreement of the two backends where the CPU's force pass sums the same pair
#: terms in another order (module docstring), as a fraction of each field's largest value.
ROUND_OFF = 1e-12


def assert_round_off_equal(gpu, cpu, name):
    """``gpu`` equals ``cpu`` to :data:`ROUND_OFF` of the largest ``|cpu|``."""
    scale = float(np.abs(cpu).max()) or 1.0
    np.testing.assert_allclose(gpu, cpu, rtol=0.0, atol=ROUND_OFF * scale, err_msg=name)


#: Cases stepped through the stepper API here (the periodic float64 case goes through
#: solver.run instead, see RUN_OVERRIDES).
STEPPER_CASES = ["dam_break_2d", "taylor_green_2d_float32", "dam_break_2d_delta",
                 "taylor_green_2d_delta", "dam_break_2d_corrected",
                 "taylor_green_2d_corrected", "lid_driven_cavity_corrected"] + (
    ["taylor_green_2d_tracers"] if HAS_ADD_PARTICLES else [])

#: Taylor-Green through solver.run: fixed dt, two steps, frames at 0, dt and 2 dt.
RUN_OVERRIDES = {"spacing": 0.125, "neighbours": 16, "numerics.dt": 1e-3, "end_time": 2e-3,
                 "output_interval": 1e-3}


#: An open box (no walls, no periodicity) with a fast uniform stream: particles escape, in
#: the first step with the paper's scheme (the scene itself declares the corrected one).
ESCAPE_OVERRIDES = {"spacing": 0.125, "neighbours": 16, "domain.periodic": [False, False],
                    "numerics.scheme": "paper",
                    "block.0.velocity_field": "uniform", "block.0.velocity": [100.0, 0.0],
                    "block.0.pressure": "zero", "end_time": 1.0, "output_interval": 1.0,
                    "numerics.shifting": 0.0}  # the CFL limit, not the shifting one, sets dt


def escape_message(backend):
    """The SimulationError of stepping the ESCAPE_OVERRIDES scene, and the state after."""
    from solver.geometry import build_particles
    from solver.integrator import SimulationError
    from solver.runner import make_stepper

    scene = solver.load_scene("taylor_green_2d", ESCAPE_OVERRIDES)
    stepper = make_stepper(scene, build_particles(scene), backend)
    stepper.initialise()
    x0 = stepper.frame()[-4]
    with pytest.raises(SimulationError) as err:
        for _ in range(5):
            stepper.step(1.0)
    x1 = stepper.frame()[-4]
    return str(err.value), err.value.step, stepper.step_count, bool((x0 == x1).all())


def simulator_env():
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    # The repository (solver) and tests/ (cuda_tools, which the package does not install).
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(REPO / "tests"),
                                         env.get("PYTHONPATH", "")])
    return env


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """Run every CUDA case under the simulator in one subprocess."""
    tmp = tmp_path_factory.mktemp("cuda_sim")
    npz, history, escape = tmp / "cuda.npz", tmp / "tg_cuda.nc", tmp / "escape.json"
    script = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        import solver
        from cuda_tools import cuda_parity
        from test_cuda_backend import escape_message
        cuda_parity.main([{str(npz)!r}, *{STEPPER_CASES!r}])
        scene = solver.load_scene("taylor_green_2d", {RUN_OVERRIDES!r})
        solver.run(scene, {str(history)!r}, backend="cuda", progress=False)
        with open({str(escape)!r}, "w") as f:
            json.dump(escape_message("cuda"), f)
    """)
    proc = subprocess.run([sys.executable, "-c", script], env=simulator_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, f"simulated CUDA run failed:\n{proc.stdout}\n{proc.stderr}"
    return cuda_parity.load(npz), history, json.loads(escape.read_text())


@pytest.mark.parametrize("case", STEPPER_CASES)
def test_parity_with_cpu(simulated, case):
    gpu = simulated[0][case]
    cpu = cuda_parity.run_case(case, "cpu")
    verdict = cuda_parity.compare(cpu, gpu)
    assert int(gpu["steps"]) == cuda_parity.CASES[case][2]
    assert verdict["ok"], verdict
    if str(cpu["precision"]) == "float64":
        # The corrected scheme's loops are the same on both: bitwise; the symmetric force
        # sums in another order on the CPU: round-off (module docstring).
        same = (np.testing.assert_array_equal if case.endswith("_corrected")
                else lambda g, c, name: assert_round_off_equal(g, c, name))
        for name in ("position", "velocity", "density"):
            same(gpu[name], cpu[name], name)
        assert int(gpu["list_builds"]) == int(cpu["list_builds"])
    else:
        assert gpu["position"].dtype == np.float32
        assert verdict["position_error_h"] > 0.0  # float32 really ran in float32 storage


#: The float64 cases, whose whole run the CPU's parity mode gives bit for bit (float32
#: differs by the simulator's NumPy float32 rounding, module docstring).
GATHER_CASES = [case for case in STEPPER_CASES if not case.endswith("float32")]


@pytest.mark.parametrize("case", GATHER_CASES)
def test_cpu_gather_mode_gives_the_simulator_bits(simulated, case, monkeypatch):
    """The CPU with the device's gathers (backend "cpu-gather", solver.backends.cpu_gather)
    runs the same operations in the same order as the simulator: every scheme's run is
    bitwise the GPU's, steps and list builds included."""
    import solver.runner

    monkeypatch.setattr(solver.runner, "BACKENDS", (*solver.runner.BACKENDS, "cpu-gather"))
    gpu = simulated[0][case]
    cpu = cuda_parity.run_case(case, "cpu-gather")
    for name in ("position", "velocity", "density", "pressure", "time"):
        np.testing.assert_array_equal(gpu[name], cpu[name], err_msg=f"{case}: {name}")
    assert int(gpu["steps"]) == int(cpu["steps"]) == cuda_parity.CASES[case][2]
    assert int(gpu["list_builds"]) == int(cpu["list_builds"])


def test_run_writes_the_same_history(simulated, tmp_path):
    """solver.run(backend="cuda"): periodic axes, laminar viscosity, shifting, frames."""
    import flowstruct

    history = simulated[1]
    scene = solver.load_scene("taylor_green_2d", RUN_OVERRIDES)
    solver.run(scene, tmp_path / "tg_cpu.nc", backend="cpu", progress=False)
    with flowstruct.open_history(history) as gpu, \
            flowstruct.open_history(tmp_path / "tg_cpu.nc") as cpu:
        assert gpu.sizes["time"] == cpu.sizes["time"] == 3
        for name in ("position", "velocity", "density", "pressure"):
            assert_round_off_equal(gpu[name].values, cpu[name].values, name)
        assert np.ptp(gpu["velocity"].values[-1]) > 0.1  # the vortices really are in it


def test_escape_raises_the_same_error(simulated):
    """A particle leaving a closed domain: the same SimulationError (message, step) as the
    CPU backend, and the state left at the last good step (here the initial one)."""
    message, step, steps_done, unchanged = simulated[2]
    assert "left the domain" in message
    assert (message, step, steps_done) == escape_message("cpu")[:3]
    assert unchanged


# ---- failing fast without a GPU (in this process: no simulator) ------------------------------


def _tiny_scene():
    scene, _ = cuda_parity.load_case("taylor_green_2d")
    return scene


def test_no_gpu_fails_at_construction(monkeypatch):
    from numba import cuda

    from solver.geometry import build_particles
    from solver.runner import make_stepper

    monkeypatch.setattr(cuda_target, "simulator_enabled", lambda: False)
    monkeypatch.setattr(cuda, "is_available", lambda: False)
    scene = _tiny_scene()
    with pytest.raises(RuntimeError, match="needs an NVIDIA GPU") as err:
        make_stepper(scene, build_particles(scene), "cuda")
    assert 'pip install ".[cuda]"' in str(err.value)
    assert "NUMBA_ENABLE_CUDASIM=1" in str(err.value)


def test_no_numba_cuda_package_fails_with_install_hint(monkeypatch):
    import numba

    from solver.backends import cuda as backend

    monkeypatch.delattr(numba, "cuda", raising=False)
    monkeypatch.setitem(sys.modules, "numba.cuda", None)
    with pytest.raises(RuntimeError, match="CUDA target, which is not installed") as err:
        backend.require_cuda()
    assert 'pip install ".[cuda]"' in str(err.value)


def test_run_with_cuda_fails_before_writing(monkeypatch, tmp_path):
    from numba import cuda


    monkeypatch.setattr(cuda_target, "simulator_enabled", lambda: False)
    monkeypatch.setattr(cuda, "is_available", lambda: False)
    out = tmp_path / "never.nc"
    with pytest.raises(RuntimeError, match="backend 'cuda'"):
        solver.run(_tiny_scene(), out, backend="cuda", progress=False)
    assert not out.exists()


# ---- slower: 3D and the GPU check script under the simulator ----------------------------------


@pytest.mark.slow
def test_parity_3d_with_walls(tmp_path):
    npz = tmp_path / "cuda3d.npz"
    proc = subprocess.run([sys.executable, "-m", "cuda_tools.cuda_parity", str(npz),
                           "still_water_3d"], env=simulator_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    gpu = cuda_parity.load(npz)["still_water_3d"]
    cpu = cuda_parity.run_case("still_water_3d", "cpu")
    assert cuda_parity.compare(cpu, gpu)["ok"]
    assert_round_off_equal(gpu["position"], cpu["position"], "position")


INLET_OVERRIDES = {"spacing": 0.2, "wall.0.upper": [2.0, 2.4], "wall.0.layers": 1,
                   "domain.lower": [-0.7, -0.7], "domain.upper": [2.7, 3.2],
                   "inlet.centre": [1.5, 1.6], "inlet.direction": [0.0, -1.0],
                   "inlet.diameter": 0.4, "inlet.speed": 4.0, "inlet.close_time": 0.008,
                   "numerics.dt": 2e-3, "end_time": 0.01, "output_interval": 0.005}


@pytest.mark.slow
def test_inlet_run_matches_cpu(tmp_path):
    """solver.run with an inlet (add_particles, rows_of_kind, set_kind on the device):
    the CUDA history equals the CPU one to round-off under the simulator (~30 s)."""
    import flowstruct

    try:
        scene = solver.load_scene("dam_break_2d", INLET_OVERRIDES)
    except solver.SceneError as exc:  # a solver without inlets
        pytest.skip(f"no inlet support: {exc}")
    script = (f"import solver; solver.run(solver.load_scene('dam_break_2d', "
              f"{INLET_OVERRIDES!r}), {str(tmp_path / 'gpu.nc')!r}, backend='cuda', "
              f"progress=False)")
    proc = subprocess.run([sys.executable, "-c", script], env=simulator_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    solver.run(scene, tmp_path / "cpu.nc", backend="cpu", progress=False)
    with flowstruct.open_history(tmp_path / "gpu.nc") as gpu, \
            flowstruct.open_history(tmp_path / "cpu.nc") as cpu:
        assert gpu.sizes["particle"] == cpu.sizes["particle"] > 86  # the inlet's particles
        for name in ("position", "velocity", "density", "pressure"):
            assert_round_off_equal(gpu[name].values, cpu[name].values, name)


TRACER_OVERRIDES = dict(RUN_OVERRIDES, **{"tracers.radius": 0.3, "tracers.core": [0.25, 0.25],
                                           "tracers.start": 1e-3})


@pytest.mark.slow
def test_tracer_run_matches_cpu(tmp_path):
    """solver.run with tracers seeded mid-run (rows_of_kind, ids_of, add_particles on the
    device): the CUDA history equals the CPU one to round-off under the simulator."""
    import flowstruct

    try:
        scene = solver.load_scene("taylor_green_2d", TRACER_OVERRIDES)
    except solver.SceneError as exc:  # a solver without tracers
        pytest.skip(f"no tracer support: {exc}")
    script = (f"import solver; solver.run(solver.load_scene('taylor_green_2d', "
              f"{TRACER_OVERRIDES!r}), {str(tmp_path / 'gpu.nc')!r}, backend='cuda', "
              f"progress=False)")
    proc = subprocess.run([sys.executable, "-c", script], env=simulator_env(), cwd=REPO,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    solver.run(scene, tmp_path / "cpu.nc", backend="cpu", progress=False)
    with flowstruct.open_history(tmp_path / "gpu.nc") as gpu, \
            flowstruct.open_history(tmp_path / "cpu.nc") as cpu:
        assert int((cpu.kind.values == 2).sum()) > 3
        np.testing.assert_array_equal(gpu.kind.values, cpu.kind.values)
        for name in ("position", "velocity", "density", "pressure"):
            assert_round_off_equal(gpu[name].values, cpu[name].values, name)


@pytest.mark.slow
def test_gpu_check_runs_tiny():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "gpu_check.py"), "--tiny"],
                          env=simulator_env(), cwd=REPO, capture_output=True, text=True,
                          timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "parity" in proc.stdout and "pair interactions/s" in proc.stdout


# ---- flowstruct's backend="cuda" (VGT, smoothing, invariants) ---------------------------------

FLOWSTRUCT_SCRIPT = """
import sys
import numpy as np
import flowstruct

rng = np.random.default_rng(7)
dx = 0.1
g = np.arange(5) * dx
x = np.stack(np.meshgrid(g, g, g[:4], indexing="ij"), -1).reshape(-1, 3)
x = x + rng.uniform(-0.2, 0.2, x.shape) * dx
v = np.stack([np.sin(3 * x[:, 1]), x[:, 0] * x[:, 2], np.cos(2 * x[:, 0])], -1)
kind = np.where(x[:, 2] < 0.05, 1, 0)
rho = np.full(len(x), 1000.0)
ds = flowstruct.from_arrays(x, v, 1000.0 * dx**3, rho, 1.2 * dx, kind=kind)
out = {}
for backend in ("cpu", "cuda"):
    A = flowstruct.velocity_gradient(ds, backend=backend)
    S = flowstruct.smooth_vgt(A, ds, 0.5, iterations=2, backend=backend)
    inv = flowstruct.invariants(S, backend=backend)
    inv2 = flowstruct.invariants(S.isel(i=[0, 1], j=[0, 1]), compressible=False,
                                 backend=backend)
    out[backend + "/A"] = A.values
    out[backend + "/valid"] = A.vgt_valid.values
    out[backend + "/S"] = S.values
    for name in ("P", "Q", "R", "Delta"):
        out[backend + "/" + name] = inv[name].values
    out[backend + "/Delta2d"] = inv2["Delta"].values
np.savez(sys.argv[1], **out)
"""


def test_flowstruct_cuda_backend_matches_cpu(tmp_path):
    """VGT (eq. 27 + correction), smoothing (eq. 28) and invariants with backend="cuda"
    under the simulator: the same sums in the same order, so bitwise equal to the CPU."""
    npz = tmp_path / "flowstruct.npz"
    script = tmp_path / "fs.py"
    script.write_text(FLOWSTRUCT_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(npz)], env=simulator_env(),
                          cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    res = np.load(npz)
    assert np.isfinite(res["cpu/A"]).sum() > 0.5 * res["cpu/A"].size  # fluid rows computed
    assert res["cpu/valid"].any()
    for key in ("A", "valid", "S", "P", "Q", "R", "Delta", "Delta2d"):
        np.testing.assert_array_equal(res[f"cuda/{key}"], res[f"cpu/{key}"], err_msg=key)


def test_flowstruct_cuda_backend_fails_fast(monkeypatch):
    from numba import cuda

    import flowstruct

    monkeypatch.setattr(cuda_target, "simulator_enabled", lambda: False)
    monkeypatch.setattr(cuda, "is_available", lambda: False)
    ds = flowstruct.from_arrays(np.zeros((3, 2)), np.zeros((3, 2)), 1.0, np.ones(3), 0.1)
    with pytest.raises(RuntimeError, match="needs an NVIDIA GPU"):
        flowstruct.velocity_gradient(ds, backend="cuda")
    with pytest.raises(ValueError, match="backend must be one of"):
        flowstruct.velocity_gradient(ds, backend="gpu")
