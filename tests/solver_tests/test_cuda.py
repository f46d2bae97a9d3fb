"""The CUDA backend's StepperOps (solver.backends.cuda.CudaOps) under numba's simulator,
against the CPU's parity mode (CpuGatherOps: the same gathers on a full list), on the 13
particles of every kind of test_cpu_ops.py.

One sequence of calls (:func:`sequence`: sort, list, the delta scheme's passes, the
predictor-corrector's updates and checks, swaps, growth in place and beyond the capacity,
a kind change) runs on both backends; the device's runs in one child process.

- the storage order and everything read back by id are equal, bit for bit;
- each particle's list is the CPU's (a wall's is the same set: the device searches, the
  CPU transposes the fluid's wall entries, solver.core.neighbours.build_neighbour_list),
  and the capacity grows alike;
- the passes and updates agree to 1e-12 of each field's largest value (the walls' sums
  run in another order across the periodic seam, test_backends_cuda_kernels.py);
- growth keeps the old rows, appends in place while the capacity lasts, and the swaps
  carry the arrays' storage with them.
"""

from __future__ import annotations

import numpy as np
import pytest
from _cudasim import run_simulated
from test_cpu_ops import H, ops_of, rows, terms

from solver.backends.cpu_gather import CpuGatherOps
from solver.core.schema import KIND_BOUNDARY

DT = 1e-3

#: The list's reach: a grid of 5 x 5 cells, whose scans fit one block of the simulator's
#: 32 threads (two levels of blocks cost it seconds; test_backends_cuda_kernels has them).
REACH = 0.4


def snapshot(ops, out, prefix, *names):
    for name in names:
        out[f"{prefix}/{name}"] = np.array(ops.to_host(getattr(ops, name)))


def sequence(ops):
    """The calls both backends make; host copies of what they give, by name."""
    out = {"n_ids": ops.host_ids().copy(), "n_kind": ops.host_kind().copy()}
    ops.sort_by_cell(True)
    snapshot(ops, out, "sorted", "position", "velocity", "ids", "kind", "density")
    ops.neighbours(ops.position)
    out["count"], out["capacity"] = ops.to_host(ops.count).copy(), np.array(ops.capacity)
    nbr = ops.to_host(ops.nbr)
    out["nbr"] = nbr if nbr.shape[0] == out["count"].size else nbr.T  # rows: particles
    t = terms(False)
    t = t._replace(fluid=t.fluid._replace(gravity=ops.load_gravity(t.fluid.gravity)))
    x, v = ops.position, ops.velocity
    for stage in ("summation_density", "walls", "continuity", "forces"):
        getattr(ops, stage)(x, v, t)
    ops.add_gravity(t)
    snapshot(ops, out, "rhs", "density", "pressure", "mass", "acceleration", "xsph", "drho")
    ops.advance(x, v, 0.5 * DT, (ops.x_half, ops.v_half))
    out["escaped_half"] = np.array(ops.wrap_and_check(ops.x_half))
    ops.swap("density", "rho_n")
    ops.advance_density(ops.rho_n, ops.drho, 0.5 * DT, ops.density)
    ops.extrapolate(x, v, (ops.x_half, ops.v_half), (ops.x0, ops.v0))
    out["checks"] = np.array(ops.check_state(ops.x0, ops.v0), dtype=float)
    out["limits"] = np.array(ops.step_limits(ops.velocity), dtype=float)
    out["moved"] = np.array(ops.max_displacement(ops.x0))
    out["pairs"] = np.array(ops.pair_count(ops.position, H))
    snapshot(ops, out, "step", "x_half", "v_half", "x0", "v0", "density", "rho_n")
    ops.swap("position", "x0")
    ops.swap("velocity", "v0")
    extra = rows(seed=3)
    for batch in (slice(0, 2), slice(2, 4)):  # beyond the capacity, then within it
        ops.grow(type(extra)(*(np.asarray(f)[batch] for f in extra)))
    snapshot(ops, out, "grown", "position", "velocity", "density", "rho_n", "acceleration",
             "ids")
    ops.set_kind(np.array([0, 14]), KIND_BOUNDARY)
    out["kind"] = ops.host_kind().copy()
    out["positions_of"] = ops.positions_of(np.array([3, 1, 15]))
    ops.sort_by_cell(False)
    snapshot(ops, out, "resorted", "position", "ids", "kind")
    out["host_ids"] = ops.host_ids().copy()
    return out


SCRIPT = """
from test_cuda import REACH, sequence
from test_cpu_ops import ops_of, rows
from solver.backends.cuda import CudaOps

ops = ops_of(CudaOps, continuity=True, radius=REACH)
out = sequence(ops)
out["device_name"] = np.array(ops.device_name)
out["memory_info"] = np.array(ops.memory_info() is None)
# growth within the capacity writes into the same storage
base, extra = ops._bases["position"], rows(4)
ops.grow(type(extra)(*(np.asarray(f)[:1] for f in extra)))
out["in_place"] = np.array(ops._bases["position"] is base)
np.savez(OUT, **out)
"""


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    gpu = run_simulated(SCRIPT, tmp_path_factory.mktemp("cuda_ops") / "gpu.npz")
    return sequence(ops_of(CpuGatherOps, continuity=True, radius=REACH)), gpu


def test_the_simulator_is_the_device(both):
    _, gpu = both
    assert str(gpu["device_name"]) == "CUDA simulator"
    assert bool(gpu["memory_info"])  # no device memory to report
    assert bool(gpu["in_place"])


EXACT = ("n_ids", "n_kind", "sorted/position", "sorted/velocity", "sorted/ids",
         "sorted/kind", "sorted/density", "count", "capacity", "escaped_half", "kind",
         "positions_of", "resorted/position", "resorted/ids", "resorted/kind", "host_ids",
         "grown/ids")


@pytest.mark.parametrize("name", EXACT)
def test_the_storage_and_what_is_read_back_are_the_cpus(both, name):
    cpu, gpu = both
    np.testing.assert_array_equal(gpu[name], cpu[name])
    assert gpu[name].dtype == cpu[name].dtype


def test_each_list_is_the_cpus(both):
    cpu, gpu = both
    kind, count = cpu["sorted/kind"], cpu["count"]
    assert count.max() > 4 and int(gpu["capacity"]) >= count.max()  # grown from 4
    for a in range(count.size):
        device, host = gpu["nbr"][a, :count[a]], cpu["nbr"][a, :count[a]]
        if kind[a] == KIND_BOUNDARY:
            np.testing.assert_array_equal(np.sort(device), np.sort(host))
        else:
            np.testing.assert_array_equal(device, host)


ROUND_OFF = ("rhs/density", "rhs/pressure", "rhs/mass", "rhs/acceleration", "rhs/xsph",
             "rhs/drho", "step/x_half", "step/v_half", "step/x0", "step/v0", "step/density",
             "step/rho_n", "grown/position", "grown/velocity", "grown/density",
             "grown/rho_n", "grown/acceleration", "checks", "limits", "moved")


@pytest.mark.parametrize("name", ROUND_OFF)
def test_the_passes_and_updates_agree_to_round_off(both, name):
    cpu, gpu = both
    scale = np.abs(cpu[name]).max()
    assert scale > 0.0
    np.testing.assert_allclose(gpu[name], cpu[name], rtol=0.0, atol=1e-12 * scale)


def test_the_pair_count_is_the_full_lists(both):
    cpu, gpu = both
    assert int(gpu["pairs"]) == int(cpu["pairs"]) > 0


def test_growth_keeps_the_old_rows(both):
    cpu, _ = both
    n = cpu["count"].size
    extra = rows(seed=3)
    np.testing.assert_array_equal(cpu["grown/ids"][n:], extra.ids[:4])
    np.testing.assert_array_equal(cpu["grown/position"][:n], cpu["step/x0"])
    np.testing.assert_array_equal(cpu["grown/rho_n"][:n], cpu["step/rho_n"])
    np.testing.assert_array_equal(cpu["grown/density"][:n], cpu["step/density"])
    assert not np.any(cpu["grown/acceleration"][n:]) and not np.any(cpu["grown/rho_n"][n:])
