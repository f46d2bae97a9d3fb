"""The CUDA backend (numba.cuda), compiled from the same physics source as the CPU one.

:class:`CudaStepper` is a :class:`solver.integrator.Stepper` whose state lives on the GPU.
It inherits everything that is host logic (the stage list chosen from the scene, the time
step choice and its CFL check, the neighbour-list staleness rule, the error messages, the
Verlet skin and cell grid) and replaces only what touches particle arrays with launches of
:mod:`solver.backends.cuda_kernels`, whose pair maths is :mod:`solver.core.physics` and
:mod:`solver.core.kernels` compiled with ``numba.cuda.jit(device=True)``.

Particles stay on the device between steps. Per step the host copies back a few scalars:
the largest displacement since the list was built (list staleness), after the predictor the
first escaped particle, after the corrector the escaped particle, |v|max, |a|max and a
non-finite flag (one 56-byte copy each). Full arrays come back only for output frames
(:meth:`CudaStepper.frame`) and for an error message.

Precision follows ``scene.numerics.precision``: float32 or float64 storage, with the same
arithmetic as the CPU backend (numba types both targets alike: float32 arrays combined with
float64 constants compute in float64 and store float32).

Without a usable GPU, :func:`require_cuda` raises at once (no silent fall-back to the CPU).
Under the CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``, set before numba is imported) the
same code runs in pure Python on the CPU: slow, but it tests every kernel without a GPU.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..core.cuda_target import require_cuda, simulator_enabled
from ..core.neighbours import CellList
from ..core.schema import KIND_TRACER
from ..integrator import SHIFT_CAP, Stepper
from .passes import NeighbourList, Particles, Rates


class CudaStepper(Stepper):
    """:class:`~solver.integrator.Stepper` on a CUDA device (same interface, same results
    up to rounding).

    Parameters
    ----------
    scene : solver.scene.Scene
    particles : solver.geometry.ParticleSet

    Raises
    ------
    RuntimeError
        At once, when no GPU (or driver, or numba CUDA target) is available.

    Attributes beyond the CPU stepper's: ``device_name`` (str) and :meth:`pair_count`
    (neighbour pairs within the support, for throughput figures). ``ids`` and ``kind`` are
    host copies, fetched from the device when the storage order has changed.
    """

    #: the density rate is gathered by its own kernel (continuity_at), not in the force pass
    fuses_continuity = False
    lists_fluid_pairs_once = False

    def __init__(self, scene, particles):
        self._cuda = cuda = require_cuda()
        from . import cuda_kernels

        self._k = cuda_kernels
        self._ids_host = None
        self._kind_host = None
        super().__init__(scene, particles)
        self.device_name = ("CUDA simulator" if simulator_enabled()
                            else cuda.get_current_device().name)
        if isinstance(self.device_name, bytes):
            self.device_name = self.device_name.decode()
        self._allocate_rows(self._ids_host.size)
        self._copy_grid()
        self._fluid = self._fluid_terms(self._d_gravity)
        self._result = cuda.device_array(cuda_kernels.RESULT_SLOTS, dtype=np.float64)
        self._result_reset = cuda_kernels.result_reset()

    def _row_arrays(self):
        """``(specs, initial)``: the trailing shape and dtype of every per-particle device
        array by attribute name, and the host state the device arrays start from."""
        dim, dtype = self.scene.dimension, self.dtype
        vec, sca = (dim,), ()
        initial = {"position": self.position, "velocity": self.velocity, "mass": self.mass,
                   "density": self.density, "pressure": self.pressure, "sound": self.sound,
                   "pressure_term": self.pressure_term,
                   "acceleration": self.acceleration, "xsph": self.xsph,
                   "_d_ids": self._ids_host, "_d_kind": self._kind_host}
        specs = {"position": (vec, dtype), "velocity": (vec, dtype), "mass": (sca, dtype),
                 "density": (sca, dtype), "pressure": (sca, dtype), "sound": (sca, dtype),
                 "pressure_term": (sca, dtype),
                 "acceleration": (vec, dtype), "xsph": (vec, dtype),
                 "_x_half": (vec, dtype), "_v_half": (vec, dtype), "_x0": (vec, dtype),
                 "_v0": (vec, dtype), "_list_origin_d": (vec, dtype),
                 "_d_ids": (sca, np.int64), "_d_kind": (sca, np.int8),
                 "_cell": (sca, np.int32), "_order": (sca, np.int32),
                 "_count": (sca, np.int32),
                 # permutation scratch (swapped in by sort_by_cell, with _x_half, _v_half)
                 "_scratch_m": (sca, dtype), "_scratch_rho": (sca, dtype),
                 "_scratch_p": (sca, dtype), "_scratch_c": (sca, dtype),
                 "_scratch_pt": (sca, dtype),
                 "_scratch_ids": (sca, np.int64), "_scratch_kind": (sca, np.int8)}
        if self.shifting and not self.corrected:
            specs["_grad_c"] = (vec, dtype)
        if self.corrected:  # the "corrected" scheme's correction and shift gradients
            specs.update(_corr_matrix=((3, 3), dtype), _corr_complete=(sca, dtype))
            if self.shifting:
                specs.update(_shift_grad_c=((3,), dtype), _grad_v=((3, 3), dtype),
                             _grad_rho=((3,), dtype))
        if self.continuity:  # the carried density's rate and rho^n (solver.integrator)
            specs["_drho"] = (sca, dtype)
            specs["_rho_n"] = (sca, dtype)
        return specs, initial

    def _allocate_rows(self, n):
        """The per-particle device arrays of ``n`` particles and the neighbour list.

        Every per-particle device array is a view [:n] of a base of `_row_capacity` rows,
        so that particles born during the run (an inlet, tracers) are appended in place
        while the capacity lasts. `_bases` maps attribute names to their bases.
        """
        cuda = self._cuda
        self._n = n
        self._row_capacity = n
        self._bases = {}
        self._row_specs = {}
        specs, initial = self._row_arrays()
        for name, (tail, dt_) in specs.items():
            self._row_specs[name] = (tail, np.dtype(dt_))
            base = cuda.device_array((n,) + tail, dtype=dt_)
            if name in initial:
                base.copy_to_device(np.ascontiguousarray(initial[name], dtype=dt_))
            self._bases[name] = base
            setattr(self, name, base[:n])
        # capacity + 1 rows: the last is the branch-free search's scratch (see
        # solver.core.neighbours.build_neighbour_list).
        self._nbr_base = cuda.device_array((self._capacity + 1, n), dtype=np.int32)
        self._nbr = self._nbr_base[:, :n]

    def _gravity_changed(self):
        self._d_gravity.copy_to_device(self.gravity)

    def _copy_grid(self):
        """The cell grid, the domain and gravity on the device, and the cell sort's
        per-cell arrays."""
        cuda, g, pad = self._cuda, self.grid, 3 - self.scene.dimension
        to = cuda.to_device
        self._g_lower = to(g.lower)
        self._g_cell_size = to(g.cell_size)
        self._g_ncell = to(g.ncell)
        self._g_periodic = to(g.periodic)
        self._g_length = to(g.length)
        self._d_lower = to(np.pad(self.lower, (0, pad)))
        self._d_upper = to(np.pad(self.upper, (0, pad)))
        self._d_periodic = to(np.pad(self.periodic, (0, pad)))
        self._d_gravity = to(self.gravity if self.gravity is not None else np.zeros(3))
        cells = g.total_cells
        self._cell_start = cuda.device_array(cells + 1, dtype=np.int32)
        self._fluid_in_cell = cuda.device_array(cells + 1, dtype=np.int32)
        self._fill = cuda.device_array(cells, dtype=np.int32)
        self._zeros_cells = to(np.zeros(cells + 1, dtype=np.int32))
        self._scan = self._k.Scan(cells + 1)

    def _swap(self, a, b):
        """Exchange two per-particle arrays (attributes and their bases)."""
        va, vb = getattr(self, a), getattr(self, b)
        setattr(self, a, vb)
        setattr(self, b, va)
        self._bases[a], self._bases[b] = self._bases[b], self._bases[a]

    # ---- host views of device arrays the runner reads -----------------------------------------
    @property
    def ids(self):
        """Particle id of each storage row (host copy, refreshed after a re-sort)."""
        if self._ids_host is None:
            self._ids_host = self._d_ids.copy_to_host()
        return self._ids_host

    @ids.setter
    def ids(self, value):  # Stepper.__init__ sets the initial host array
        self._ids_host = value

    @property
    def kind(self):
        if self._kind_host is None:
            self._kind_host = self._d_kind.copy_to_host()
        return self._kind_host

    @kind.setter
    def kind(self, value):
        self._kind_host = value

    # ---- helpers --------------------------------------------------------------------------------
    def _sync(self):
        self._cuda.synchronize()

    def _reduce(self, launches):
        """Reset the result slots, run ``launches`` (callables), copy the slots back."""
        self._result.copy_to_device(self._result_reset)
        for fn in launches:
            fn()
        return self._result.copy_to_host()

    def _bin_and_sort(self, x):
        """Cell of each row, per-cell starts and the stable cell order, all on the device."""
        k = self._k
        n = self._order.size
        g = self.grid
        self._cell_start.copy_to_device(self._zeros_cells)
        self._fluid_in_cell.copy_to_device(self._zeros_cells)
        self._fill.copy_to_device(self._zeros_cells[:-1])
        k.launch(k.bin_and_count, n, x, self._g_lower, self._g_cell_size, self._g_ncell,
                 self._d_kind, self._cell, self._cell_start, self._fluid_in_cell)
        self._scan(self._cell_start)
        self._scan(self._fluid_in_cell)
        k.launch(k.scatter, n, self._cell, self._cell_start, self._fill, self._order)
        k.launch(k.sort_runs, g.total_cells, self._order, self._cell_start)

    # ---- stages (the base class's stage list calls these) --------------------------------------
    def _neighbour_record(self):
        return NeighbourList(self._nbr, self._count, self._g_periodic, self._g_length)

    def _particles(self, x, v):
        return Particles(x, v, self.mass, self.density, self.pressure, self.sound,
                         self._d_kind, self.pressure_term)

    def _neighbours(self, x, v):
        k, cuda = self._k, self._cuda
        n = self._order.size
        self._bin_and_sort(x)
        cells = CellList(self._cell, self._cell_start, self._fluid_in_cell, self._g_ncell,
                         self._g_periodic, self._g_length)
        while True:
            res = self._reduce([lambda: k.launch(
                k.build_neighbour_list, n, x, self._d_kind, self._order, cells,
                self.list_radius, self._nbr, self._count, self._result)])
            needed = int(res[k.R_NEEDED])
            if needed <= self._capacity:
                break
            self._capacity = int(1.25 * needed) + 8  # clustered particles: grow and redo
            self._nbr_base = cuda.device_array((self._capacity + 1, self._row_capacity),
                                               dtype=np.int32)
            self._nbr = self._nbr_base[:, :n]
        self._list_origin_d.copy_to_device(x)
        self._list_origin = True
        self.list_builds += 1

    def _density(self, x, v):
        k = self._k
        k.launch(k.density_pass, x.shape[0], self._particles(x, v), self._fluid,
                 self._kernel_record, self._neighbour_record())
        self._sync()

    def _equation_of_state(self, x, v):
        k = self._k
        k.launch(k.equation_of_state_pass, x.shape[0], self._particles(x, v), self._fluid)
        self._sync()

    def _continuity(self, x, v):
        k = self._k
        k.launch(k.continuity_pass, x.shape[0], self._particles(x, v), self._fluid,
                 self._kernel_record, self.diffusion, self._neighbour_record(), self._drho)
        self._sync()

    def _correction_stage(self, x, v):
        k = self._k
        k.launch(k.correction_pass, x.shape[0], self._particles(x, v), self._kernel_record,
                 self._neighbour_record(), self._correction())
        self._sync()

    def _corrected_forces(self, x, v):
        k = self._k
        k.launch(k.corrected_force_pass, x.shape[0], self._particles(x, v), self._fluid,
                 self._kernel_record, self._pair_record, self._neighbour_record(),
                 self._correction(), Rates(self.acceleration, self._drho, self.xsph))
        self._sync()

    def _walls(self, x, v):
        k = self._k
        k.launch(k.wall_pass, x.shape[0], self._particles(x, v), self._fluid,
                 self._kernel_record, self._neighbour_record())
        self._sync()

    def _forces(self, x, v):
        k = self._k
        k.launch(k.force_pass, x.shape[0], self._particles(x, v), self._kernel_record,
                 self._pair_record, self._neighbour_record(), self.acceleration, self.xsph)
        self._sync()

    def _gravity(self, x, v):
        k = self._k
        k.launch(k.add_gravity, x.shape[0], self.acceleration, self._d_kind, self._d_gravity)
        self._sync()

    def _list_stale(self, x) -> bool:
        if self._list_origin is None:
            return True
        k = self._k
        res = self._reduce([lambda: k.launch(
            k.max_displacement, x.shape[0], self._list_origin_d, x, self._d_kind,
            self._g_periodic, self._g_length, self._result)])
        return 2.0 * float(np.sqrt(res[k.R_DISP2])) >= self.skin

    # ---- start-up (initialise() is Stepper's) ------------------------------------------------
    def sort_by_cell(self, canonical=False):
        """Permute the device arrays into cell order (neighbours near in memory); with
        ``canonical``, id order within a cell (:meth:`Stepper.sort_by_cell`): the rows are
        put in id order first, and the cell sort keeps it within a cell."""
        if canonical:
            by_id = np.argsort(self.ids, kind="stable").astype(np.int32)
            self._order.copy_to_device(by_id)
            self._permute()
        self._bin_and_sort(self.position)
        self._permute()

    def _permute(self):
        """Gather every per-particle state array by ``_order`` (row ``i`` becomes row
        ``_order[i]``)."""
        self._list_origin = None
        k = self._k
        pairs = (("position", "_x_half"), ("velocity", "_v_half"), ("mass", "_scratch_m"),
                 ("density", "_scratch_rho"), ("pressure", "_scratch_p"),
                 ("sound", "_scratch_c"), ("pressure_term", "_scratch_pt"),
                 ("_d_ids", "_scratch_ids"),
                 ("_d_kind", "_scratch_kind"))
        k.launch(k.permute_state, self._n, self._order,
                 tuple(getattr(self, a) for a, _ in pairs),
                 tuple(getattr(self, b) for _, b in pairs))
        for a, b in pairs:
            self._swap(a, b)
        self._ids_host = None
        self._kind_host = None
        self._sync()

    def _limits(self, v):
        k = self._k
        res = self._reduce([lambda: k.launch(k.step_limits, v.shape[0], v, self.acceleration,
                                             self._d_kind, self._result)])
        return (float(np.sqrt(res[k.R_VMAX2])), float(np.sqrt(res[k.R_AMAX2])),
                res[k.R_NONFINITE] == 0.0)

    # ---- the array work of a step (the sequence is Stepper.step's) ---------------------------
    def _predict(self, dt):
        k = self._k
        n, kind = self.position.shape[0], self._d_kind
        k.launch(k.advance, n, self.position, self.velocity, self.acceleration, self.xsph, kind,
                 0.5 * dt, self._x_half, self._v_half)
        res = self._reduce([lambda: k.launch(k.wrap_and_check, n, self._x_half, kind,
                                             self._d_lower, self._d_upper, self._d_periodic,
                                             self._result)])
        return int(res[k.R_ESCAPED]) if np.isfinite(res[k.R_ESCAPED]) else -1

    def _predict_density(self, dt):
        k = self._k
        self._swap("density", "_rho_n")
        k.launch(k.advance_density, self._n, self._rho_n, self._drho, self._d_kind, 0.5 * dt,
                 self.density)

    def _correct_density(self, dt):
        k = self._k
        k.launch(k.advance_density, self._n, self._rho_n, self._drho, self._d_kind, dt,
                 self.density)

    def _undo_density(self):
        self._swap("density", "_rho_n")

    def _shifting_gradient(self):
        k = self._k
        if self.corrected:
            k.launch(k.shifting_gradients_pass, self._x_half.shape[0],
                     self._particles(self._x_half, self._v_half), self._kernel_record,
                     self._neighbour_record(), self._correction(), self._gradients())
            self._sync()
            return
        k.launch(k.concentration_gradient, self._x_half.shape[0],
                 self._particles(self._x_half, self.velocity), self._kernel_record,
                 self._neighbour_record(), self._grad_c)
        self._sync()

    def _correct(self, dt):
        k = self._k
        x, v, xh, vh = self.position, self.velocity, self._x_half, self._v_half
        x1, v1 = self._x0, self._v0
        n, kind = x.shape[0], self._d_kind
        k.launch(k.advance, n, x, v, self.acceleration, self.xsph, kind, 0.5 * dt, xh, vh)
        k.launch(k.extrapolate, n, x, v, xh, vh, kind, x1, v1)
        if self.continuity:
            self._correct_density(dt)
        if self.shifting:
            self._shift(x1, v1, dt)
        res = self._reduce([
            lambda: k.launch(k.wrap_and_check, n, x1, kind, self._d_lower, self._d_upper,
                             self._d_periodic, self._result),
            lambda: k.launch(k.step_limits, n, v1, self.acceleration, kind, self._result)])
        escaped = int(res[k.R_ESCAPED]) if np.isfinite(res[k.R_ESCAPED]) else -1
        return (escaped, float(np.sqrt(res[k.R_VMAX2])), float(np.sqrt(res[k.R_AMAX2])),
                res[k.R_NONFINITE] == 0.0)

    def _shift(self, x1, v1, dt):
        k, h = self._k, self.kernel.h
        d = self.scene.numerics.shifting * h * self.vmax * dt
        if self.corrected:
            k.launch(k.apply_corrected_shifting, x1.shape[0], (x1, v1, self.density),
                     self._gradients(), self._d_kind, d, SHIFT_CAP * h)
        else:
            k.launch(k.apply_shifting, x1.shape[0], x1, self._grad_c, self._d_kind, d)

    def _accept(self):
        self._swap("position", "_x0")
        self._swap("velocity", "_v0")

    def _raise_escaped(self, row, x):
        super()._raise_escaped(row, x.copy_to_host())

    # ---- particles born during the run (inlet, tracers) -----------------------------------------
    def add_particles(self, ids, position, velocity, mass, kind):
        """:meth:`Stepper.add_particles` on the device: rows appended in place while the
        preallocated capacity lasts (grown by half when it does not, one copy)."""
        ids = np.asarray(ids, dtype=np.int64)
        n_new = ids.size
        if n_new == 0:
            return
        dim, fl = self.scene.dimension, self.scene.fluid
        kind = np.asarray(kind, dtype=np.int8).reshape(n_new)
        n_old = self._n
        n = n_old + n_new
        if n > self._row_capacity:
            self._grow(max(n, int(1.5 * self._row_capacity) + 64))
        new_rows = {
            "_d_ids": ids, "_d_kind": kind,
            "position": np.reshape(position, (n_new, dim)),
            "velocity": np.reshape(velocity, (n_new, dim)),
            "mass": np.reshape(mass, n_new), "density": np.full(n_new, fl.rho0),
            "pressure": np.zeros(n_new), "pressure_term": np.zeros(n_new),
            "sound": np.full(n_new, fl.c_s),
            "acceleration": np.zeros((n_new, dim)), "xsph": np.zeros((n_new, dim))}
        for name, values in new_rows.items():
            _, dt_ = self._row_specs[name]
            self._bases[name][n_old:n].copy_to_device(np.ascontiguousarray(values, dtype=dt_))
        self._n = n
        self._reslice()
        if self._ids_host is not None:
            self._ids_host = np.concatenate([self._ids_host, ids])
        if self._kind_host is not None:
            self._kind_host = np.concatenate([self._kind_host, kind])
        self._list_origin = None  # new rows have no list yet
        if np.any(kind == KIND_TRACER) and not getattr(self, "has_tracers", False):
            self.has_tracers = True
            self.stages = self._assemble_stages()

    def _grow(self, capacity):
        cuda, n = self._cuda, self._n
        for name, (tail, dt_) in self._row_specs.items():
            base = cuda.device_array((capacity,) + tail, dtype=dt_)
            base[:n].copy_to_device(self._bases[name][:n])
            self._bases[name] = base
        self._nbr_base = cuda.device_array((self._capacity + 1, capacity), dtype=np.int32)
        self._row_capacity = capacity

    def _reslice(self):
        n = self._n
        for name, base in self._bases.items():
            setattr(self, name, base[:n])
        self._nbr = self._nbr_base[:, :n]

    def rows_of_kind(self, kind):
        """Storage rows of the particles of ``kind`` and their positions (float64 copies;
        only those rows leave the device)."""
        rows = np.flatnonzero(self.kind == kind)
        if rows.size == 0:
            return rows, np.zeros((0, self.scene.dimension))
        k, cuda = self._k, self._cuda
        d_rows = cuda.to_device(rows.astype(np.int32))
        out = cuda.device_array((rows.size, self.scene.dimension), dtype=self.dtype)
        k.launch(k.gather_rows_2d, rows.size, d_rows, self.position, out)
        return rows, out.copy_to_host().astype(np.float64)

    def set_kind(self, rows, kind):
        """Change the kind of storage ``rows``; the list is rebuilt at the next step."""
        host = self.kind
        host[rows] = kind
        self._d_kind.copy_to_device(host)
        self._list_origin = None

    def _tracers(self, x, v):
        k = self._k
        k.launch(k.tracer_velocity_pass, x.shape[0], self._particles(x, v),
                 self._kernel_record, self._neighbour_record(), self.xsph)
        self._sync()

    # ---- output ------------------------------------------------------------------------------
    def _host_state(self):
        return SimpleNamespace(ids=self.ids, kind=self.kind,
                               position=self.position.copy_to_host(),
                               velocity=self.velocity.copy_to_host(),
                               density=self.density.copy_to_host(),
                               pressure=self.pressure.copy_to_host())

    def frame(self):
        """:meth:`Stepper.frame` of the state copied back from the device."""
        return Stepper.frame(self._host_state())

    def counts(self) -> dict:
        return Stepper.counts(SimpleNamespace(kind=self.kind))

    # ---- diagnostics ---------------------------------------------------------------------------
    def pair_count(self) -> int:
        """Neighbour pairs within the kernel support over fluid particles (self excluded) in
        the current list: the pair interactions one density or force pass evaluates."""
        k = self._k
        x = self.position
        if self._list_stale(x):
            self._neighbours(x, self.velocity)
        res = self._reduce([lambda: k.launch(
            k.count_pairs, x.shape[0], x, self._d_kind, self._nbr, self._count,
            self._g_periodic, self._g_length, self.kernel.h, self._result)])
        return int(res[k.R_PAIRS])

    def memory_info(self):
        """``(free, total)`` device memory in bytes (``None`` under the simulator)."""
        if simulator_enabled():
            return None
        return tuple(self._cuda.current_context().get_memory_info())
