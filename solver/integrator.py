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

The stepper is written once for every backend: it holds the method (the stages, the
predictor-corrector, the time-step control and the checks) and asks a backend for every
piece of array work, through the interface :class:`solver.backends.ops.StepperOps`, which
:class:`solver.backends.cpu_ops.CpuOps` (host arrays) and
:class:`solver.backends.cuda.CudaOps` (device arrays) implement with the same names and
records. The backend holds the particle arrays; the stepper reads them from it
(``stepper.position`` is ``stepper.ops.position``).

The time step is ``min(cfl h / (c_s + |v|max), force_factor sqrt(h / |a|max),
viscous_factor h^2 / nu)`` (Monaghan 1992; Morris et al. 1997), and with Fickian particle
shifting of coefficient A at most ``0.25 h / (A |v|max)`` (:data:`SHIFT_DIFFUSION_NUMBER`),
or the scene's fixed ``dt``,
which is refused once its Courant number ``dt (c_s + |v|max) / h`` exceeds one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .backends import make_ops
from .backends.ops import NewRows, OpsSetup, PassTerms
from .backends.passes import ContinuityTerms, CorrectedTerms, FluidTerms, KernelTerms, PairTerms
from .core.kernels import KernelConstants, lattice_gradient_moment, lattice_volume
from .core.neighbours import VERLET_SKIN, make_grid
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

#: The Fickian shift (paper and delta schemes) is a diffusion of the positions with
#: coefficient ``A h |v|max``; its explicit step is stable while ``A |v|max dt / h`` stays
#: below about this (docs/method.md §1, "Time step": Taylor-Green at nx 50 kept its error
#: at 0.27, doubled it at 0.36 and blew up at 0.41).
SHIFT_DIFFUSION_NUMBER = 0.25

#: Attributes read through the stepper from its backend (stepper name -> backend name):
#: the particle state (``stepper.position`` is ``stepper.ops.position``, a host or a device
#: array), and backend internals that tests and benchmarks inspect.
FROM_OPS = {
    **{name: name for name in ("position", "velocity", "mass", "density", "pressure",
                               "sound", "pressure_term", "acceleration", "xsph",
                               "device_name")},
    **{"_" + name: name for name in ("drho", "rho_n", "grad_c", "corr_matrix",
                                     "corr_complete", "shift_grad_c", "grad_v", "grad_rho",
                                     "nbr", "count", "capacity", "half_list", "fluid_rows",
                                     "pair_blocks")},
    "_particles": "particles", "_neighbour_record": "neighbour_record"}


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


class _Pass:
    """A stage that runs the backend's pass ``name`` on state ``(x, v)`` with the
    stepper's records (:attr:`Stepper._terms`, read at each call: gravity ramps). Made
    once per stepper, so that a stage is the same object at every read."""

    def __init__(self, name):
        self.name = name

    def __set_name__(self, owner, attribute):
        self.attribute = attribute

    def __get__(self, stepper, owner=None):
        if stepper is None:
            return self
        run = getattr(stepper.ops, self.name)

        def stage(x, v):
            run(x, v, stepper._terms)

        stepper.__dict__[self.attribute] = stage
        return stage


class Stepper:
    """Holds one run's time, step and scheme, and advances its particles one time step at
    a time on a backend (module docstring).

    Parameters
    ----------
    scene : solver.scene.Scene
    particles : solver.geometry.ParticleSet
        The initial particles (any storage order; ``particles.id`` labels them).
    backend : str
        ``"cpu"`` or ``"cuda"``: the :class:`~solver.backends.ops.StepperOps` made by
        :func:`solver.backends.make_ops`, kept as :attr:`ops`.

    Raises
    ------
    RuntimeError
        At once, for ``"cuda"`` without a usable GPU.
    """

    def __init__(self, scene, particles, backend="cpu"):
        self.scene = scene
        self.dtype = np.float32 if scene.numerics.precision == "float32" else np.float64
        self._set_constants(particles)
        self._set_neighbour_list()
        self._set_scheme()
        self.ops = make_ops(backend, self._setup(), self._initial_rows(particles))
        self.time = 0.0
        self.step_count = 0
        self.vmax = 0.0
        self.amax = 0.0
        self.timers = StageTimers()
        self.stages = self._assemble_stages()
        self._fluid = self._fluid_terms(self.ops.load_gravity(
            self.gravity if self.gravity is not None else np.zeros(3)))
        self._kernel_record = self._kernel_terms()
        self._pair_record = self._pair_terms()
        self._continuity_record = self._continuity_terms()

    def __getattr__(self, name):
        """The backend's attributes of :data:`FROM_OPS`, read through the stepper."""
        ops = self.__dict__.get("ops")
        if ops is None or name not in FROM_OPS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return getattr(ops, FROM_OPS[name])

    @property
    def ids(self):
        """Particle id of each storage row (a host array)."""
        return self.ops.host_ids()

    @property
    def kind(self):
        """Particle kind of each storage row (a host array)."""
        return self.ops.host_kind()

    @property
    def fuses_continuity(self):
        """Whether the backend's force pass sums the carried density's rate itself."""
        return self.ops.fuses_continuity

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

    def _initial_rows(self, particles):
        """The particles as the backend stores them. Density starts at ``rho0`` (with a
        carried density at the density of the particles' masses, ``m / V``: that of the
        scene's initial pressure), pressure at zero."""
        dtype, fl = self.dtype, self.scene.fluid
        kind = np.asarray(particles.kind, dtype=np.int8).copy()
        mass = np.asarray(particles.mass, dtype=dtype).copy()  # walls: effective mass
        n = kind.size
        density = np.full(n, fl.rho0, dtype=dtype)
        if self.continuity:
            fluid_rows = kind == KIND_FLUID
            density[fluid_rows] = mass[fluid_rows] / self.volume
        return NewRows(np.asarray(particles.id, dtype=np.int64).copy(), kind,
                       np.asarray(particles.position, dtype=dtype).copy(),
                       np.asarray(particles.velocity, dtype=dtype).copy(), mass, density,
                       np.zeros(n, dtype=dtype), np.zeros(n, dtype=dtype),
                       np.full(n, fl.c_s, dtype=dtype))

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
        self._capacity0 = int(1.5 * scene.neighbours * grow) + 8
        self.list_builds = 0
        self._list_origin = None  # None: no list (else True: the backend keeps its origin)

    def _set_scheme(self):
        """Particle shifting and the scene's discretisation (module docstring)."""
        scene = self.scene
        self.shifting = scene.numerics.shifting > 0.0
        # Read with a default so that a scene object made before the key existed still
        # runs the paper's scheme.
        self.scheme = getattr(scene.numerics, "scheme", "paper")
        self.continuity = self.scheme in ("delta", "corrected")
        self.corrected = self.scheme == "corrected"
        self.diffusion = DELTA * self.kernel.h * scene.fluid.c_s if self.continuity else 0.0

    def _setup(self):
        """What the backend needs to know of the run (:class:`~solver.backends.ops.OpsSetup`)."""
        return OpsSetup(self.scene.dimension, self.dtype, self.grid, self.list_radius,
                        self._capacity0, self.lower, self.upper, self.periodic,
                        self.shifting, self.continuity, self.corrected)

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

    # Records of the compiled passes (solver.backends.passes), made once; the particle
    # state and the list are the backend's, rebuilt per call, because the arrays swap
    # between stages and steps.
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
        """The density rate a fusing force pass sums ("delta": continuity with diffusion)."""
        enabled = self._fused_rate()
        fl = self.scene.fluid
        gravity = self.gravity if self.gravity is not None else np.zeros(3)
        return ContinuityTerms(enabled, self.diffusion if enabled else 0.0,
                               -fl.rho0 / (fl.c_s * fl.c_s) * gravity)

    def _fused_rate(self):
        """Whether the force pass sums the carried density's rate (the delta scheme)."""
        return self.continuity and not self.corrected and self.fuses_continuity

    @property
    def _terms(self):
        """The records every pass takes (:class:`~solver.backends.ops.PassTerms`)."""
        return PassTerms(self._fluid, self._kernel_record, self._pair_record,
                         self._continuity_record, self.diffusion)

    # The stages, each one pass of the backend on state (x, v); the tracers' pass writes
    # their velocity to the transport array (xsph), which advance() moves them with.
    def _neighbours(self, x, v):
        self.ops.neighbours(x)
        self._list_origin = True
        self.list_builds += 1

    _density = _Pass("summation_density")
    _equation_of_state = _Pass("equation_of_state")
    _continuity = _Pass("continuity")
    _correction_stage = _Pass("correction")
    _corrected_forces = _Pass("corrected_forces")
    _walls = _Pass("walls")
    _forces = _Pass("forces")
    _tracers = _Pass("tracers")

    def _gravity(self, x, v):
        self.ops.add_gravity(self._terms)

    def _list_stale(self, x) -> bool:
        """Whether some particle moved half the skin since the neighbour list was built."""
        if self._list_origin is None:
            return True
        return 2.0 * self.ops.max_displacement(x) >= self.skin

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
        x, v = self.ops.position, self.ops.velocity
        if self.has_walls:
            density = self._density_stage()
            for _ in range(3):
                self._neighbours(x, v)
                density(x, v)
                self._walls(x, v)
        self.evaluate(x, v)
        self.vmax, self.amax, _ = self.ops.step_limits(v)
        self.timers.reset()

    def sort_by_cell(self, canonical=False):
        """Permute the particle arrays into cell order, so neighbours are near in memory.

        The cell sort is stable, so the rows of one cell keep the order of the last sort,
        which depends on the run's whole past. With ``canonical`` they are put in id order
        instead: the storage order is then a function of the positions alone, which a
        frame records (:meth:`refresh_density`; a resumed run must sum every pair in the
        same order to continue bitwise, solver.resume)."""
        self.ops.sort_by_cell(canonical)
        self._list_origin = None  # the list holds storage indices: rebuild after a sort

    def _ramp_gravity(self):
        """Gravity at the step's start time while it ramps: ``g (1 - cos(pi t / t_r)) / 2``
        for ``t < t_r`` (the smooth start of Adami, Hu & Adams 2012's hydrostatic tank),
        then ``g``. Written in place into the arrays the passes read."""
        t, ramp = self.time, self.gravity_ramp_time
        scale = 0.5 * (1.0 - math.cos(math.pi * t / ramp)) if t < ramp else 1.0
        self._gravity_scale = scale
        self.gravity[:] = scale * self.full_gravity
        self._continuity_record = self._continuity_terms()
        self.ops.load_gravity(self.gravity)

    # ---- time step ----------------------------------------------------------------------------
    def dt_limits(self) -> dict[str, float]:
        """Each limit of the adaptive step, ``{"cfl", "force", "viscous", "shifting"}`` [s]
        (module docstring; docs/method.md §1, "Time step"): ``inf`` where a limit does not
        apply (no acceleration yet, no viscosity, no Fickian shifting: the corrected
        scheme caps its shift instead, :data:`SHIFT_CAP`). The smallest binds."""
        nm, fl, h = self.scene.numerics, self.scene.fluid, self.kernel.h
        fickian = self.shifting and not self.corrected and self.vmax > 0.0
        return {"cfl": nm.cfl * h / (fl.c_s + self.vmax),
                "force": (nm.force_factor * math.sqrt(h / self.amax) if self.amax > 0.0
                          else math.inf),
                "viscous": (nm.viscous_factor * h * h / fl.viscosity if fl.viscosity > 0.0
                            else math.inf),
                "shifting": (SHIFT_DIFFUSION_NUMBER * h / (nm.shifting * self.vmax)
                             if fickian else math.inf)}

    def stable_dt(self) -> float:
        """The adaptive step: the smallest of :meth:`dt_limits`."""
        return min(self.dt_limits().values())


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
        """
        dt = self.choose_dt(t_limit)
        if self.time < self.gravity_ramp_time or self._gravity_scale < 1.0:
            self._ramp_gravity()
        ops = self.ops
        if self._list_stale(ops.position):
            t0 = time.perf_counter()
            self.sort_by_cell()
            self.timers.add("sort", time.perf_counter() - t0)
            self.evaluate(ops.position, ops.velocity)  # a^n, xsph^n, a fresh list
        else:
            self.evaluate(ops.position, ops.velocity, reuse_list=True)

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
        ops = self.ops
        if escaped >= 0:
            self._raise_escaped(escaped, ops.x_half)

        self.evaluate(ops.x_half, ops.v_half, reuse_list=True)
        if self.shifting:
            t0 = time.perf_counter()
            self._shifting_gradient()
            self.timers.add("shifting", time.perf_counter() - t0)

        t0 = time.perf_counter()
        escaped, vmax, amax, finite = self._correct(dt)
        self.timers.add("integration", time.perf_counter() - t0)
        if escaped >= 0:
            self._raise_escaped(escaped, ops.x0)
        if not finite:
            raise SimulationError(
                f"non-finite velocity or acceleration at step {self.step_count} "
                f"(t = {self.time:.6g} s, dt = {dt:.3g} s): the run went unstable",
                self.step_count, self.time)

        self._accept()
        self.vmax, self.amax = vmax, amax
        self.time += dt
        self.step_count += 1

    # ---- the stages of a step, in terms of the backend's updates --------------------------------
    def _predict(self, dt):
        """Predictor: ``(x, v) -> (x_half, v_half)`` over ``dt/2``; the first escaped row or -1."""
        ops = self.ops
        ops.advance(ops.position, ops.velocity, 0.5 * dt, (ops.x_half, ops.v_half))
        return ops.wrap_and_check(ops.x_half)

    def _predict_density(self, dt):
        """Predictor of the carried density ("delta" scheme): ``density`` becomes
        ``rho^n + dt/2 drho^n``, ``rho_n`` keeps ``rho^n``."""
        ops = self.ops
        ops.swap("density", "rho_n")
        ops.advance_density(ops.rho_n, ops.drho, 0.5 * dt, ops.density)

    def _undo_density(self):
        """Back to ``rho^n`` after a failed step."""
        self.ops.swap("density", "rho_n")

    def _shifting_gradient(self):
        """The concentration gradient of the half-step state (particle shifting); in the
        "corrected" scheme also the gradients its shift moves the fields with."""
        ops = self.ops
        if self.corrected:
            ops.shifting_gradients(ops.x_half, ops.v_half, self._terms)
        else:
            ops.concentration_gradient(ops.x_half, ops.velocity, self._terms)

    def _correct(self, dt):
        """Corrector into ``(x0, v0)``, shifting, checks: ``(escaped row or -1, |v|max,
        |a|max, all finite)``.

        The density's corrector is ``rho^{n+1} = rho^n + dt drho*`` (``2 rho' - rho^n``
        with ``rho' = rho^n + dt/2 drho*``, as for velocities)."""
        ops = self.ops
        x, v, half, out = ops.position, ops.velocity, (ops.x_half, ops.v_half), (ops.x0,
                                                                               ops.v0)
        ops.advance(x, v, 0.5 * dt, half)
        ops.extrapolate(x, v, half, out)
        if self.continuity:
            ops.advance_density(ops.rho_n, ops.drho, dt, ops.density)
        if self.shifting:
            self._shift(*out, dt)
        return ops.check_state(*out)

    def _shift(self, x1, v1, dt):
        """Particle shifting of the corrected state ``(x1, v1)``: Fickian, or the
        "corrected" scheme's, which moves velocity and density along (docs/method.md §1)."""
        nm, h = self.scene.numerics, self.kernel.h
        d = nm.shifting * h * self.vmax * dt
        if self.corrected:
            self.ops.shift_corrected((x1, v1, self.ops.density), d, SHIFT_CAP * h)
        else:
            self.ops.shift(x1, d)

    def _accept(self):
        """Swap buffers: the corrected state becomes current, the old one scratch."""
        self.ops.swap("position", "x0")
        self.ops.swap("velocity", "v0")

    def _raise_escaped(self, row, x):
        pid = int(self.ids[row])
        pos = ", ".join(f"{c:.4g}" for c in self.ops.to_host(x)[row])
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
        n = ids.size
        if n == 0:
            return
        dim, dtype, fl = self.scene.dimension, self.dtype, self.scene.fluid
        kind = np.asarray(kind, dtype=np.int8).reshape(n)
        zeros = np.zeros(n, dtype=dtype)
        self.ops.grow(NewRows(ids, kind, np.reshape(position, (n, dim)),
                              np.reshape(velocity, (n, dim)), np.reshape(mass, n),
                              np.full(n, fl.rho0, dtype=dtype), zeros, zeros,
                              np.full(n, fl.c_s, dtype=dtype)))
        self._list_origin = None  # new rows have no list yet
        if np.any(kind == KIND_TRACER) and not self.has_tracers:
            self.has_tracers = True
            self.stages = self._assemble_stages()

    def rows_of_kind(self, kind):
        """Storage rows of the particles of ``kind`` and their positions (float64 copies;
        only those rows leave a device)."""
        rows = np.flatnonzero(self.kind == kind)
        return rows, self.ops.positions_of(rows)

    def ids_of(self, rows):
        """Particle ids of storage ``rows``."""
        return self.ids[rows]

    def set_kind(self, rows, kind):
        """Change the kind of storage ``rows`` (an inlet releasing its fluid); the neighbour
        list is rebuilt at the next step, since which particles list neighbours changed."""
        self.ops.set_kind(rows, kind)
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
            stage(self.ops.position, self.ops.velocity)
            self.timers.add(name, time.perf_counter() - t0)

    # ---- output and diagnostics ----------------------------------------------------------------
    def frame(self):
        """``(ids, position, velocity, density, pressure)`` of the particles in the run,
        in ascending id order (host copies)."""
        ids, ops = self.ids, self.ops
        order = np.argsort(ids, kind="stable")
        return (ids[order], *(ops.to_host(a)[order] for a in (
            ops.position, ops.velocity, ops.density, ops.pressure)))

    def counts(self) -> dict:
        kind = self.kind
        counts = {"fluid": int(np.sum(kind == KIND_FLUID)),
                  "boundary": int(np.sum(kind == KIND_BOUNDARY))}
        for name, code in (("tracer", KIND_TRACER), ("inlet", KIND_INLET)):
            n = int(np.sum(kind == code))
            if n:
                counts[name] = n
        counts["total"] = int(kind.size)
        return counts

    def pair_count(self) -> int:
        """Neighbour pairs within the kernel support over fluid particles (self excluded)
        in the current list: the pair interactions one density or force pass evaluates."""
        x = self.ops.position
        if self._list_stale(x):
            self._neighbours(x, self.ops.velocity)
        return self.ops.pair_count(x, self.kernel.h)

    def memory_info(self):
        """``(free, total)`` device memory in bytes; ``None`` on the CPU and under the
        simulator."""
        return self.ops.memory_info()
