"""The CUDA kernels (solver.backends.cuda_kernels), launched one by one under numba's
simulator on 32 particles of every kind (one block of the simulator's 32 threads),
against numpy and the CPU's loops.

- the prefix sum (over two levels of blocks: the 43 cells), the cell sort (per-cell
  counts by atomics, the scan, the scatter and the per-cell insertion sort) giving
  numpy's stable order;
- the neighbour list: each particle's list is the CPU's, in the same order (stored
  transposed; a wall's is the same set), and the largest count is reported; the pair
  count is the brute-force one;
- the permutation and the row gather;
- the reductions (|v|max and |a|max with the non-finite flag, the first escaped row by an
  atomic min, the largest displacement);
- thread shells: the integration updates and a few pass shells from
  :data:`THREAD_SHELLS` give the CPU loops' bits (the same body, the same order).

The simulator runs in one child process (tests/solver_tests/_cudasim.py); the table of
thread shells and the result slots are checked here, without it.
"""

from __future__ import annotations

import numpy as np
import pytest
from _cudasim import run_simulated

from solver.backends import cpu, cuda_kernels
from solver.backends.passes import (
    Correction,
    FluidTerms,
    KernelTerms,
    NeighbourList,
    Particles,
)
from solver.core.neighbours import make_grid, neighbour_list
from solver.core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

LOWER, UPPER, PERIODIC, RADIUS, H = [0.0, 0.0], [1.0, 1.0], [True, False], 0.3, 0.12
KERNEL = KernelTerms(0, H, 7.0 / (4 * np.pi * H * H), 7.0 / (4 * np.pi * H**3))
FLUID = FluidTerms(1000.0, 1000.0 * 100 / 7, 7.0, 0.0, False, 10.0, 1e-5,
                   np.array([0.0, -9.81, 0.0]))
DT = 0.01


def state():
    """32 particles: 24 fluid, 4 walls along the bottom, 2 tracers, 2 inlet particles."""
    rng = np.random.default_rng(11)
    kind = np.array([KIND_FLUID] * 24 + [KIND_BOUNDARY] * 4 + [KIND_TRACER] * 2
                    + [KIND_INLET] * 2, dtype=np.int8)
    n = kind.size
    x = np.column_stack([rng.uniform(0, 1, n), rng.uniform(0.1, 0.9, n)])
    x[kind == KIND_BOUNDARY, 1] = 0.05
    density = 1000.0 + rng.uniform(-5, 5, n)
    pressure = FLUID.tait_b * ((density / 1000.0) ** 7 - 1)
    x1 = x + rng.uniform(-0.02, 0.02, x.shape)
    x1[3, 0] += 1.0  # across the periodic seam: still 0.02 at most
    escaping = x.copy()
    escaping[[7, 12], 1] = [1.5, -0.5]
    escaping[9, 0] = 1.25  # wraps
    v = rng.uniform(-1, 1, (n, 2))
    v[4] = [np.nan, 0.0]
    return dict(x=x, v=v, a=rng.uniform(-9, 9, (n, 2)), kind=kind, mass=np.full(n, 0.01),
                density=density, pressure=pressure, sound=np.full(n, 10.0),
                pressure_term=pressure / density**2, x1=x1, escaping=escaping,
                rows=np.array([5, 0, 31, 17], dtype=np.int32))


SCRIPT = f"""
from numba import cuda
from solver.backends import cuda_kernels as k
from solver.backends.passes import Correction, FluidTerms, KernelTerms, NeighbourList
from solver.backends.passes import Particles
from solver.core.neighbours import CellList, make_grid

s = dict(np.load(STATE))
x, kind, n = s["x"], s["kind"], s["x"].shape[0]
g = make_grid({LOWER!r}, {UPPER!r}, {PERIODIC!r}, {RADIUS!r})
out = {{}}

cells = g.total_cells
cell, order = cuda.device_array(n, np.int32), cuda.device_array(n, np.int32)
start, fluid = (cuda.to_device(np.zeros(cells + 1, np.int32)) for _ in range(2))
fill = cuda.to_device(np.zeros(cells, np.int32))
k.launch(k.bin_and_count, n, x, g.lower, g.cell_size, g.ncell, kind, cell, start, fluid)
scan = k.Scan(cells + 1)
scan(start)
scan(fluid)
k.launch(k.scatter, n, cell, start, fill, order)
k.launch(k.sort_runs, cells, order, start)
for name, a in (("cell", cell), ("cell_start", start), ("fluid_in_cell", fluid),
                ("order", order)):
    out[name] = a.copy_to_host()

nbr, count = np.zeros((33, n), np.int32), np.zeros(n, np.int32)
result = k.result_reset()
k.launch(k.build_neighbour_list, n, x, kind, order, CellList(cell, start, fluid, g.ncell,
         g.periodic, g.length), {RADIUS!r}, nbr, count, result)
k.launch(k.count_pairs, n, x, kind, nbr, count, g.periodic, g.length, {H!r}, result)
out.update(nbr=nbr, count=count, needed=result[k.R_NEEDED], pairs=result[k.R_PAIRS])

fields = (x, s["v"], s["mass"], s["density"], s["pressure"], s["sound"], s["pressure_term"],
          np.arange(n, dtype=np.int64) + 100, kind)
targets = tuple(np.zeros_like(f) for f in fields)
k.launch(k.permute_state, n, out["order"], fields, targets)
for i, t in enumerate(targets):
    out[f"permuted_{{i}}"] = t
rows = s["rows"]
out["gathered"] = np.zeros((rows.size, 2))
k.launch(k.gather_rows_2d, rows.size, rows, x, out["gathered"])

result = k.result_reset()
k.launch(k.step_limits, n, s["v"], s["a"], kind, result)
out["limits"] = result.copy()
result = k.result_reset()
out["wrapped"] = s["escaping"].copy()
lower, upper = np.zeros(3), np.ones(3)
k.launch(k.wrap_and_check, n, out["wrapped"], kind, lower, upper,
         np.array([True, False, False]), result)
k.launch(k.max_displacement, n, x, s["x1"], kind, g.periodic, g.length, result)
out["escaped"], out["disp2"] = result[k.R_ESCAPED], result[k.R_DISP2]

v = np.nan_to_num(s["v"])
out["x_new"], out["v_new"] = np.zeros_like(x), np.zeros_like(x)
k.launch(k.advance, n, x, v, s["a"], s["v"][::-1].copy(), kind, {DT!r}, out["x_new"],
         out["v_new"])
out["x_ext"], out["v_ext"] = np.zeros_like(x), np.zeros_like(x)
k.launch(k.extrapolate, n, x, v, s["x1"], s["a"], kind, out["x_ext"], out["v_ext"])
out["gravity"] = s["a"].copy()
k.launch(k.add_gravity, n, out["gravity"], kind, np.array([0.0, -9.81, 0.0]))

particles = Particles(x, v, *(s[f].copy() for f in ("mass", "density", "pressure", "sound")),
                      kind, s["pressure_term"].copy())
neighbours = NeighbourList(nbr, count, g.periodic, g.length)
kernel = KernelTerms(0, {H!r}, {KERNEL.w_factor!r}, {KERNEL.dw_factor!r})
fluid = FluidTerms({FLUID.rho0!r}, {FLUID.tait_b!r}, 7.0, 0.0, False, 10.0, 1e-5,
                   np.array([0.0, -9.81, 0.0]))
k.launch(k.wall_pass, n, particles, fluid, kernel, neighbours)
out["transport"] = np.zeros_like(x)
k.launch(k.tracer_velocity_pass, n, particles, kernel, neighbours, out["transport"])
correction = Correction(np.zeros((n, 3, 3)), np.zeros(n))
k.launch(k.correction_pass, n, particles, kernel, neighbours, correction)
out.update(wall_pressure=particles.pressure, wall_mass=particles.mass,
           matrix=correction.matrix, complete=correction.complete)
np.savez(OUT, **out)
"""


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cuda_kernels")
    s = state()
    np.savez(tmp / "state.npz", **s)
    gpu = run_simulated(f"STATE = {str(tmp / 'state.npz')!r}\n" + SCRIPT, tmp / "gpu.npz")
    return s, gpu


def test_the_cell_sort_is_numpys_stable_order(simulated):
    """The counts' inclusive scan (43 cells + 1: two levels of the simulator's 32-thread
    blocks) gives each cell's start; the scatter and the runs' sort numpy's stable order."""
    s, gpu = simulated
    g = make_grid(LOWER, UPPER, PERIODIC, RADIUS)
    assert g.total_cells + 1 > 32
    ij = np.floor((s["x"] - g.lower[:2]) / g.cell_size[:2]).astype(int)
    cell = ij[:, 1] * g.ncell[0] + ij[:, 0]
    np.testing.assert_array_equal(gpu["cell"], cell)
    counts = np.bincount(cell, minlength=g.total_cells)
    fluid = np.bincount(cell[s["kind"] == KIND_FLUID], minlength=g.total_cells)
    np.testing.assert_array_equal(gpu["cell_start"], np.concatenate([[0], np.cumsum(counts)]))
    np.testing.assert_array_equal(gpu["fluid_in_cell"], np.concatenate([[0], np.cumsum(fluid)]))
    np.testing.assert_array_equal(gpu["order"], np.argsort(cell, kind="stable"))


def cpu_list(s):
    g = make_grid(LOWER, UPPER, PERIODIC, RADIUS)
    *_, nbr, count, _ = neighbour_list(s["x"], s["kind"], g, RADIUS, 32)
    return g, nbr, count


def test_each_list_is_the_cpus_in_its_order(simulated):
    """Each searched list is the CPU's, entry by entry. A wall's list is the same set: the
    CPU transposes the fluid's wall entries (ascending), the device searches, which visits
    the cells in another order across a periodic seam or in an unsorted state (this one)
    (solver.core.neighbours.build_neighbour_list)."""
    s, gpu = simulated
    _, nbr, count = cpu_list(s)
    np.testing.assert_array_equal(gpu["count"], count)
    for a in range(count.size):
        device, host = gpu["nbr"][:count[a], a], nbr[a, :count[a]]
        if s["kind"][a] == KIND_BOUNDARY:
            np.testing.assert_array_equal(np.sort(device), host)
        else:
            np.testing.assert_array_equal(device, host)
    assert gpu["needed"] == count.max() > 3


def test_the_pair_count_is_the_brute_force_one(simulated):
    s, gpu = simulated
    x, kind = s["x"], s["kind"]
    _, nbr, count = cpu_list(s)
    pairs = 0
    for a in np.flatnonzero(kind == KIND_FLUID):
        d = x[nbr[a, :count[a]]] - x[a]
        d[:, 0] -= np.round(d[:, 0])
        pairs += np.count_nonzero(np.hypot(*d.T) < 2 * H)
    assert pairs > 0 and gpu["pairs"] == pairs


def test_permutation_and_row_gather(simulated):
    s, gpu = simulated
    order = gpu["order"]
    n = s["x"].shape[0]
    sources = (s["x"], s["v"], s["mass"], s["density"], s["pressure"], s["sound"],
               s["pressure_term"], np.arange(n) + 100, s["kind"])
    for i, source in enumerate(sources):
        np.testing.assert_array_equal(gpu[f"permuted_{i}"], source[order], err_msg=str(i))
    np.testing.assert_array_equal(gpu["gathered"], s["x"][s["rows"]])


def test_reductions(simulated):
    s, gpu = simulated
    fluid = s["kind"] == KIND_FLUID
    finite = fluid & np.isfinite(s["v"]).all(axis=1)  # the NaN row's speeds count as zero
    limits = gpu["limits"]
    k = cuda_kernels
    assert limits[k.R_VMAX2] == pytest.approx((s["v"][finite] ** 2).sum(axis=1).max(),
                                              rel=1e-15)
    assert limits[k.R_AMAX2] == pytest.approx((s["a"][finite] ** 2).sum(axis=1).max(),
                                              rel=1e-15)
    assert limits[k.R_NONFINITE] == 1.0
    assert gpu["escaped"] == 7.0  # the first of rows 7 and 12 (an atomic min)
    assert gpu["wrapped"][9, 0] == pytest.approx(0.25, abs=1e-15)
    d = s["x1"] - s["x"]
    d[:, 0] -= np.round(d[:, 0])
    moving = s["kind"] != KIND_BOUNDARY
    assert gpu["disp2"] == pytest.approx((d[moving] ** 2).sum(axis=1).max(), rel=1e-14)
    assert np.sqrt(gpu["disp2"]) < 0.03


def test_the_integration_shells_give_the_cpus_bits(simulated):
    s, gpu = simulated
    x, kind, n = s["x"], s["kind"], s["x"].shape[0]
    v, rows = np.nan_to_num(s["v"]), np.arange(n)
    out = (np.zeros_like(x), np.zeros_like(x))
    cpu.advance(x, v, s["a"], s["v"][::-1].copy(), kind, DT, out, rows)
    np.testing.assert_array_equal(gpu["x_new"], out[0])
    np.testing.assert_array_equal(gpu["v_new"], out[1])
    ext = (np.zeros_like(x), np.zeros_like(x))
    cpu.extrapolate(x, v, s["x1"], s["a"], kind, *ext, rows)
    np.testing.assert_array_equal(gpu["x_ext"], ext[0])
    np.testing.assert_array_equal(gpu["v_ext"], ext[1])
    gravity = s["a"].copy()
    cpu.add_gravity(gravity, kind, np.array([0.0, -9.81, 0.0]), np.flatnonzero(kind == 0))
    np.testing.assert_array_equal(gpu["gravity"], gravity)


def test_the_pass_shells_give_the_cpus_bits(simulated):
    """On the device's list (the walls' in its order), the same sums in the same order."""
    s, gpu = simulated
    g = make_grid(LOWER, UPPER, PERIODIC, RADIUS)
    nbr, count = np.ascontiguousarray(gpu["nbr"].T), gpu["count"]
    x, kind, n = s["x"], s["kind"], s["x"].shape[0]
    particles = Particles(x, np.nan_to_num(s["v"]), *(s[f].copy() for f in (
        "mass", "density", "pressure", "sound")), kind, s["pressure_term"].copy())
    neighbours = NeighbourList(nbr, count, g.periodic, g.length)
    cpu.wall_pass(particles, FLUID, KERNEL, neighbours, np.flatnonzero(kind == KIND_BOUNDARY))
    transport = np.zeros_like(x)
    cpu.tracer_velocity_pass(particles, KERNEL, neighbours, transport)
    correction = Correction(np.zeros((n, 3, 3)), np.zeros(n))
    cpu.correction_pass(particles, KERNEL, neighbours, correction)
    walls = kind == KIND_BOUNDARY
    assert np.any(gpu["wall_pressure"][walls] != s["pressure"][walls])  # the pass ran
    assert np.any(transport[kind == KIND_TRACER])
    np.testing.assert_array_equal(gpu["wall_pressure"], particles.pressure)
    np.testing.assert_array_equal(gpu["wall_mass"], particles.mass)
    np.testing.assert_array_equal(gpu["transport"], transport)
    np.testing.assert_array_equal(gpu["matrix"], correction.matrix)
    np.testing.assert_array_equal(gpu["complete"], correction.complete)


# ---- without the simulator ------------------------------------------------------------


def test_the_thread_shells_are_generated_from_their_table():
    source = cuda_kernels.thread_shell_source()
    compile(source, "<thread shells>", "exec")
    for name, (body, arguments, _) in cuda_kernels.THREAD_SHELLS.items():
        assert f"def {name}({arguments}):" in source
        assert f"        {body}(a, {arguments})" in source
        assert getattr(cuda_kernels, name).py_func.__name__ == name
    assert source.count("@cuda.jit(cache=True)") == len(cuda_kernels.THREAD_SHELLS)


def test_result_slots_start_neutral():
    k = cuda_kernels
    reset = k.result_reset()
    assert reset.shape == (k.RESULT_SLOTS,) == (7,)
    slots = (k.R_VMAX2, k.R_AMAX2, k.R_NONFINITE, k.R_ESCAPED, k.R_DISP2, k.R_NEEDED,
             k.R_PAIRS)
    assert sorted(slots) == list(range(7))
    assert reset[k.R_ESCAPED] == np.inf  # an atomic min finds the first escaped row
    assert not np.any(np.delete(reset, k.R_ESCAPED))
