"""The CUDA backend (numba.cuda), compiled from the same physics source as the CPU one.

:class:`CudaOps` is the :class:`~solver.backends.ops.StepperOps` of a CUDA device: the
stepper (:class:`solver.integrator.Stepper`) keeps every piece of host logic (the stage
list chosen from the scene, the time step choice and its CFL check, the neighbour-list
staleness rule, the error messages, the Verlet skin and cell grid), and this backend holds
the particle arrays on the device, grows them, and launches
:mod:`solver.backends.cuda_kernels`, whose pair maths is :mod:`solver.core.physics` and
:mod:`solver.core.kernels` compiled with ``numba.cuda.jit(device=True)``.

Particles stay on the device between steps. Per step the host copies back a few scalars:
the largest displacement since the list was built (list staleness), after the predictor the
first escaped particle, after the corrector the escaped particle, |v|max, |a|max and a
non-finite flag (one 56-byte copy each). Full arrays come back only for output frames
and for an error message.

Precision follows ``scene.numerics.precision``: float32 or float64 storage, with the same
arithmetic as the CPU backend (numba types both targets alike: float32 arrays combined with
float64 constants compute in float64 and store float32).

Without a usable GPU, :func:`require_cuda` raises at once (no silent fall-back to the CPU).
Under the CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``, set before numba is imported) the
same code runs in pure Python on the CPU: slow, but it tests every kernel without a GPU.
"""

from __future__ import annotations

import numpy as np

from ..core.cuda_target import require_cuda, simulator_enabled
from ..core.neighbours import CellList
from .ops import HeldArrays, initial_values, row_specs
from .passes import Rates

__all__ = ["CudaOps", "require_cuda"]

#: ``(state, scratch)``: the arrays a cell sort gathers into their scratch partner, then
#: swaps with it (the half-step buffers serve as the position's and velocity's scratch).
_PERMUTED = (("position", "x_half"), ("velocity", "v_half"), ("mass", "_scratch_m"),
             ("density", "_scratch_rho"), ("pressure", "_scratch_p"),
             ("sound", "_scratch_c"), ("pressure_term", "_scratch_pt"),
             ("ids", "_scratch_ids"), ("kind", "_scratch_kind"))


class CudaOps(HeldArrays):
    """:class:`~solver.backends.ops.StepperOps` on a CUDA device (same results as the CPU
    backend up to rounding).

    Parameters
    ----------
    setup : solver.backends.ops.OpsSetup
    rows : solver.backends.ops.NewRows
        The initial particles.

    Raises
    ------
    RuntimeError
        At once, when no GPU (or driver, or numba CUDA target) is available.

    Every per-particle device array is a view ``[:n]`` of a base of ``_row_capacity`` rows,
    so that particles born during the run (an inlet, tracers) are appended in place while
    the capacity lasts. ``ids`` and ``kind`` are device arrays; :meth:`host_ids` and
    :meth:`host_kind` are host copies, fetched again after the storage order changed.
    """

    fuses_continuity = False  # the density rate has its own gather (continuity_at)
    half_list = False

    def __init__(self, setup, rows):
        self._cuda = cuda = require_cuda()
        from . import cuda_kernels

        self._k = cuda_kernels
        self.setup = setup
        self.grid = setup.grid
        self.capacity = setup.capacity
        self.device_name = ("CUDA simulator" if simulator_enabled()
                            else cuda.get_current_device().name)
        if isinstance(self.device_name, bytes):
            self.device_name = self.device_name.decode()
        self._hosts = {"ids": np.asarray(rows.ids, dtype=np.int64).copy(),
                       "kind": np.asarray(rows.kind, dtype=np.int8).copy()}
        self._allocate_rows(rows)
        self._copy_grid()
        self._result = cuda.device_array(cuda_kernels.RESULT_SLOTS, dtype=np.float64)
        self._result_reset = cuda_kernels.result_reset()

    def _row_specs(self):
        """The shapes and dtypes of :func:`~solver.backends.ops.row_specs`, and the
        device's own per-particle arrays: the list's origin, the cell sort's cell, order
        and neighbour count, and the permutation's scratch."""
        specs = row_specs(self.setup)
        vec, sca, dtype = (self.setup.dimension,), (), np.dtype(self.setup.dtype)
        specs.update(list_origin=(vec, dtype), _cell=(sca, np.dtype(np.int32)),
                     order=(sca, np.dtype(np.int32)), count=(sca, np.dtype(np.int32)))
        for state, scratch in _PERMUTED:
            if scratch.startswith("_scratch"):
                specs[scratch] = specs[state]
        return specs

    def _allocate_rows(self, rows):
        """The per-particle device arrays of the initial ``rows`` and the neighbour list."""
        cuda = self._cuda
        n = self._n = self._row_capacity = np.asarray(rows.ids).size
        self._bases, self._specs = {}, self._row_specs()
        initial = initial_values(rows, row_specs(self.setup))
        for name, (tail, dt_) in self._specs.items():
            base = cuda.device_array((n,) + tail, dtype=dt_)
            if name in initial:
                base.copy_to_device(initial[name])
            self._bases[name] = base
        # capacity + 1 rows: the last is the branch-free search's scratch (see
        # solver.core.neighbours.build_neighbour_list).
        self._nbr_base = cuda.device_array((self.capacity + 1, n), dtype=np.int32)
        self._reslice()

    def _copy_grid(self):
        """The cell grid, the domain and gravity on the device, and the cell sort's
        per-cell arrays."""
        cuda, g, s = self._cuda, self.grid, self.setup
        to, pad = cuda.to_device, 3 - s.dimension
        self._g = {name: to(getattr(g, name)) for name in
                   ("lower", "cell_size", "ncell", "periodic", "length")}
        self._box = (self._g["periodic"], self._g["length"])
        self._domain = tuple(to(np.pad(a, (0, pad))) for a in (s.lower, s.upper, s.periodic))
        self._gravity = to(np.zeros(3))
        cells = g.total_cells
        self._cell_start = cuda.device_array(cells + 1, dtype=np.int32)
        self._fluid_in_cell = cuda.device_array(cells + 1, dtype=np.int32)
        self._fill = cuda.device_array(cells, dtype=np.int32)
        self._zeros_cells = to(np.zeros(cells + 1, dtype=np.int32))
        self._scan = self._k.Scan(cells + 1)

    # ---- memory ----------------------------------------------------------------------------
    def swap(self, a, b):
        """Exchange two per-particle arrays (attributes and their bases)."""
        super().swap(a, b)
        self._bases[a], self._bases[b] = self._bases[b], self._bases[a]

    def grow(self, rows):
        """Rows appended in place while the preallocated capacity lasts (grown by half
        when it does not, one copy)."""
        n_old = self._n
        n = n_old + np.asarray(rows.ids).size
        if n > self._row_capacity:
            self._grow_capacity(max(n, int(1.5 * self._row_capacity) + 64))
        for name, values in initial_values(rows, row_specs(self.setup)).items():
            self._bases[name][n_old:n].copy_to_device(values)
        self._n = n
        self._reslice()
        for name, host in self._hosts.items():
            if host is not None:
                self._hosts[name] = np.concatenate([host, getattr(rows, name)]).astype(
                    host.dtype)

    def _grow_capacity(self, capacity):
        cuda, n = self._cuda, self._n
        for name, (tail, dt_) in self._specs.items():
            base = cuda.device_array((capacity,) + tail, dtype=dt_)
            base[:n].copy_to_device(self._bases[name][:n])
            self._bases[name] = base
        self._nbr_base = cuda.device_array((self.capacity + 1, capacity), dtype=np.int32)
        self._row_capacity = capacity

    def _reslice(self):
        n = self._n
        for name, base in self._bases.items():
            setattr(self, name, base[:n])
        self.nbr = self._nbr_base[:, :n]

    def load_gravity(self, gravity):
        self._gravity.copy_to_device(np.asarray(gravity, dtype=np.float64))
        return self._gravity

    def _host(self, name):
        """The host copy of device array ``name`` (``ids`` or ``kind``), fetched once per
        storage order."""
        if self._hosts[name] is None:
            self._hosts[name] = getattr(self, name).copy_to_host()
        return self._hosts[name]

    def host_ids(self):
        return self._host("ids")

    def host_kind(self):
        return self._host("kind")

    def set_kind(self, rows, kind):
        host = self.host_kind()
        host[rows] = kind
        self.kind.copy_to_device(host)

    def to_host(self, array):
        return array.copy_to_host()

    def positions_of(self, rows):
        """Only those rows leave the device."""
        if rows.size == 0:
            return np.zeros((0, self.setup.dimension))
        k, cuda = self._k, self._cuda
        out = cuda.device_array((rows.size, self.setup.dimension), dtype=self.setup.dtype)
        k.launch(k.gather_rows_2d, rows.size, cuda.to_device(rows.astype(np.int32)),
                 self.position, out)
        return out.copy_to_host().astype(np.float64)

    def memory_info(self):
        """``None`` under the simulator."""
        if simulator_enabled():
            return None
        return tuple(self._cuda.current_context().get_memory_info())

    # ---- helpers --------------------------------------------------------------------------------
    def _run(self, kernel, n, *args):
        """Launch ``kernel`` over ``n`` threads and wait for it (a pass)."""
        self._k.launch(kernel, n, *args)
        self._cuda.synchronize()

    def _reduce(self, *launches):
        """Reset the result slots, launch each ``(kernel, n, *args)`` with the result array
        appended, copy the slots back."""
        self._result.copy_to_device(self._result_reset)
        for kernel, n, *args in launches:
            self._k.launch(kernel, n, *args, self._result)
        return self._result.copy_to_host()

    def _escaped(self, res):
        slot = res[self._k.R_ESCAPED]
        return int(slot) if np.isfinite(slot) else -1

    def _limits(self, res):
        k = self._k
        return (float(np.sqrt(res[k.R_VMAX2])), float(np.sqrt(res[k.R_AMAX2])),
                res[k.R_NONFINITE] == 0.0)

    # ---- the neighbour list and the storage order --------------------------------------------
    def _bin_and_sort(self, x):
        """Cell of each row, per-cell starts and the stable cell order, all on the device."""
        k, g, n = self._k, self._g, self._n
        self._cell_start.copy_to_device(self._zeros_cells)
        self._fluid_in_cell.copy_to_device(self._zeros_cells)
        self._fill.copy_to_device(self._zeros_cells[:-1])
        k.launch(k.bin_and_count, n, x, g["lower"], g["cell_size"], g["ncell"], self.kind,
                 self._cell, self._cell_start, self._fluid_in_cell)
        self._scan(self._cell_start)
        self._scan(self._fluid_in_cell)
        k.launch(k.scatter, n, self._cell, self._cell_start, self._fill, self.order)
        k.launch(k.sort_runs, self.grid.total_cells, self.order, self._cell_start)

    def sort_by_cell(self, canonical):
        """With ``canonical`` the rows are put in id order first, and the cell sort keeps
        it within a cell."""
        if canonical:
            self.order.copy_to_device(np.argsort(self.host_ids(), kind="stable").astype(
                np.int32))
            self._permute()
        self._bin_and_sort(self.position)
        self._permute()

    def _permute(self):
        """Gather every state array by ``order`` (row ``i`` becomes row ``order[i]``)."""
        k = self._k
        k.launch(k.permute_state, self._n, self.order,
                 tuple(getattr(self, a) for a, _ in _PERMUTED),
                 tuple(getattr(self, b) for _, b in _PERMUTED))
        for a, b in _PERMUTED:
            self.swap(a, b)
        self._hosts = dict.fromkeys(self._hosts)
        self._cuda.synchronize()

    def neighbours(self, x):
        k, cuda, g, n = self._k, self._cuda, self._g, self._n
        self._bin_and_sort(x)
        cells = CellList(self._cell, self._cell_start, self._fluid_in_cell, g["ncell"],
                         g["periodic"], g["length"])
        while True:
            res = self._reduce((k.build_neighbour_list, n, x, self.kind, self.order, cells,
                                self.setup.list_radius, self.nbr, self.count))
            needed = int(res[k.R_NEEDED])
            if needed <= self.capacity:
                break
            self.capacity = int(1.25 * needed) + 8  # clustered particles: grow and redo
            self._nbr_base = cuda.device_array((self.capacity + 1, self._row_capacity),
                                               dtype=np.int32)
            self.nbr = self._nbr_base[:, :n]
        self.list_origin.copy_to_device(x)

    def max_displacement(self, x):
        k, g = self._k, self._g
        res = self._reduce((k.max_displacement, self._n, self.list_origin, x, self.kind,
                            g["periodic"], g["length"]))
        return float(np.sqrt(res[k.R_DISP2]))

    def pair_count(self, x, h):
        k, g = self._k, self._g
        res = self._reduce((k.count_pairs, self._n, x, self.kind, self.nbr, self.count,
                            g["periodic"], g["length"], h))
        return int(res[k.R_PAIRS])

    # ---- the passes of the right-hand side ---------------------------------------------------
    def summation_density(self, x, v, terms):
        self._run(self._k.density_pass, self._n, self.particles(x, v), terms.fluid,
                  terms.kernel, self.neighbour_record())

    def equation_of_state(self, x, v, terms):
        self._run(self._k.equation_of_state_pass, self._n, self.particles(x, v),
                  terms.fluid)

    def walls(self, x, v, terms):
        self._run(self._k.wall_pass, self._n, self.particles(x, v), terms.fluid,
                  terms.kernel, self.neighbour_record())

    def continuity(self, x, v, terms):
        self._run(self._k.continuity_pass, self._n, self.particles(x, v), terms.fluid,
                  terms.kernel, terms.diffusion, self.neighbour_record(), self.drho)

    def correction(self, x, v, terms):
        self._run(self._k.correction_pass, self._n, self.particles(x, v), terms.kernel,
                  self.neighbour_record(), self.correction_record())

    def forces(self, x, v, terms):
        self._run(self._k.force_pass, self._n, self.particles(x, v), terms.kernel,
                  terms.pair, self.neighbour_record(), self.acceleration, self.xsph)

    def corrected_forces(self, x, v, terms):
        self._run(self._k.corrected_force_pass, self._n, self.particles(x, v), terms.fluid,
                  terms.kernel, terms.pair, self.neighbour_record(), self.correction_record(),
                  Rates(self.acceleration, self.drho, self.xsph))

    def add_gravity(self, terms):
        self._run(self._k.add_gravity, self._n, self.acceleration, self.kind,
                  terms.fluid.gravity)

    def tracers(self, x, v, terms):
        self._run(self._k.tracer_velocity_pass, self._n, self.particles(x, v), terms.kernel,
                  self.neighbour_record(), self.xsph)

    def concentration_gradient(self, x, v, terms):
        self._run(self._k.concentration_gradient, self._n, self.particles(x, v),
                  terms.kernel, self.neighbour_record(), self.grad_c)

    def shifting_gradients(self, x, v, terms):
        self._run(self._k.shifting_gradients_pass, self._n, self.particles(x, v),
                  terms.kernel, self.neighbour_record(), self.correction_record(),
                  self.gradients_record())

    # ---- the predictor-corrector's updates and checks ----------------------------------------
    def advance(self, x, v, dt, out):
        k = self._k
        k.launch(k.advance, self._n, x, v, self.acceleration, self.xsph, self.kind, dt, *out)

    def extrapolate(self, x, v, half, out):
        k = self._k
        k.launch(k.extrapolate, self._n, x, v, *half, self.kind, *out)

    def advance_density(self, rho, drho, dt, out):
        k = self._k
        k.launch(k.advance_density, self._n, rho, drho, self.kind, dt, out)

    def shift(self, x, d):
        k = self._k
        k.launch(k.apply_shifting, self._n, x, self.grad_c, self.kind, d)

    def shift_corrected(self, state, d, cap):
        k = self._k
        k.launch(k.apply_corrected_shifting, self._n, state, self.gradients_record(),
                 self.kind, d, cap)

    def _wrap_launch(self, x):
        return (self._k.wrap_and_check, self._n, x, self.kind, *self._domain)

    def _limits_launch(self, v):
        return (self._k.step_limits, self._n, v, self.acceleration, self.kind)

    def wrap_and_check(self, x):
        return self._escaped(self._reduce(self._wrap_launch(x)))

    def step_limits(self, v):
        return self._limits(self._reduce(self._limits_launch(v)))

    def check_state(self, x, v):
        """Both reductions into one result array: one copy back."""
        res = self._reduce(self._wrap_launch(x), self._limits_launch(v))
        return (self._escaped(res), *self._limits(res))
