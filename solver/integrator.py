"""The step loop: right-hand side assembled from what the scene declares, and a
second-order predictor-corrector with time-step control and stability checks.

One evaluation of the right-hand side is a short list of stages, chosen once from the scene:

    neighbours -> density (24, 25) -> [walls] -> forces (+ XSPH, 26) -> [gravity] -> [tracers]

A scene without walls never runs the wall stage; one without gravity never adds it; the
tracer stage (the interpolated velocity of passive tracers) exists only once tracers are
seeded; the laminar and artificial viscosity terms run only with non-zero coefficients.
Each stage is timed, so benchmarks can report where a step goes.

Particles can be added during a run (an inlet's new layers, tracers): :meth:`Stepper.add_particles`
appends rows, and the next step re-sorts and rebuilds the neighbour list.

Time stepping (Monaghan 1989, as in SPHysics): with ``a^n = a(x^n, v^n)``,

    predictor:  v* = v^n + dt/2 a^n,          x* = x^n + dt/2 (v* + xsph^n)
    corrector:  v' = v^n + dt/2 a(x*, v*),    x' = x^n + dt/2 (v' + xsph*)
                v^{n+1} = 2 v' - v^n,         x^{n+1} = 2 x' - x^n

two evaluations per step. The scene's ``numerics.scheme`` chooses how density is found:

- ``"paper"`` (docs/method.md §1): density is recomputed by summation (24) at every
  evaluation, so only positions and velocities are integrated;
- ``"delta"``: density is carried and integrated by the same predictor-corrector,
  ``rho* = rho^n + dt/2 drho^n``, ``rho^{n+1} = rho^n + dt drho*``, with ``drho/dt`` the
  continuity equation plus delta-SPH density diffusion (Molteni & Colagrossi 2009;
  Antuono et al. 2010; Fourtakas et al. 2019 for the hydrostatic part;
  :func:`solver.backends.passes.continuity_at`); its density stage is the equation of
  state alone, and its ``forces`` stage sums the density rate in the same pair sweep
  (:func:`solver.backends.passes.forces_half_at`; the CUDA backend runs a separate
  ``continuity`` gather after the walls instead). It starts from the initial
  density of the particles' masses (``m / V``, the density of the scene's initial
  pressure). Viscosity, XSPH and shifting are the scene's keys in every scheme.
- ``"corrected"``: density carried as in ``"delta"``, with kernel-gradient-corrected
  operators (docs/method.md §1): a ``correction`` stage (``L_a`` and whether the support is
  complete) follows the walls, and its ``forces`` stage is
  :func:`solver.backends.passes.corrected_forces_at` (momentum and continuity in one
  sweep). Its shift moves velocity and density with the particle
  (:func:`solver.backends.integration_bodies.shift_corrected_at`), with the gradients
  of the half-step state.

On the CPU the loops visit only the rows that can change (:mod:`solver.backends.cpu`):
at each list build the stepper lists its fluid rows, its moving rows and the wall rows
that have fluid within reach (:meth:`Stepper._set_rows`), and a sort copies the state into
the scratch buffers, whose boundary rows the integration then never writes.

The time step is ``min(cfl h / (c_s + |v|max), force_factor sqrt(h / |a|max),
viscous_factor h^2 / nu)`` (Monaghan 1992; Morris et al. 1997), or the scene's fixed ``dt``,
which is refused once its Courant number ``dt (c_s + |v|max) / h`` exceeds one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .backends import cpu
from .backends.passes import (
    ContinuityTerms,
    CorrectedTerms,
    Correction,
    FluidTerms,
    KernelTerms,
    NeighbourList,
    PairTerms,
    Particles,
    Rates,
    ShiftingGradients,
)
from .core.kernels import KernelConstants, lattice_gradient_moment, lattice_volume
from .core.neighbours import VERLET_SKIN, build_cells, make_grid, neighbour_list
from .core.schema import KIND_BOUNDARY, KIND_FLUID, KIND_INLET, KIND_TRACER

#: The delta-SPH diffusion coefficient (Molteni & Colagrossi 2009; Antuono et al. 2010
#: recommend 0.1, which DualSPHysics also defaults to).
DELTA = 0.1

#: Morris's regularisation ``eta^2 / h^2`` in the "corrected" scheme's viscosity (the paper
#: scheme keeps Morris's 0.01, which lowers the viscosity of the nearest pairs by ~2% and
#: the Taylor-Green decay rate with it; docs/method.md §1).
CORRECTED_ETA2 = 1e-4

#: The longest shift of one step in the "corrected" scheme, in units of h: a particle
#: squeezed against another must not jump past it.
SHIFT_CAP = 0.1


class SimulationError(RuntimeError):
    """The run went unstable (non-finite values, a CFL violation, escaping particles)."""

    def __init__(self, message: str, step: int, time: float):
        super().__init__(message)
        self.step = step
        self.time = time


@dataclass
class StageTimers:
    """Wall seconds spent in each stage of the right-hand side and in integration."""

    seconds: dict = field(default_factory=dict)

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds

    def reset(self) -> None:
        self.seconds.clear()


class Stepper:
    """Holds the particle state of one run and advances it one time step at a time.

    Parameters
    ----------
    scene : solver.scene.Scene
    particles : solver.geometry.ParticleSet
        The initial particles (any storage order; ``particles.id`` labels them).
    """

    #: Whether the force pass sums the delta scheme's density rate in its own sweep (the
    #: CPU's symmetric pass); a backend that gathers it separately sets this False.
    fuses_continuity = True

    #: Whether the fluid rows of the neighbour list may hold each fluid pair once (a half
    #: list, :func:`solver.core.neighbours.build_neighbour_list`) when no pass gathers over
    #: them: the CPU's symmetric density and force passes then read half the entries. A
    #: backend whose passes gather sets this False.
    lists_fluid_pairs_once = True

    def __init__(self, scene, particles):
        self.scene = scene
        self.dtype = np.float32 if scene.numerics.precision == "float32" else np.float64
        self._set_constants(particles)
        self._set_state(particles)
        self._set_neighbour_list()
        self._set_scheme()
        self.time = 0.0
        self.step_count = 0
        self.vmax = 0.0
        self.amax = 0.0
        self.timers = StageTimers()
        self.stages = self._assemble_stages()
        self._fluid = self._fluid_terms(self.gravity if self.gravity is not None
                                        else np.zeros(3))
        self._kernel_record = self._kernel_terms()
        self._pair_record = self._pair_terms()
        self._continuity_record = self._continuity_terms()

    def _set_constants(self, particles):
        """The kernel, the domain, the fluid's constants and which stages the scene needs."""
        scene = self.scene
        dim = scene.dimension
        self.kernel = KernelConstants(scene.kernel, scene.smoothing_length, dim)
        # Kernel gradients are normalised on the initial lattice (see
        # kernels.lattice_gradient_moment): exact pressure gradients there, and a constant
        # factor, so conservation is untouched.
        self.gradient_moment = lattice_gradient_moment(scene.kernel, self.kernel.h,
                                                       scene.spacing, dim)
        self.dw_factor = self.kernel.dw_factor / self.gradient_moment

        self.lower = np.asarray(scene.domain.lower, dtype=np.float64)
        self.upper = np.asarray(scene.domain.upper, dtype=np.float64)
        self.periodic = np.asarray(scene.domain.periodic, dtype=np.bool_)

        fl = scene.fluid
        self.tait_b = fl.c_s**2 * fl.rho0 / fl.gamma
        # The volume a wall particle stands for (its mass is rho_w * volume), the same as
        # the fluid's in geometry.build_particles.
        self.volume = lattice_volume(scene.kernel, self.kernel.h, scene.spacing, dim)
        self.has_walls = bool(np.any(particles.kind == KIND_BOUNDARY))
        self.has_tracers = bool(np.any(particles.kind == KIND_TRACER))
        self.gravity = None
        self.full_gravity = None
        self._gravity_scale = 1.0
        if scene.gravity is not None and any(g != 0.0 for g in scene.gravity):
            self.full_gravity = np.zeros(3)
            self.full_gravity[:dim] = scene.gravity
            # The array the passes read, changed in place while gravity ramps.
            self.gravity = self.full_gravity.copy()
        self.gravity_ramp_time = scene.numerics.gravity_ramp_time if self.gravity is not None \
            else 0.0

    def _set_state(self, particles):
        """The particle state, in storage (cell) order; ``ids`` maps storage rows to
        particle ids. Density starts at ``rho0``, pressure at zero."""
        dtype, fl, dim = self.dtype, self.scene.fluid, self.scene.dimension
        self.ids = np.asarray(particles.id, dtype=np.int64).copy()
        self.kind = np.asarray(particles.kind, dtype=np.int8).copy()
        self.position = np.asarray(particles.position, dtype=dtype).copy()
        self.velocity = np.asarray(particles.velocity, dtype=dtype).copy()
        self.mass = np.asarray(particles.mass, dtype=dtype).copy()  # walls: effective mass
        n = self.ids.size
        self.density = np.full(n, fl.rho0, dtype=dtype)
        self.pressure = np.zeros(n, dtype=dtype)
        self.pressure_term = np.zeros(n, dtype=dtype)  # p / rho^2 (passes.Particles)
        self.sound = np.full(n, fl.c_s, dtype=dtype)
        self.acceleration = np.zeros((n, dim), dtype=dtype)
        self.xsph = np.zeros((n, dim), dtype=dtype)
        self._pair_blocks = None  # made with the rows (_set_rows)
        self._no_rate = np.zeros(0, dtype=dtype)  # the force pass's drho without continuity
        self._x_half = np.zeros_like(self.position)
        self._v_half = np.zeros_like(self.velocity)
        self._x0 = np.zeros_like(self.position)
        self._v0 = np.zeros_like(self.velocity)

    def _set_neighbour_list(self):
        """The Verlet list's skin, radius, cell grid and starting capacity.

        The list reaches a skin beyond the kernel support, so a list stays complete until
        some particle has moved half the skin (two particles closing in): it is then
        rebuilt, after re-sorting the particles by cell. A particle moves about
        dt |v| ~ cfl h |v| / c_s per step, so a 0.1 h skin lasts a few steps
        (:data:`solver.core.neighbours.VERLET_SKIN` says why that thin).
        """
        scene = self.scene
        self.skin = VERLET_SKIN * self.kernel.h
        self.list_radius = self.kernel.support + self.skin
        # Cells fit the list radius (kernel support + skin), not the support alone.
        self.grid = make_grid(scene.domain.lower, scene.domain.upper, scene.domain.periodic,
                              self.list_radius)
        grow = (self.list_radius / self.kernel.support) ** scene.dimension
        self._capacity = int(1.5 * scene.neighbours * grow) + 8
        self.list_builds = 0
        self._list_origin = None  # positions the current list was built at (None: no list)

    def _set_scheme(self):
        """Particle shifting and the scene's discretisation (module docstring), with the
        arrays they need."""
        scene = self.scene
        self.shifting = scene.numerics.shifting > 0.0
        # Read with a default so that a scene object made before the key existed still
        # runs the paper's scheme.
        self.scheme = getattr(scene.numerics, "scheme", "paper")
        if self.shifting and self.scheme != "corrected":
            self._grad_c = np.zeros_like(self.position)
        self.continuity = self.scheme in ("delta", "corrected")
        self.corrected = self.scheme == "corrected"
        if self.continuity:
            fluid_rows = self.kind == KIND_FLUID
            self.density[fluid_rows] = self.mass[fluid_rows] / self.volume
            self._drho = np.zeros_like(self.density)
            self._rho_n = np.zeros_like(self.density)
            self.diffusion = DELTA * self.kernel.h * scene.fluid.c_s
        if self.corrected:
            self._set_corrected_arrays(self.ids.size)
        # The paper and delta schemes' passes visit each fluid pair once; shifting's
        # concentration gradient and the corrected scheme gather over the whole list.
        self._half_list = self.lists_fluid_pairs_once and not (self.corrected
                                                              or self.shifting)

    def _set_corrected_arrays(self, n):
        """The "corrected" scheme's per-particle arrays for ``n`` rows: the correction
        ``L_a`` and support flag, and, with shifting, the gradients its shift uses."""
        dtype = self.dtype
        self._corr_matrix = np.zeros((n, 3, 3), dtype=dtype)
        self._corr_complete = np.zeros(n, dtype=dtype)
        if self.shifting:
            self._shift_grad_c = np.zeros((n, 3), dtype=dtype)
            self._grad_v = np.zeros((n, 3, 3), dtype=dtype)
            self._grad_rho = np.zeros((n, 3), dtype=dtype)

    def _correction(self):
        return Correction(self._corr_matrix, self._corr_complete)

    def _gradients(self):
        return ShiftingGradients(self._shift_grad_c, self._grad_v, self._grad_rho)

    # ---- the right-hand side, assembled from the scene ------------------------------------
    def _assemble_stages(self):
        stages = [("neighbours", self._neighbours), ("density", self._density_stage())]
        if self.has_walls:
            stages.append(("walls", self._walls))
        if self.corrected:
            stages.append(("correction", self._correction_stage))
            stages.append(("forces", self._corrected_forces))
        else:
            if self.continuity and not self.fuses_continuity:
                stages.append(("continuity", self._continuity))
            stages.append(("forces", self._forces))
        if self.gravity is not None:
            stages.append(("gravity", self._gravity))
        if self.has_tracers:
            stages.append(("tracers", self._tracers))
        return stages

    def _density_stage(self):
        """Summation density (paper) or the equation of state of the carried density."""
        return self._equation_of_state if self.continuity else self._density

    # Records of the compiled passes (solver.backends.passes): the constant ones are made
    # once; the particle state and the list are rebuilt per call, because the stepper swaps
    # its arrays between stages and steps.
    def _fluid_terms(self, gravity):
        fl = self.scene.fluid
        return FluidTerms(fl.rho0, self.tait_b, fl.gamma, fl.background_pressure,
                          bool(fl.clamp_negative_pressure), fl.c_s, self.volume, gravity)

    def _kernel_terms(self):
        k = self.kernel
        return KernelTerms(k.kernel_id, k.h, k.w_factor, self.dw_factor)

    def _pair_terms(self):
        nm = self.scene.numerics
        if self.corrected:
            return CorrectedTerms(nm.alpha, nm.beta, self.scene.fluid.viscosity,
                                  CORRECTED_ETA2 * self.kernel.h**2, self.diffusion,
                                  nm.xsph_eps)
        return PairTerms(nm.alpha, nm.beta, self.scene.fluid.viscosity, nm.xsph_eps)

    def _continuity_terms(self):
        """The density rate the CPU force pass sums ("delta": continuity with diffusion)."""
        enabled = self._fused_rate()
        fl = self.scene.fluid
        gravity = self.gravity if self.gravity is not None else np.zeros(3)
        return ContinuityTerms(enabled, self.diffusion if enabled else 0.0,
                               -fl.rho0 / (fl.c_s * fl.c_s) * gravity)

    def _particles(self, x, v):
        return Particles(x, v, self.mass, self.density, self.pressure, self.sound, self.kind,
                         self.pressure_term)

    def _neighbour_record(self):
        return NeighbourList(self._nbr, self._count, self.grid.periodic, self.grid.length)

    def _neighbours(self, x, v):
        (self._cell, self._order, self._cell_start, self._nbr, self._count,
         self._capacity) = neighbour_list(x, self.kind, self.grid, self.list_radius,
                                          self._capacity, out=getattr(self, "_nbr", None),
                                          half=self._half_list)
        self._list_origin = x.copy()
        self.list_builds += 1
        self._set_rows()

    def _set_rows(self):
        """The rows the CPU loops visit until the next list build (kinds change only with
        a rebuild): fluid rows (pair passes, gravity, |v|max), moving rows (integration;
        boundary rows stay as :meth:`sort_by_cell` left them in every buffer) and the wall
        rows that list some fluid. The first wall pass after a build visits every wall
        row, so a wall that lost its fluid takes the background state, which it then keeps
        (:mod:`solver.backends.cpu`)."""
        kind = self.kind
        self._fluid_rows = np.flatnonzero(kind == KIND_FLUID)
        # the force pass's scratch (solver.backends.cpu.PairBlocks), one row per fluid row
        self._pair_blocks = cpu.pair_blocks(
            self._fluid_rows, kind.size, self.scene.dimension, self.dtype,
            reuse=self._pair_blocks, continuity=self._fused_rate())
        self._moving_rows = np.flatnonzero(kind != KIND_BOUNDARY)
        walls = kind == KIND_BOUNDARY
        self._wall_rows = np.flatnonzero(walls)
        self._active_wall_rows = np.flatnonzero(walls & (self._count > 0))

    def _density(self, x, v):
        cpu.density_pass(self._particles(x, v), self._fluid, self._kernel_record,
                         self._neighbour_record(), self._pair_blocks, self._fluid_rows)

    def _equation_of_state(self, x, v):
        cpu.equation_of_state_pass(self._particles(x, v), self._fluid)

    def _continuity(self, x, v):
        cpu.continuity_pass(self._particles(x, v), self._fluid, self._kernel_record,
                            self.diffusion, self._neighbour_record(), self._drho)

    def _correction_stage(self, x, v):
        cpu.correction_pass(self._particles(x, v), self._kernel_record,
                            self._neighbour_record(), self._correction())

    def _corrected_forces(self, x, v):
        cpu.corrected_force_pass(self._particles(x, v), self._fluid, self._kernel_record,
                                 self._pair_record, self._neighbour_record(),
                                 self._correction(), Rates(self.acceleration, self._drho,
                                                           self.xsph))

    def _walls(self, x, v):
        cpu.wall_pass(self._particles(x, v), self._fluid, self._kernel_record,
                      self._neighbour_record(), self._wall_rows)
        self._wall_rows = self._active_wall_rows

    def _fused_rate(self):
        """Whether the force pass sums the carried density's rate (the delta scheme)."""
        return self.continuity and not self.corrected and self.fuses_continuity

    def _forces(self, x, v):
        drho = self._drho if self._fused_rate() else self._no_rate
        cpu.force_pass(self._particles(x, v), self._kernel_record, self._pair_record,
                       self._continuity_record, self._neighbour_record(), self._pair_blocks,
                       (self.acceleration, self.xsph, drho), self._fluid_rows)

    def _gravity(self, x, v):
        cpu.add_gravity(self.acceleration, self.kind, self.gravity, self._fluid_rows)

    def _tracers(self, x, v):
        # The tracers' velocity goes to the transport array (self.xsph), which advance()
        # moves them with, and into v, which the history records.
        cpu.tracer_velocity_pass(self._particles(x, v), self._kernel_record,
                                 self._neighbour_record(), self.xsph)

    def _list_stale(self, x) -> bool:
        """Whether some particle moved half the skin since the neighbour list was built."""
        if self._list_origin is None:
            return True
        moved = cpu.max_displacement(self._list_origin, x, self.kind, self.grid.periodic,
                                     self.grid.length, self._moving_rows)
        return 2.0 * moved >= self.skin

    def evaluate(self, x, v, reuse_list=False):
        """Run every stage on state ``(x, v)``: fills density, pressure, acceleration, xsph.

        With ``reuse_list`` the neighbour list of the last build is kept, which is valid
        while no particle has moved more than half the skin since (checked here).
        """
        reuse_list = reuse_list and not self._list_stale(x)
        for name, stage in self.stages:
            if reuse_list and name == "neighbours":
                continue
            t0 = time.perf_counter()
            stage(x, v)
            self.timers.add(name, time.perf_counter() - t0)

    # ---- start-up ---------------------------------------------------------------------------
    def initialise(self):
        """First evaluation at t = 0 (this is where numba compiles, or loads its cache).

        With walls, density and wall pressure are iterated a few times, because the fluid's
        summation density uses the wall's effective mass, which follows from the fluid.
        """
        self.sort_by_cell()
        self._gravity_scale = 1.0
        if self.gravity_ramp_time > 0.0:
            self._ramp_gravity()
        if self.has_walls:
            density = self._density_stage()
            for _ in range(3):
                self._neighbours(self.position, self.velocity)
                density(self.position, self.velocity)
                self._walls(self.position, self.velocity)
        self.evaluate(self.position, self.velocity)
        self.vmax, self.amax, _ = self._limits(self.velocity)
        self.timers.reset()

    def sort_by_cell(self, canonical=False):
        """Permute the particle arrays into cell order, so neighbours are near in memory.

        The state's scratch buffers get a copy of the sorted state: the integration loops
        write only the moving rows, so the boundary rows of every buffer must be the
        state's (:meth:`_set_rows`).

        The cell sort is stable, so the rows of one cell keep the order of the last sort,
        which depends on the run's whole past. With ``canonical`` they are put in id order
        instead: the storage order is then a function of the positions alone, which a
        frame records (:meth:`refresh_density`; a resumed run must sum every pair in the
        same order to continue bitwise, solver.resume)."""
        position, by_id = self.position, None
        if canonical:
            by_id = np.argsort(self.ids, kind="stable")
            position = position[by_id]
        _, order, _ = build_cells(position, self.grid)
        if by_id is not None:
            order = by_id[order]
        self._list_origin = None  # the list holds storage indices: rebuild after a sort
        (self.position, self.velocity, self.mass, self.kind, self.ids, self.density,
         self.pressure, self.sound, self.pressure_term) = cpu.permute(
            order, self.position, self.velocity, self.mass, self.kind, self.ids,
            self.density, self.pressure, self.sound, self.pressure_term)
        for buffer in (self._x_half, self._x0):
            buffer[...] = self.position
        for buffer in (self._v_half, self._v0):
            buffer[...] = self.velocity

    def _ramp_gravity(self):
        """Gravity at the step's start time while it ramps: ``g (1 - cos(pi t / t_r)) / 2``
        for ``t < t_r`` (the smooth start of Adami, Hu & Adams 2012's hydrostatic tank),
        then ``g``. Written in place into the arrays the passes read."""
        t, ramp = self.time, self.gravity_ramp_time
        scale = 0.5 * (1.0 - math.cos(math.pi * t / ramp)) if t < ramp else 1.0
        self._gravity_scale = scale
        self.gravity[:] = scale * self.full_gravity
        self._continuity_record = self._continuity_terms()
        self._gravity_changed()

    def _gravity_changed(self):
        """Hook for a backend that keeps its own copy of :attr:`gravity` (the CUDA one)."""

    # ---- time step ----------------------------------------------------------------------------
    def stable_dt(self) -> float:
        """The adaptive step from the CFL, force and viscous limits (module docstring)."""
        nm, fl, h = self.scene.numerics, self.scene.fluid, self.kernel.h
        dt = nm.cfl * h / (fl.c_s + self.vmax)
        if self.amax > 0.0:
            dt = min(dt, nm.force_factor * math.sqrt(h / self.amax))
        if fl.viscosity > 0.0:
            dt = min(dt, nm.viscous_factor * h * h / fl.viscosity)
        return dt

    def choose_dt(self, t_limit: float) -> float:
        """The step to take now: fixed (checked against CFL) or adaptive, not past t_limit."""
        nm, fl, h = self.scene.numerics, self.scene.fluid, self.kernel.h
        if nm.dt is not None:
            courant = nm.dt * (fl.c_s + self.vmax) / h
            if courant > 1.0:
                raise SimulationError(
                    f"CFL condition violated at step {self.step_count} (t = {self.time:.6g} s): "
                    f"the fixed time step numerics.dt = {nm.dt:g} s gives a Courant number "
                    f"dt (c_s + |v|max) / h = {courant:.3g} > 1; the stable step here is about "
                    f"{self.stable_dt():.3g} s (remove numerics.dt for adaptive stepping)",
                    self.step_count, self.time)
            return nm.dt
        dt = self.stable_dt()
        if not dt > 1e-14 * max(1.0, self.scene.end_time):
            raise SimulationError(
                f"time step collapsed to {dt:.3g} s at step {self.step_count} "
                f"(t = {self.time:.6g} s): |v|max = {self.vmax:.3g} m/s, "
                f"|a|max = {self.amax:.3g} m/s^2", self.step_count, self.time)
        remaining = t_limit - self.time
        if remaining < dt * 1.5:
            # Land exactly on the output time (and avoid a sliver of a step after it).
            dt = remaining if remaining <= dt else 0.5 * remaining
        return dt

    # ---- one step -------------------------------------------------------------------------------
    def step(self, t_limit: float) -> float:
        """Advance one predictor-corrector step, not past ``t_limit``; returns dt.

        The particles are first re-sorted by cell, then the right-hand side is evaluated at
        step n and at the predicted half step: two evaluations per step. Raises
        :class:`SimulationError` without changing the state if the step goes unstable, so
        the caller still holds the last good state.

        The sequence lives here for every backend; the array work is in the methods
        :meth:`_predict`, :meth:`_shifting_gradient`, :meth:`_correct` and :meth:`_accept`,
        which a backend (:class:`solver.backends.cuda.CudaStepper`) overrides.
        """
        dt = self.choose_dt(t_limit)
        if self.time < self.gravity_ramp_time or self._gravity_scale < 1.0:
            self._ramp_gravity()
        if self._list_stale(self.position):
            t0 = time.perf_counter()
            self.sort_by_cell()
            self.timers.add("sort", time.perf_counter() - t0)
            self.evaluate(self.position, self.velocity)  # a^n, xsph^n, a fresh list
        else:
            self.evaluate(self.position, self.velocity, reuse_list=True)

        t0 = time.perf_counter()
        escaped = self._predict(dt)
        if self.continuity:
            self._predict_density(dt)
        self.timers.add("integration", time.perf_counter() - t0)
        try:
            self._half_step(dt, escaped)
        except SimulationError:
            if self.continuity:
                self._undo_density()  # the caller keeps the last good state
            raise

        return dt

    def _half_step(self, dt, escaped):
        """The rest of :meth:`step` after the predictor: the half-step evaluation, the
        corrector, the checks and the accepted state."""
        if escaped >= 0:
            self._raise_escaped(escaped, self._x_half)

        self.evaluate(self._x_half, self._v_half, reuse_list=True)
        if self.shifting:
            t0 = time.perf_counter()
            self._shifting_gradient()
            self.timers.add("shifting", time.perf_counter() - t0)

        t0 = time.perf_counter()
        escaped, vmax, amax, finite = self._correct(dt)
        self.timers.add("integration", time.perf_counter() - t0)
        if escaped >= 0:
            self._raise_escaped(escaped, self._x0)
        if not finite:
            raise SimulationError(
                f"non-finite velocity or acceleration at step {self.step_count} "
                f"(t = {self.time:.6g} s, dt = {dt:.3g} s): the run went unstable",
                self.step_count, self.time)

        self._accept()
        self.vmax, self.amax = vmax, amax
        self.time += dt
        self.step_count += 1

    # ---- the array work of a step (overridden by other backends) ------------------------------
    def _predict(self, dt):
        """Predictor: ``(x, v) -> (x_half, v_half)`` over ``dt/2``; the first escaped row or -1."""
        cpu.advance(self.position, self.velocity, self.acceleration, self.xsph, self.kind,
                    0.5 * dt, (self._x_half, self._v_half), self._moving_rows)
        return cpu.wrap_and_check(self._x_half, self.kind, self.lower, self.upper,
                                  self.periodic, self._moving_rows)

    def _predict_density(self, dt):
        """Predictor of the carried density ("delta" scheme): ``density`` becomes
        ``rho^n + dt/2 drho^n``, ``_rho_n`` keeps ``rho^n``."""
        self.density, self._rho_n = self._rho_n, self.density
        cpu.advance_density(self._rho_n, self._drho, self.kind, 0.5 * dt, self.density)

    def _correct_density(self, dt):
        """Corrector: ``rho^{n+1} = rho^n + dt drho*`` (``2 rho' - rho^n`` with
        ``rho' = rho^n + dt/2 drho*``, as for velocities)."""
        cpu.advance_density(self._rho_n, self._drho, self.kind, dt, self.density)

    def _undo_density(self):
        """Back to ``rho^n`` after a failed step."""
        self.density, self._rho_n = self._rho_n, self.density

    def _shifting_gradient(self):
        """The concentration gradient of the half-step state (particle shifting); in the
        "corrected" scheme also the gradients its shift moves the fields with."""
        if self.corrected:
            cpu.shifting_gradients_pass(self._particles(self._x_half, self._v_half),
                                        self._kernel_record, self._neighbour_record(),
                                        self._correction(), self._gradients())
            return
        cpu.concentration_gradient(self._particles(self._x_half, self.velocity),
                                   self._kernel_record, self._neighbour_record(), self._grad_c)

    def _correct(self, dt):
        """Corrector into ``(_x0, _v0)``, shifting, checks: ``(escaped row or -1, |v|max,
        |a|max, all finite)``."""
        x, v, xh, vh = self.position, self.velocity, self._x_half, self._v_half
        x1, v1 = self._x0, self._v0
        rows = self._moving_rows
        cpu.advance(x, v, self.acceleration, self.xsph, self.kind, 0.5 * dt, (xh, vh), rows)
        cpu.extrapolate(x, v, xh, vh, self.kind, x1, v1, rows)
        if self.continuity:
            self._correct_density(dt)
        if self.shifting:
            self._shift(x1, v1, dt)
        escaped = cpu.wrap_and_check(x1, self.kind, self.lower, self.upper, self.periodic,
                                     rows)
        vmax, amax, finite = cpu.step_limits(v1, self.acceleration, self.kind,
                                             self._fluid_rows)
        return escaped, vmax, amax, finite

    def _shift(self, x1, v1, dt):
        """Particle shifting of the corrected state ``(x1, v1)``: Fickian, or the
        "corrected" scheme's, which moves velocity and density along (docs/method.md §1)."""
        nm, h = self.scene.numerics, self.kernel.h
        if self.corrected:
            cpu.apply_corrected_shifting((x1, v1, self.density), self._gradients(), self.kind,
                                         nm.shifting * h * self.vmax * dt, SHIFT_CAP * h)
        else:
            cpu.apply_shifting(x1, self._grad_c, self.kind, nm.shifting, h, self.vmax, dt)

    def _accept(self):
        """Swap buffers: the corrected state becomes current, the old one scratch."""
        self.position, self._x0 = self._x0, self.position
        self.velocity, self._v0 = self._v0, self.velocity

    def _limits(self, v):
        """``(|v|max, |a|max, all finite)`` of state ``v`` and the current acceleration."""
        return cpu.step_limits(v, self.acceleration, self.kind, self._fluid_rows)

    def _raise_escaped(self, row, x):
        pid = int(self.ids[row])
        pos = ", ".join(f"{c:.4g}" for c in x[row])
        raise SimulationError(
            f"particle {pid} left the domain at step {self.step_count} "
            f"(t = {self.time:.6g} s): position ({pos}) outside "
            f"[{', '.join(map(str, self.scene.domain.lower))}] .. "
            f"[{', '.join(map(str, self.scene.domain.upper))}]; the run went unstable or the "
            f"domain is too small", self.step_count, self.time)

    # ---- particles born during the run (inlet, tracers) -----------------------------------------
    def add_particles(self, ids, position, velocity, mass, kind):
        """Append particles (ids new to the run); the next step re-sorts and rebuilds the list.

        Density starts at ``rho0`` and pressure at zero; the next evaluation computes them
        for fluid (inlet particles keep them: they are the nozzle's undisturbed fluid).
        """
        ids = np.asarray(ids, dtype=np.int64)
        n_new = ids.size
        if n_new == 0:
            return
        dim, dt_ = self.scene.dimension, self.dtype
        fl = self.scene.fluid
        kind = np.asarray(kind, dtype=np.int8)

        def grow(arr, extra):
            return np.ascontiguousarray(np.concatenate([arr, np.asarray(extra, dtype=arr.dtype)]))

        self.ids = grow(self.ids, ids)
        self.kind = grow(self.kind, kind)
        self.position = grow(self.position, np.reshape(position, (n_new, dim)))
        self.velocity = grow(self.velocity, np.reshape(velocity, (n_new, dim)))
        self.mass = grow(self.mass, mass)
        self.density = grow(self.density, np.full(n_new, fl.rho0))
        self.pressure = grow(self.pressure, np.zeros(n_new))
        self.pressure_term = grow(self.pressure_term, np.zeros(n_new))
        self.sound = grow(self.sound, np.full(n_new, fl.c_s))
        zeros = np.zeros((n_new, dim), dtype=dt_)
        for name in ("acceleration", "xsph", "_x_half", "_v_half", "_x0", "_v0"):
            setattr(self, name, grow(getattr(self, name), zeros))
        if self.shifting and not self.corrected:
            self._grad_c = grow(self._grad_c, zeros)
        if self.continuity:
            self._drho = grow(self._drho, np.zeros(n_new))
            self._rho_n = grow(self._rho_n, np.zeros(n_new))
        if self.corrected:  # recomputed every evaluation and step: fresh arrays will do
            self._set_corrected_arrays(self.ids.size)
        self._list_origin = None  # new rows have no list yet
        if np.any(kind == KIND_TRACER) and not self.has_tracers:
            self.has_tracers = True
            self.stages = self._assemble_stages()

    def rows_of_kind(self, kind):
        """Storage rows of the particles of ``kind`` and their positions (float64 copies)."""
        rows = np.flatnonzero(self.kind == kind)
        return rows, self.position[rows].astype(np.float64)

    def ids_of(self, rows):
        """Particle ids of storage ``rows``."""
        return self.ids[rows]

    def set_kind(self, rows, kind):
        """Change the kind of storage ``rows`` (an inlet releasing its fluid); the neighbour
        list is rebuilt at the next step, since which particles list neighbours changed."""
        self.kind[rows] = kind
        self._list_origin = None

    def refresh_density(self):
        """Density and pressure of the current state (for an output frame).

        After a step, the density arrays hold the half-step evaluation; a frame should show
        the density of the positions it records.

        The rows are first put in the canonical cell order (:meth:`sort_by_cell`) and the
        neighbour list is rebuilt, so that the steps after a frame depend only on what
        the frame and its ``resume_*`` attributes record: a run resumed from it takes
        the same steps bit for bit (solver.resume).
        """
        t0 = time.perf_counter()
        self.sort_by_cell(canonical=True)
        self.timers.add("sort", time.perf_counter() - t0)
        for name in ("neighbours", "density", "walls", "tracers"):
            if (name == "walls" and not self.has_walls) or \
                    (name == "tracers" and not self.has_tracers):
                continue
            stage = self._density_stage() if name == "density" else getattr(self, "_" + name)
            t0 = time.perf_counter()
            stage(self.position, self.velocity)
            self.timers.add(name, time.perf_counter() - t0)

    # ---- output ------------------------------------------------------------------------------
    def frame(self):
        """``(ids, position, velocity, density, pressure)`` of the particles in the run,
        in ascending id order (copies)."""
        order = np.argsort(self.ids, kind="stable")
        return (self.ids[order], self.position[order], self.velocity[order],
                self.density[order], self.pressure[order])

    def counts(self) -> dict:
        counts = {"fluid": int(np.sum(self.kind == KIND_FLUID)),
                  "boundary": int(np.sum(self.kind == KIND_BOUNDARY))}
        for name, code in (("tracer", KIND_TRACER), ("inlet", KIND_INLET)):
            n = int(np.sum(self.kind == code))
            if n:
                counts[name] = n
        counts["total"] = int(self.kind.size)
        return counts
