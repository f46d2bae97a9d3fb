"""One stepper over a backend interface (solver.integrator, solver.backends.ops).

- both backends implement every method of :class:`solver.backends.ops.StepperOps` with its
  signature, and the interface documents each;
- no backend module imports the stepper (the arrows run down: stepper -> backends -> ops);
- a step of the CPU backend and of the CUDA one under numba's simulator agree (the
  "corrected" scheme runs the same loops on both: bitwise).
"""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from test_architecture import imported_modules

from solver.backends import cuda, make_ops
from solver.backends.cpu_gather import CpuGatherOps
from solver.backends.cpu_ops import CpuOps
from solver.backends.ops import StepperOps
from solver.integrator import Stepper

ROOT = Path(__file__).resolve().parents[2]
BACKENDS = (CpuOps, cuda.CudaOps, CpuGatherOps)


def interface_methods():
    return {name: member for name, member in vars(StepperOps).items()
            if inspect.isfunction(member) and not name.startswith("_")}


def test_the_interface_documents_every_method():
    methods = interface_methods()
    assert len(methods) >= 30
    undocumented = [name for name, member in methods.items() if not inspect.getdoc(member)]
    assert not undocumented


@pytest.mark.parametrize("ops", BACKENDS, ids=lambda c: c.__name__)
def test_each_backend_implements_the_interface_with_its_signatures(ops):
    for name, member in interface_methods().items():
        assert hasattr(ops, name), f"{ops.__name__} lacks {name}"
        assert inspect.signature(getattr(ops, name)) == inspect.signature(member), name
    assert isinstance(ops.fuses_continuity, bool)


@pytest.mark.parametrize("path", sorted((ROOT / "solver/backends").glob("*.py")),
                         ids=lambda p: p.name)
def test_no_backend_imports_the_stepper(path):
    """A backend may import the core and the other backend modules, nothing above."""
    up = [m for m in imported_modules(path) if m.startswith("solver.")
          and not m.startswith(("solver.core", "solver.backends"))]
    assert not up, f"{path.name} imports {up}"


def test_no_backend_subclasses_the_stepper():
    for ops in BACKENDS:
        assert not issubclass(ops, Stepper)
    assert Stepper.__mro__ == (Stepper, object)


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="unknown backend 'tpu'"):
        make_ops("tpu", None, None)


def test_the_state_is_the_backends():
    """The stepper reads its arrays from its ops: writing one through the stepper writes
    the backend's (tests and solver.resume do)."""
    import solver
    from solver.geometry import build_particles

    scene = solver.load_scene("taylor_green_2d", {"spacing": 0.125, "neighbours": 16})
    stepper = Stepper(scene, build_particles(scene))
    assert isinstance(stepper.ops, CpuOps)
    for name in ("position", "velocity", "density", "mass", "acceleration"):
        assert getattr(stepper, name) is getattr(stepper.ops, name)
    stepper.initialise()
    stepper.density[:] = 7.0
    assert np.all(stepper.ops.density == 7.0)
    with pytest.raises(AttributeError):
        stepper.no_such_attribute  # noqa: B018


#: One step of the corrected scheme on 64 particles (walls-free, periodic, shifting).
CASE = "taylor_green_2d_corrected"


def test_a_simulated_cuda_step_equals_the_cpu_step(tmp_path):
    """One step on the CUDA backend under the simulator and on the CPU: the same bits (the
    corrected scheme's passes are the same loops on both, tests/cuda_tools/cuda_parity.py)."""
    from cuda_tools import cuda_parity

    npz = tmp_path / "one_step.npz"
    script = textwrap.dedent(f"""
        from cuda_tools import cuda_parity
        cuda_parity.save({str(npz)!r}, {{"c": cuda_parity.run_case({CASE!r}, "cuda", 1)}})
    """)
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "tests"),
                                         env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    gpu = cuda_parity.load(npz)["c"]
    cpu = cuda_parity.run_case(CASE, "cpu", 1)
    assert int(gpu["steps"]) == int(cpu["steps"]) == 1
    for name in ("position", "velocity", "density", "pressure", "time"):
        np.testing.assert_array_equal(gpu[name], cpu[name], err_msg=name)
    assert np.ptp(cpu["velocity"]) > 0.1  # the vortices are really in it
