"""CUDA kernels of the GPU backend: the CPU backend's loops, one thread per particle.

Import this module only after :func:`solver.backends.cuda.require_cuda` has passed: it
imports ``numba.cuda`` and compiles (lazily) the shared SPH primitives as CUDA device
functions (:func:`solver.core.jit.cuda_device_functions`). The per-pair physics is therefore
the very source of :mod:`solver.core.physics` and :mod:`solver.core.kernels`; only the loops
around it are written here, each a transcription of its namesake in
:mod:`solver.backends.cpu` (same order of neighbours, same branches), so that CPU and GPU
results differ only by floating-point rounding (see tests/test_cuda_backend.py).

Layout choices for the device:

* The Verlet list is stored transposed, ``nbr[j, a]`` (capacity x N): the threads of a warp
  handle consecutive particles ``a`` and read their ``j``-th neighbours from consecutive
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

import math

import numpy as np
from numba import cuda, float64

from ..core import kernels, physics  # noqa: F401  (register their primitives)
from ..core.cuda_target import BLOCK, blocks, launch
from ..core.jit import cuda_device_functions
from ..core.neighbours import REACH

_dev = cuda_device_functions()
kernel_shape = _dev["kernel_shape"]
kernel_shape_dq = _dev["kernel_shape_dq"]
minimum_image = _dev["minimum_image"]
_row_cells = _dev["_row_cells"]
cell_coordinates = _dev["cell_coordinates"]
cell_index = _dev["cell_index"]
tait_pressure = _dev["tait_pressure"]
tait_density = _dev["tait_density"]
sound_speed = _dev["sound_speed"]
pressure_pair = _dev["pressure_pair"]
artificial_viscosity_pair = _dev["artificial_viscosity_pair"]
laminar_viscosity_pair = _dev["laminar_viscosity_pair"]
xsph_pair = _dev["xsph_pair"]
# Registered by the tracer support (solver.core.physics); absent from older sources.
interpolation_weight = _dev.get("interpolation_weight")

FLUID = 0
BOUNDARY = 1
TRACER = 2
INLET = 3

#: Threads per block. A power of two (the block reductions halve it). 128 keeps many
#: blocks resident per SM for the register-heavy force loop. The simulator runs every
#: thread of a launch as a Python thread, so there 32 wastes fewer on the last block.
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
    if kind[a] == FLUID:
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
def permute_state(order, x, v, m, rho, p, c, ids, kind, x_out, v_out, m_out, rho_out, p_out,
                  c_out, ids_out, kind_out):
    """Every per-particle state array gathered into cell order in one launch."""
    i = cuda.grid(1)
    if i >= order.size:
        return
    a = order[i]
    for k in range(x.shape[1]):
        x_out[i, k] = x[a, k]
        v_out[i, k] = v[a, k]
    m_out[i] = m[a]
    rho_out[i] = rho[a]
    p_out[i] = p[a]
    c_out[i] = c[a]
    ids_out[i] = ids[a]
    kind_out[i] = kind[a]


@cuda.jit(cache=True)
def gather_rows_2d(order, source, target):
    i = cuda.grid(1)
    if i < order.size:
        for k in range(source.shape[1]):
            target[i, k] = source[order[i], k]


# ---- neighbour list ---------------------------------------------------------------------------


@cuda.jit(cache=True)
def build_neighbour_list(position, kind, cell, order, cell_start, fluid_in_cell, ncell,
                         periodic, length, radius, nbr, count, result):
    """:func:`solver.core.neighbours.build_neighbour_list` on the device, into ``nbr[j, a]``.

    Fluid lists fluid, boundary and inlet neighbours; boundary and tracer particles list
    fluid only; inlet particles list none (tracers are nobody's neighbours). Same rows of cells in the same order, so each particle's list is the CPU's list.
    ``fluid_in_cell`` holds the inclusive prefix sum of fluid particles per cell at
    ``c + 1``. The largest neighbour count goes to ``result[R_NEEDED]`` (atomic max); a
    count above the capacity means the list is incomplete and must be rebuilt larger.
    """
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n:
        return
    capacity = nbr.shape[0]
    ka = kind[a]
    if ka == INLET:
        count[a] = 0
        return
    r2max = radius * radius
    reach = REACH
    width = 2 * reach + 1
    nz_rows = width if dim == 3 else 1
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    ix, iy, iz = cell_coordinates(cell[a], ncell)
    m = 0
    for row in range(width * nz_rows):
        oy = row % width - reach
        oz = row // width - reach if dim == 3 else 0
        first, last, sy, sz, split = _row_cells(ix, iy, iz, oy, oz, reach, ncell, periodic,
                                                length)
        if first < 0:
            continue
        for part in range(width if split else 1):
            sx = 0.0
            if split:
                jx = ix + part - reach
                if jx < 0:
                    jx += ncell[0]
                    sx = -length[0]
                elif jx >= ncell[0]:
                    jx -= ncell[0]
                    sx = length[0]
                c0 = first + jx
                c1 = c0
            else:
                c0 = first
                c1 = last
            if ka != FLUID and fluid_in_cell[c1 + 1] == fluid_in_cell[c0]:
                continue
            for j in range(cell_start[c0], cell_start[c1 + 1]):
                b = order[j]
                kb = kind[b]
                if b == a or kb == TRACER or (ka != FLUID and kb != FLUID):
                    continue
                d0 = xa0 - position[b, 0] - sx
                d1 = xa1 - position[b, 1] - sy
                r2 = d0 * d0 + d1 * d1
                if dim == 3:
                    d2 = xa2 - position[b, 2] - sz
                    r2 += d2 * d2
                if r2 < r2max:
                    if m < capacity:
                        nbr[m, a] = b
                    m += 1
    count[a] = min(m, capacity)
    cuda.atomic.max(result, R_NEEDED, float64(m))


# ---- pair loops (transcriptions of solver.backends.cpu) ----------------------------------------


@cuda.jit(cache=True)
def density_pass(position, mass, kind, nbr, count, periodic, length, kernel_id, h, w_factor,
                 rho0, tait_b, gamma, background, clamp_negative, c_s, density, pressure,
                 sound):
    """:func:`solver.backends.cpu.density_pass`: summation density (24), Tait (25)."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] != FLUID:
        return
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    self_w = kernel_shape(kernel_id, 0.0)
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    rho = mass[a] * self_w
    for j in range(count[a]):
        b = nbr[j, a]
        d0 = minimum_image(xa0 - position[b, 0], px, lx)
        d1 = minimum_image(xa1 - position[b, 1], py, ly)
        r2 = d0 * d0 + d1 * d1
        if dim == 3:
            d2 = minimum_image(xa2 - position[b, 2], pz, lz)
            r2 += d2 * d2
        if r2 < support2:
            rho += mass[b] * kernel_shape(kernel_id, math.sqrt(r2) * inv_h)
    rho *= w_factor
    density[a] = rho
    p = tait_pressure(rho, rho0, tait_b, gamma, background)
    if clamp_negative and p < 0.0:
        p = 0.0
    pressure[a] = p
    sound[a] = sound_speed(rho, rho0, c_s, gamma)


@cuda.jit(cache=True)
def wall_pass(position, density, pressure, kind, nbr, count, periodic, length, kernel_id, h,
              rho0, tait_b, gamma, background, clamp_negative, gravity, volume, c_s, mass,
              sound):
    """:func:`solver.backends.cpu.wall_pass`: wall pressure from the fluid (Adami 2012)."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] != BOUNDARY:
        return
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    g0 = gravity[0]
    g1 = gravity[1]
    g2 = gravity[2]
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    wsum = 0.0
    psum = 0.0
    hydro = 0.0
    for j in range(count[a]):
        b = nbr[j, a]
        d0 = minimum_image(xa0 - position[b, 0], px, lx)
        d1 = minimum_image(xa1 - position[b, 1], py, ly)
        r2 = d0 * d0 + d1 * d1
        gd = g0 * d0 + g1 * d1
        if dim == 3:
            d2 = minimum_image(xa2 - position[b, 2], pz, lz)
            r2 += d2 * d2
            gd += g2 * d2
        if r2 >= support2:
            continue
        w = kernel_shape(kernel_id, math.sqrt(r2) * inv_h)
        wsum += w
        psum += pressure[b] * w
        hydro += density[b] * gd * w
    if wsum > 0.0:
        p = (psum + hydro) / wsum
    else:
        p = background
    if clamp_negative and p < 0.0:
        p = 0.0
    pressure[a] = p
    rho = tait_density(p, rho0, tait_b, gamma, background)
    density[a] = rho
    mass[a] = rho * volume
    sound[a] = sound_speed(rho, rho0, c_s, gamma)


@cuda.jit(cache=True)
def force_pass(position, velocity, mass, density, pressure, sound, kind, nbr, count,
               periodic, length, kernel_id, h, w_factor, dw_factor, alpha, beta, nu,
               xsph_eps, acceleration, xsph):
    """:func:`solver.backends.cpu.force_pass`: momentum equation and XSPH (26)."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] != FLUID:
        return
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    use_av = alpha > 0.0 or beta > 0.0
    use_nu = nu > 0.0
    use_xsph = xsph_eps > 0.0
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    va0 = velocity[a, 0]
    va1 = velocity[a, 1]
    va2 = velocity[a, 2] if dim == 3 else 0.0
    rho_a = density[a]
    p_a = pressure[a]
    c_a = sound[a]
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for j in range(count[a]):
        b = nbr[j, a]
        d0 = minimum_image(xa0 - position[b, 0], px, lx)
        d1 = minimum_image(xa1 - position[b, 1], py, ly)
        d2 = 0.0
        r2 = d0 * d0 + d1 * d1
        if dim == 3:
            d2 = minimum_image(xa2 - position[b, 2], pz, lz)
            r2 += d2 * d2
        if r2 >= support2 or r2 == 0.0:
            continue
        r = math.sqrt(r2)
        q = r * inv_h
        dwdr = dw_factor * kernel_shape_dq(kernel_id, q)
        m_b = mass[b]
        rho_b = density[b]
        u0 = va0 - velocity[b, 0]
        u1 = va1 - velocity[b, 1]
        u2 = va2 - velocity[b, 2] if dim == 3 else 0.0
        coef = pressure_pair(m_b, p_a, rho_a, pressure[b], rho_b)
        if use_av:
            vdotx = u0 * d0 + u1 * d1 + u2 * d2
            coef += artificial_viscosity_pair(m_b, vdotx, r2, h, c_a, sound[b], rho_a,
                                              rho_b, alpha, beta)
        g = coef * dwdr / r
        f0 += g * d0
        f1 += g * d1
        f2 += g * d2
        if use_nu:
            lv = laminar_viscosity_pair(m_b, rho_a, rho_b, nu, r2, dwdr * r, h)
            f0 += lv * u0
            f1 += lv * u1
            f2 += lv * u2
        if use_xsph and kind[b] == FLUID:
            xw = xsph_pair(m_b, rho_a, rho_b, w_factor * kernel_shape(kernel_id, q))
            s0 -= xw * u0
            s1 -= xw * u1
            s2 -= xw * u2
    acceleration[a, 0] = f0
    acceleration[a, 1] = f1
    xsph[a, 0] = xsph_eps * s0
    xsph[a, 1] = xsph_eps * s1
    if dim == 3:
        acceleration[a, 2] = f2
        xsph[a, 2] = xsph_eps * s2


@cuda.jit(cache=True)
def concentration_gradient(position, mass, density, kind, nbr, count, periodic, length,
                           kernel_id, h, dw_factor, grad_c):
    """:func:`solver.backends.cpu.concentration_gradient` (particle shifting)."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] != FLUID:
        return
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    for j in range(count[a]):
        b = nbr[j, a]
        d0 = minimum_image(xa0 - position[b, 0], px, lx)
        d1 = minimum_image(xa1 - position[b, 1], py, ly)
        d2 = 0.0
        r2 = d0 * d0 + d1 * d1
        if dim == 3:
            d2 = minimum_image(xa2 - position[b, 2], pz, lz)
            r2 += d2 * d2
        if r2 >= support2 or r2 == 0.0:
            continue
        r = math.sqrt(r2)
        g = mass[b] / density[b] * dw_factor * kernel_shape_dq(kernel_id, r * inv_h) / r
        c0 += g * d0
        c1 += g * d1
        c2 += g * d2
    grad_c[a, 0] = c0
    grad_c[a, 1] = c1
    if dim == 3:
        grad_c[a, 2] = c2


@cuda.jit(cache=True)
def tracer_velocity_pass(position, velocity, mass, density, kind, nbr, count, periodic,
                         length, kernel_id, h, transport):
    """:func:`solver.backends.cpu.tracer_velocity_pass`: the Shepard-normalised SPH
    interpolation of the fluid velocity at each tracer, into ``transport`` and
    ``velocity``; zero without fluid neighbours."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] != TRACER:
        return
    support2 = 4.0 * h * h
    inv_h = 1.0 / h
    px, py, pz = periodic[0], periodic[1], periodic[2]
    lx, ly, lz = length[0], length[1], length[2]
    xa0 = position[a, 0]
    xa1 = position[a, 1]
    xa2 = position[a, 2] if dim == 3 else 0.0
    wsum = 0.0
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    for j in range(count[a]):
        b = nbr[j, a]
        d0 = minimum_image(xa0 - position[b, 0], px, lx)
        d1 = minimum_image(xa1 - position[b, 1], py, ly)
        r2 = d0 * d0 + d1 * d1
        if dim == 3:
            d2 = minimum_image(xa2 - position[b, 2], pz, lz)
            r2 += d2 * d2
        if r2 >= support2:
            continue
        w = interpolation_weight(mass[b], density[b],
                                 kernel_shape(kernel_id, math.sqrt(r2) * inv_h))
        wsum += w
        u0 += w * velocity[b, 0]
        u1 += w * velocity[b, 1]
        if dim == 3:
            u2 += w * velocity[b, 2]
    scale = 1.0 / wsum if wsum > 0.0 else 0.0
    transport[a, 0] = u0 * scale
    transport[a, 1] = u1 * scale
    velocity[a, 0] = u0 * scale
    velocity[a, 1] = u1 * scale
    if dim == 3:
        transport[a, 2] = u2 * scale
        velocity[a, 2] = u2 * scale


@cuda.jit(cache=True)
def count_pairs(position, kind, nbr, count, periodic, length, h, result):
    """Neighbour pairs within the kernel support of fluid particles (self excluded): the
    pair interactions one density or force pass evaluates, summed into ``result[R_PAIRS]``."""
    tile = cuda.shared.array(BLOCK, dtype=float64)
    tid = cuda.threadIdx.x
    a = cuda.grid(1)
    n, dim = position.shape
    pairs = 0.0
    if a < n and kind[a] == FLUID:
        support2 = 4.0 * h * h
        for j in range(count[a]):
            b = nbr[j, a]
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


# ---- integration (transcriptions of solver.backends.cpu) ----------------------------------------


@cuda.jit(cache=True)
def add_gravity(acceleration, kind, gravity):
    a = cuda.grid(1)
    n, dim = acceleration.shape
    if a < n and kind[a] == FLUID:
        for k in range(dim):
            acceleration[a, k] += gravity[k]


@cuda.jit(cache=True)
def advance(x0, v0, acceleration, xsph, kind, dt, x_out, v_out):
    """:func:`solver.backends.cpu.advance`: fluid ``v = v0 + dt a``, ``x = x0 + dt (v +
    xsph)``; tracer ``v = u``, ``x = x0 + dt u`` (``u`` left in ``xsph`` by the tracer
    pass); inlet ``x = x0 + dt v0``; boundary fixed."""
    a = cuda.grid(1)
    n, dim = x0.shape
    if a >= n:
        return
    ka = kind[a]
    if ka == FLUID:
        for k in range(dim):
            v = v0[a, k] + dt * acceleration[a, k]
            v_out[a, k] = v
            x_out[a, k] = x0[a, k] + dt * (v + xsph[a, k])
    elif ka == TRACER:
        for k in range(dim):
            v_out[a, k] = xsph[a, k]
            x_out[a, k] = x0[a, k] + dt * xsph[a, k]
    elif ka == INLET:
        for k in range(dim):
            v_out[a, k] = v0[a, k]
            x_out[a, k] = x0[a, k] + dt * v0[a, k]
    else:
        for k in range(dim):
            x_out[a, k] = x0[a, k]
            v_out[a, k] = v0[a, k]


@cuda.jit(cache=True)
def extrapolate(x0, v0, x_half, v_half, kind, x_out, v_out):
    """:func:`solver.backends.cpu.extrapolate`: ``x = 2 x_half - x0`` for moving particles,
    ``v = 2 v_half - v0`` for fluid (tracer and inlet keep ``v_half``); boundary stays."""
    a = cuda.grid(1)
    n, dim = x0.shape
    if a >= n:
        return
    ka = kind[a]
    if ka == BOUNDARY:
        for k in range(dim):
            x_out[a, k] = x0[a, k]
            v_out[a, k] = v0[a, k]
        return
    for k in range(dim):
        x_out[a, k] = 2.0 * x_half[a, k] - x0[a, k]
        if ka == FLUID:
            v_out[a, k] = 2.0 * v_half[a, k] - v0[a, k]
        else:
            v_out[a, k] = v_half[a, k]


@cuda.jit(cache=True)
def apply_shifting(position, grad_c, kind, d):
    """``x_a -= d grad C_a`` with ``d = A h |v|max dt`` (see cpu.apply_shifting)."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a < n and kind[a] == FLUID:
        for k in range(dim):
            position[a, k] -= d * grad_c[a, k]


# ---- reductions -----------------------------------------------------------------------------


def result_reset() -> np.ndarray:
    """Neutral values of the result slots: maxima and sums 0, the escaped row +inf (an
    atomic min then finds the first escaped row)."""
    values = np.zeros(RESULT_SLOTS, dtype=np.float64)
    values[R_ESCAPED] = np.inf
    return values


@cuda.jit(cache=True)
def wrap_and_check(position, kind, lower, upper, periodic, result):
    """:func:`solver.backends.cpu.wrap_and_check`: wrap periodic axes; the first escaped
    moving row (outside a closed axis, or non-finite) goes to ``result[R_ESCAPED]``."""
    a = cuda.grid(1)
    n, dim = position.shape
    if a >= n or kind[a] == BOUNDARY:
        return
    for k in range(dim):
        x = position[a, k]
        if not math.isfinite(x):
            cuda.atomic.min(result, R_ESCAPED, float64(a))
            return
        if periodic[k]:
            span = upper[k] - lower[k]
            if x < lower[k] or x >= upper[k]:
                x = lower[k] + (x - lower[k]) % span
                if x >= upper[k]:
                    x = lower[k]
                position[a, k] = x
        elif x < lower[k] or x > upper[k]:
            cuda.atomic.min(result, R_ESCAPED, float64(a))
            return


@cuda.jit(cache=True)
def step_limits(velocity, acceleration, kind, result):
    """max |v|^2, max |a|^2 over fluid particles and a non-finite flag, into ``result``."""
    sv = cuda.shared.array(BLOCK, dtype=float64)
    sa = cuda.shared.array(BLOCK, dtype=float64)
    sf = cuda.shared.array(BLOCK, dtype=float64)
    tid = cuda.threadIdx.x
    a = cuda.grid(1)
    n, dim = velocity.shape
    v2 = 0.0
    a2 = 0.0
    bad = 0.0
    if a < n and kind[a] == FLUID:
        for k in range(dim):
            v2 += velocity[a, k] * velocity[a, k]
            a2 += acceleration[a, k] * acceleration[a, k]
        if not (math.isfinite(v2) and math.isfinite(a2)):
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
    (:func:`solver.backends.cpu.max_displacement`), into ``result[R_DISP2]``. A non-finite
    displacement counts as infinite, so the list is rebuilt (and the step then fails)."""
    tile = cuda.shared.array(BLOCK, dtype=float64)
    tid = cuda.threadIdx.x
    a = cuda.grid(1)
    n, dim = x0.shape
    d2 = 0.0
    if a < n and kind[a] != BOUNDARY:
        for k in range(dim):
            d = minimum_image(x1[a, k] - x0[a, k], periodic[k], length[k])
            d2 += d * d
        if not math.isfinite(d2):
            d2 = math.inf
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
