"""One stepper over a backend interface (solver.integrator, solver.backends.ops).

- (that both backends implement every method of :class:`solver.backends.ops.StepperOps`
  with its signature, and the interface documents each, is in test_ops.py);
- no backend module imports the stepper (the arrows run down: stepper -> backends -> ops;
  that none subclasses it, and that the stepper's state is its backend's, is in
  test_integrator.py);
- a step of the CPU backend and of the CUDA one under numba's simulator agree (the
  "corrected" scheme runs the same loops on both: bitwise).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from test_architecture import imported_modules

from solver.backends import make_ops

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("path", sorted((ROOT / "solver/backends").glob("*.py")),
                         ids=lambda p: p.name)
def test_no_backend_imports_the_stepper(path):
    """A backend may import the core and the other backend modules, nothing above."""
    up = [m for m in imported_modules(path) if m.startswith("solver.")
          and not m.startswith(("solver.core", "solver.backends"))]
    assert not up, f"{path.name} imports {up}"


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="unknown backend 'tpu'"):
        make_ops("tpu", None, None)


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
