"""CUDA kernels of the GPU backend: the CPU backend's loops, one thread per particle.

Import this module only after :func:`solver.backends.cuda.require_cuda` has passed: it
imports ``numba.cuda`` and compiles (lazily) the shared SPH primitives as CUDA device
functions (:func:`solver.core.jit.cuda_device_functions`). The neighbour search, the pair
loops and the integration loops are not written here: each kernel is a thread shell around
the per-particle body the CPU's loop calls (:func:`solver.core.neighbours.neighbours_of`,
the functions of :mod:`solver.backends.passes` and of
:mod:`solver.backends.integration_bodies`; the per-particle shells are generated from one
table, :data:`THREAD_SHELLS`), so that CPU and GPU run the same operations in the same
order (bitwise equal under the simulator, see tests/solver_tests/test_cuda_backend.py).
The exception is the symmetric force pass: the CPU visits each fluid pair once (the
scatter form of :mod:`solver.backends.sweeps`), which would need atomic adds here, so the
device gathers (:func:`passes.forces_at`), from the same pair terms
(:mod:`solver.core.pair_terms`), summed in another order: equal to round-off, and bitwise
to the CPU's parity mode (:mod:`solver.backends.cpu_gather`,
tests/solver_tests/test_pair_terms.py).

Layout choices for the device:

* The Verlet list is stored transposed, ``nbr[j, a]`` ((capacity + 1) x N), through the
  CUDA variants of the accessors :func:`solver.core.neighbours.neighbour` and
  :func:`solver.core.neighbours.store_neighbour`: the threads of a warp handle
  consecutive particles ``a`` and read their ``j``-th neighbours from consecutive
  addresses (coalesced), where the CPU's ``nbr[a, j]`` would scatter them.
* The cell sort is a counting sort: per-cell counts by atomics, an inclusive prefix sum
  (a block scan in shared memory, recursively over the block sums), a scatter by atomics,
  then each cell's run sorted by particle index, which makes the result the same stable
  order the CPU's counting sort gives (atomics alone would leave it to thread timing).
* Reductions (|v|max, |a|max, finiteness, escaped particles, list overflow, largest
  displacement) reduce within a block in shared memory and combine blocks with one atomic
  each, into a few scalars the host copies back.

Kernels are compiled with ``cache=True`` (on a real device numba caches the PTX/cubin; the
simulator ignores it). Index arrays are int32 (up to 2^31 particles and cells).
"""

from __future__ import annotations

import numpy as np
from numba import cuda, float64

from ..core.cuda_target import BLOCK, blocks, launch
from ..core.jit import cuda_device_functions
from ..core.schema import KIND_FLUID
from . import integration_bodies, passes  # noqa: F401  (register the bodies and the physics)
from .sweeps import load_module

_dev = cuda_device_functions()
minimum_image = _dev["minimum_image"]
cell_index = _dev["cell_index"]
neighbour = _dev["neighbour"]
neighbours_of = _dev["neighbours_of"]
density_at = _dev["density_at"]
wall_state_at = _dev["wall_state_at"]
equation_of_state_at = _dev["equation_of_state_at"]
continuity_at = _dev["continuity_at"]
forces_at = _dev["forces_at"]
concentration_gradient_at = _dev["concentration_gradient_at"]
tracer_velocity_at = _dev["tracer_velocity_at"]
advance_at = _dev["advance_at"]
advance_density_at = _dev["advance_density_at"]
extrapolate_at = _dev["extrapolate_at"]
add_gravity_at = _dev["add_gravity_at"]
shift_at = _dev["shift_at"]
shift_corrected_at = _dev["shift_corrected_at"]
correction_matrix_at = _dev["correction_matrix_at"]
corrected_forces_at = _dev["corrected_forces_at"]
shifting_gradients_at = _dev["shifting_gradients_at"]
speeds_at = _dev["speeds_at"]
wrap_at = _dev["wrap_at"]
displacement2_at = _dev["displacement2_at"]

#: Slots of the reduction result array (float64): see :func:`result_reset`.
R_VMAX2, R_AMAX2, R_NONFINITE, R_ESCAPED, R_DISP2, R_NEEDED, R_PAIRS = range(7)
RESULT_SLOTS = 7


# ---- cell sort ------------------------------------------------------------------------------


@cuda.jit(cache=True)
def bin_and_count(position, lower, cell_size, ncell, kind, cell, counts, fluid_counts):
    """The cell of each particle (:func:`solver.core.neighbours.cell_index`, the CPU's own
    source), and per-cell counts at ``counts[c + 1]`` (fluid only in ``fluid_counts``), by
    atomics."""
    a = cuda.grid(1)
    if a >= position.shape[0]:
        return
    c = cell_index(position, a, lower, cell_size, ncell)
    cell[a] = c
    cuda.atomic.add(counts, c + 1, 1)
    if kind[a] == KIND_FLUID:
        cuda.atomic.add(fluid_counts, c + 1, 1)


@cuda.jit(cache=True)
def _block_scan(values, block_sums):
    """Inclusive scan of each BLOCK-long chunk of ``values`` in place (Hillis-Steele in
    shared memory); each chunk's total goes to ``block_sums[block]``."""
    tile = cuda.shared.array(BLOCK, dtype=np.int32)
    tid = cuda.threadIdx.x
    i = cuda.grid(1)
    n = values.size
    tile[tid] = values[i] if i < n else 0
    cuda.syncthreads()
    offset = 1
    while offset < BLOCK:
        t = tile[tid - offset] if tid >= offset else 0
        cuda.syncthreads()
        tile[tid] += t
        cuda.syncthreads()
        offset *= 2
    if i < n:
        values[i] = tile[tid]
    if tid == BLOCK - 1:
        block_sums[cuda.blockIdx.x] = tile[tid]


@cuda.jit(cache=True)
def _add_block_offsets(values, scanned_sums):
    i = cuda.grid(1)
    b = cuda.blockIdx.x
    if i < values.size and b > 0:
        values[i] += scanned_sums[b - 1]


class Scan:
    """In-place inclusive prefix sum of an int32 device array of a fixed length, with
    its per-level scratch allocated once."""

    def __init__(self, length: int):
        self.levels = []
        n = length
        while n > BLOCK:
            n = blocks(n)
            self.levels.append(cuda.device_array(n, dtype=np.int32))
        self.levels.append(cuda.device_array(1, dtype=np.int32))  # last level's total

    def __call__(self, values):
        self._scan(values, 0)

    def _scan(self, values, level):
        sums = self.levels[level]
        launch(_block_scan, values.size, values, sums)
        if values.size > BLOCK:
            self._scan(sums, level + 1)
            launch(_add_block_offsets, values.size, values, sums)


@cuda.jit(cache=True)
def scatter(cell, cell_start, fill, order):
    """``order[cell_start[c] + k] = a`` for the k-th particle to claim a slot of cell c."""
    a = cuda.grid(1)
    if a < cell.size:
        c = cell[a]
        order[cell_start[c] + cuda.atomic.add(fill, c, 1)] = a


@cuda.jit(cache=True)
def sort_runs(order, cell_start):
    """Sort each cell's run of ``order`` by particle index (insertion sort: a few tens of
    particles per cell), so that the order is the CPU's stable one."""
    c = cuda.grid(1)
    if c >= cell_start.size - 1:
        return
    lo = cell_start[c]
    hi = cell_start[c + 1]
    for i in range(lo + 1, hi):
        v = order[i]
        j = i - 1
        while j >= lo and order[j] > v:
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = v


@cuda.jit(cache=True)
def permute_state(order, source, target):
    """Every per-particle state array gathered into cell order in one launch: ``target``'s
    row ``i`` is ``source``'s row ``order[i]``, both tuples ``(x, v, m, rho, p, c,
    p / rho^2, ids, kind)`` of device arrays."""
    i = cuda.grid(1)
    if i >= order.size:
        return
    a = order[i]
    x, v, m, rho, p, c, pt, ids, kind = source
    x_out, v_out, m_out, rho_out, p_out, c_out, pt_out, ids_out, kind_out = target
    for k in range(x.shape[1]):
        x_out[i, k] = x[a, k]
        v_out[i, k] = v[a, k]
    m_out[i] = m[a]
    rho_out[i] = rho[a]
    p_out[i] = p[a]
    c_out[i] = c[a]
    pt_out[i] = pt[a]
    ids_out[i] = ids[a]
    kind_out[i] = kind[a]


@cuda.jit(cache=True)
def gather_rows_2d(order, source, target):
    i = cuda.grid(1)
    if i < order.size:
        for k in range(source.shape[1]):
            target[i, k] = source[order[i], k]


# ---- neighbour list and pair loops: thread shells around solver.backends.passes ---------------


@cuda.jit(cache=True)
def build_neighbour_list(position, kind, order, cells, radius, nbr, count, result):
    """:func:`solver.core.neighbours.build_neighbour_list` on the device, into ``nbr[j, a]``
    (capacity + 1 rows: the last is the branch-free search's scratch): the same
    :func:`solver.core.neighbours.neighbours_of` per particle, so each particle's list is
    the CPU's list. ``cells`` is a :class:`solver.core.neighbours.CellList` of device
    arrays. The largest neighbour count goes to ``result[R_NEEDED]`` (atomic max); a count
    above the capacity means the list is incomplete and must be rebuilt larger."""
    a = cuda.grid(1)
    if a < position.shape[0]:
        m = neighbours_of(a, position, kind, order, cells, radius, nbr, False)
        count[a] = min(m, nbr.shape[0] - 1)
        cuda.atomic.max(result, R_NEEDED, float64(m))


@cuda.jit(cache=True)
def count_pairs(position, kind, nbr, count, periodic, length, h, result):
    """Neighbour pairs within the kernel support of fluid particles (self excluded): the
    pair interactions one density or force pass evaluates, summed into ``result[R_PAIRS]``."""
    tile = cuda.shared.array(BLOCK, dtype=float64)
    tid = cuda.threadIdx.x
    a = cuda.grid(1)
    n, dim = position.shape
    pairs = 0.0
    if a < n and kind[a] == KIND_FLUID:
        support2 = 4.0 * h * h
        for j in range(count[a]):
            b = neighbour(nbr, a, j)
            r2 = 0.0
            for k in range(dim):
                d = minimum_image(position[a, k] - position[b, k], periodic[k], length[k])
                r2 += d * d
            if r2 < support2:
                pairs += 1.0
    tile[tid] = pairs
    cuda.syncthreads()
    s = BLOCK // 2
    while s > 0:
        if tid < s:
            tile[tid] += tile[tid + s]
        cuda.syncthreads()
        s //= 2
    if tid == 0:
        cuda.atomic.add(result, R_PAIRS, tile[0])


# ---- the thread shells: one thread per particle around a body of the same source ---------

#: kernel -> (body, arguments, what it computes): ``kernel(arguments)`` runs ``body(a,
#: arguments)`` for every particle ``a``, the body being the one the CPU's loop inlines
#: (solver.backends.passes).
THREAD_SHELLS = {
    "density_pass": ("density_at", "particles, fluid, kernel, neighbours",
                     "Summation density (24), Tait (25)"),
    "equation_of_state_pass": ("equation_of_state_at", "particles, fluid",
                               "Tait (25) of the carried density"),
    "continuity_pass": ("continuity_at",
                        "particles, fluid, kernel, diffusion, neighbours, drho",
                        "Continuity and delta-SPH diffusion"),
    "wall_pass": ("wall_state_at", "particles, fluid, kernel, neighbours",
                  "Wall pressure from the fluid"),
    "force_pass": ("forces_at", "particles, kernel, terms, neighbours, acceleration, xsph",
                   "Momentum equation and XSPH (26)"),
    "correction_pass": ("correction_matrix_at", "particles, kernel, neighbours, correction",
                        "Kernel-gradient correction"),
    "corrected_force_pass": ("corrected_forces_at",
                             "particles, fluid, kernel, terms, neighbours, correction, rates",
                             "The corrected scheme's forces and density rate"),
    "shifting_gradients_pass": ("shifting_gradients_at",
                                "particles, kernel, neighbours, correction, gradients",
                                "The corrected shift's gradients"),
    "concentration_gradient": ("concentration_gradient_at",
                               "particles, kernel, neighbours, grad_c", "Shifting's grad C"),
    "tracer_velocity_pass": ("tracer_velocity_at", "particles, kernel, neighbours, transport",
                             "Tracer velocities"),
}


def thread_shell_source():
    """The source of the module of :data:`THREAD_SHELLS`' kernels (written and imported
    as the generated sweeps are: :func:`solver.backends.sweeps.load_module`)."""
    bodies = ", ".join(sorted({body for body, *_ in THREAD_SHELLS.values()}))
    lines = ['"""Generated by solver.backends.cuda_kernels (THREAD_SHELLS): do not edit."""',
             "from numba import cuda", "",
             f"from solver.backends.cuda_kernels import {bodies}"]
    for name, (body, arguments, what) in THREAD_SHELLS.items():
        lines += ["", "", "@cuda.jit(cache=True)", f"def {name}({arguments}):",
                  f'    """{what}: ``{body}`` per thread."""', "    a = cuda.grid(1)",
                  "    if a < particles.kind.shape[0]:", f"        {body}(a, {arguments})"]
    return "\n".join(lines) + "\n"


# the kernels by name, as the backend launches them (k.force_pass, ...)
_shells = load_module("solver_cuda_shells", thread_shell_source())
globals().update({name: getattr(_shells, name) for name in THREAD_SHELLS})


# ---- integration: thread shells around solver.backends.integration_bodies --------------------


@cuda.jit(cache=True)
def add_gravity(acceleration, kind, gravity):
    """``dv/dt += g`` for fluid: :func:`solver.backends.integration_bodies.add_gravity_at`."""
    a = cuda.grid(1)
    if a < acceleration.shape[0]:
        add_gravity_at(a, acceleration, kind, gravity)


@cuda.jit(cache=True)
def advance(x0, v0, acceleration, xsph, kind, dt, x_out, v_out):
    """One explicit update by kind: :func:`solver.backends.integration_bodies.advance_at`."""
    a = cuda.grid(1)
    if a < x0.shape[0]:
        advance_at(a, x0, v0, acceleration, xsph, kind, dt, (x_out, v_out))


@cuda.jit(cache=True)
def advance_density(rho0, drho, kind, dt, rho_out):
    """The "delta" scheme's density update:
    :func:`solver.backends.integration_bodies.advance_density_at`."""
    a = cuda.grid(1)
    if a < rho0.shape[0]:
        advance_density_at(a, rho0, drho, kind, dt, rho_out)


@cuda.jit(cache=True)
def extrapolate(x0, v0, x_half, v_half, kind, x_out, v_out):
    """The corrector's last stage: :func:`solver.backends.integration_bodies.extrapolate_at`."""
    a = cuda.grid(1)
    if a < x0.shape[0]:
        extrapolate_at(a, x0, v0, x_half, v_half, kind, x_out, v_out)


@cuda.jit(cache=True)
def apply_shifting(position, grad_c, kind, d):
    """``x_a -= d grad C_a`` with ``d = A h |v|max dt`` (see cpu.apply_shifting):
    :func:`solver.backends.integration_bodies.shift_at`."""
    a = cuda.grid(1)
    if a < position.shape[0]:
        shift_at(a, position, grad_c, kind, d)


@cuda.jit(cache=True)
def apply_corrected_shifting(state, gradients, kind, d, cap):
    """The "corrected" scheme's shift (see cpu.apply_corrected_shifting):
    :func:`solver.backends.integration_bodies.shift_corrected_at`."""
    a = cuda.grid(1)
    if a < kind.shape[0]:
        shift_corrected_at(a, state, gradients, kind, d, cap)


# ---- reductions: the per-particle value is the body's, the reduction the shell's ------------


def result_reset() -> np.ndarray:
    """Neutral values of the result slots: maxima and sums 0, the escaped row +inf (an
    atomic min then finds the first escaped row)."""
    values = np.zeros(RESULT_SLOTS, dtype=np.float64)
    values[R_ESCAPED] = np.inf
    return values


@cuda.jit(cache=True)
def wrap_and_check(position, kind, lower, upper, periodic, result):
    """Wrap periodic axes (:func:`solver.backends.integration_bodies.wrap_at`); the first
    escaped moving row (outside a closed axis, or non-finite) goes to
    ``result[R_ESCAPED]`` (atomic min)."""
    a = cuda.grid(1)
    if a < position.shape[0] and wrap_at(a, position, kind, lower, upper, periodic):
        cuda.atomic.min(result, R_ESCAPED, float64(a))


@cuda.jit(cache=True)
def step_limits(velocity, acceleration, kind, result):
    """max |v|^2, max |a|^2 over fluid particles and a non-finite flag, into ``result``
    (per particle :func:`solver.backends.integration_bodies.speeds_at`; a non-finite
    particle's speeds count as zero, the flag says it)."""
    sv = cuda.shared.array(BLOCK, dtype=float64)
    sa = cuda.shared.array(BLOCK, dtype=float64)
    sf = cuda.shared.array(BLOCK, dtype=float64)
    tid = cuda.threadIdx.x
    a = cuda.grid(1)
    v2 = 0.0
    a2 = 0.0
    bad = 0.0
    if a < velocity.shape[0]:
        v2, a2, finite = speeds_at(a, velocity, acceleration, kind)
        if not finite:
            bad = 1.0
            v2 = 0.0
            a2 = 0.0
    sv[tid] = v2
    sa[tid] = a2
    sf[tid] = bad
    cuda.syncthreads()
    s = BLOCK // 2
    while s > 0:
        if tid < s:
            sv[tid] = max(sv[tid], sv[tid + s])
            sa[tid] = max(sa[tid], sa[tid + s])
            sf[tid] = max(sf[tid], sf[tid + s])
        cuda.syncthreads()
        s //= 2
    if tid == 0:
        cuda.atomic.max(result, R_VMAX2, sv[0])
        cuda.atomic.max(result, R_AMAX2, sa[0])
        cuda.atomic.max(result, R_NONFINITE, sf[0])


@cuda.jit(cache=True)
def max_displacement(x0, x1, kind, periodic, length, result):
    """Largest squared displacement of a moving particle between two states, periodic-aware
    (per particle :func:`solver.backends.integration_bodies.displacement2_at`), into
    ``result[R_DISP2]``."""
    tile = cuda.shared.array(BLOCK, dtype=float64)
    tid = cuda.threadIdx.x
    a = cuda.grid(1)
    d2 = 0.0
    if a < x0.shape[0]:
        d2 = displacement2_at(a, x0, x1, kind, periodic, length)
    tile[tid] = d2
    cuda.syncthreads()
    s = BLOCK // 2
    while s > 0:
        if tid < s:
            tile[tid] = max(tile[tid], tile[tid + s])
        cuda.syncthreads()
        s //= 2
    if tid == 0:
        cuda.atomic.max(result, R_DISP2, tile[0])
