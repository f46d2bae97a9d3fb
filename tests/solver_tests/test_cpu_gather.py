"""The CPU's parity mode (solver.backends.cpu_gather): the device's gathers on the CPU.

- its three passes (forces and XSPH, the delta scheme's density rate, the summation
  density) give the CUDA kernels' results under the simulator, on a disordered dam break
  with walls and gravity, every optional pair term on (to the few float64 epsilons of the
  largest value that test_pair_terms.PASS_TOLERANCE_EPS says; bitwise when the caches
  agree);
- :class:`CpuGatherOps` holds a full list (each fluid pair in both rows: twice the half
  list's entries in a periodic box of fluid), runs the density rate in its own pass, and a
  step on it equals the CPU's default step to round-off (1e-12 of each field's largest
  value: the same terms summed in another order).
"""

from __future__ import annotations

import numpy as np
import pytest
from _cudasim import run_simulated
from test_pair_terms import PASS_TOLERANCE_EPS, developed_state, records

import solver
from solver.backends import cpu_gather
from solver.geometry import build_particles
from solver.integrator import Stepper

SIMULATED = """
from test_pair_terms import records
from solver.backends import cuda_kernels as k

s = dict(np.load(STATE))
r = records(s, transposed=True)
n, dim = s["position"].shape
acc, xsph, drho = np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n)
k.launch(k.force_pass, n, r["particles"], r["kernel"], r["terms"], r["neighbours"], acc, xsph)
k.launch(k.continuity_pass, n, r["particles"], r["fluid"], r["kernel"], r["diffusion"],
         r["neighbours"], drho)
k.launch(k.density_pass, n, r["particles"], r["fluid"], r["kernel"], r["neighbours"])
np.savez(OUT, acceleration=acc, xsph=xsph, drho=drho, density=r["particles"].density,
         pressure=r["particles"].pressure)
"""


def gathered_on_the_cpu(s):
    r = records(s)
    n, dim = s["position"].shape
    rows = np.arange(n)
    acc, xsph, drho = np.zeros((n, dim)), np.zeros((n, dim)), np.zeros(n)
    cpu_gather.force_pass(r["particles"], r["kernel"], r["terms"], r["neighbours"], acc, xsph,
                          rows)
    cpu_gather.continuity_pass(r["particles"], r["fluid"], r["kernel"], r["diffusion"],
                               r["neighbours"], drho, rows)
    cpu_gather.density_pass(r["particles"], r["fluid"], r["kernel"], r["neighbours"], rows)
    return dict(acceleration=acc, xsph=xsph, drho=drho, density=r["particles"].density,
                pressure=r["particles"].pressure)


def test_the_gathers_give_the_simulators_results(tmp_path):
    s = developed_state("dam_break_2d", seed=5)
    assert np.any(s["gravity"]) and np.any(s["kind"] != 0)  # walls and gravity in it
    np.savez(tmp_path / "state.npz", **s)
    gpu = run_simulated(f"STATE = {str(tmp_path / 'state.npz')!r}\n" + SIMULATED,
                        tmp_path / "gpu.npz")
    cpu = gathered_on_the_cpu(s)
    assert set(gpu) == set(cpu)
    for name in sorted(cpu):
        scale = np.abs(cpu[name]).max()
        assert scale > 0.0, name
        np.testing.assert_allclose(gpu[name], cpu[name], rtol=0.0,
                                   atol=PASS_TOLERANCE_EPS * np.finfo(float).eps * scale,
                                   err_msg=name)


#: 64 particles, periodic, all fluid.
TINY = {"spacing": 0.125, "neighbours": 16}


def stepper(backend, **overrides):
    scene = solver.load_scene("taylor_green_2d", dict(TINY, **overrides))
    return Stepper(scene, build_particles(scene), backend)


def test_the_gather_ops_hold_a_full_list():
    paper = {"numerics.scheme": "paper", "numerics.shifting": 0.0}
    half, full = stepper("cpu", **paper), stepper("cpu-gather", **paper)
    assert half.ops.half_list and not full.ops.half_list
    assert full.ops.device_name == "CPU (gather)" and not full.ops.fuses_continuity
    for s in (half, full):
        s.initialise()
    np.testing.assert_array_equal(full.position, half.position)  # the same sorted state
    assert full._count.sum() == 2 * half._count.sum()


def test_a_step_equals_the_default_cpu_step_to_round_off():
    """The delta scheme: the gather runs its continuity stage, the default fuses it into
    the force pass; one step later the states agree to round-off."""
    gather, default = stepper("cpu-gather", **{"numerics.scheme": "delta"}), \
        stepper("cpu", **{"numerics.scheme": "delta"})
    assert "continuity" in dict(gather.stages) and "continuity" not in dict(default.stages)
    for s in (gather, default):
        s.initialise()
        s.step(1.0)
    assert gather.time == pytest.approx(default.time, rel=1e-12)
    for name in ("position", "velocity", "density", "_drho"):
        g, d = getattr(gather, name), getattr(default, name)
        scale = np.abs(d).max()
        assert scale > 0.0, name
        np.testing.assert_allclose(g, d, rtol=0.0, atol=1e-12 * scale, err_msg=name)
